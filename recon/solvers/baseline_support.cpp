#include "recon/solvers/baseline_support.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <ATen/ATen.h>
#include <torch/optim/adam.h>

#include "recon/projector/differentiable_projection.h"
#include "recon/solvers/measured_rays.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::recon::baselines {

DataTerm make_data_term(const Problem& problem) {
  DataTerm d;
  d.problem = prepared(problem);
  const Problem& p = d.problem;
  const at::Tensor c = p.squared_backprojection.defined()
                           ? p.squared_backprojection
                           : p.projector->back_squared(p.weights).reshape({-1});
  const double c_mean = c.mean().item<double>();
  require_measured_rays(c_mean);
  const auto [lo, hi] = mu_range(p.mu_per_mm);
  if (!(hi > lo)) throw std::invalid_argument("the materials' attenuations must not all be equal");
  d.mu_min = lo;
  d.mu_range = hi - lo;
  d.scale = 1.0 / (c_mean * d.mu_range * d.mu_range);
  const VolumeGeometry& v = p.projector->volume();
  const int axes = (v.nx > 1) + (v.ny > 1) + (v.nz > 1);
  d.tv_factor = 2.0 / std::max(1, axes);
  return d;
}

at::Tensor data_loss(const DataTerm& d, const at::Tensor& x) {
  const Projector& a = *d.problem.projector;
  const at::Tensor e = differentiable_forward(a, x.reshape({-1})).reshape({-1}) - d.problem.tau;
  return d.scale * (d.problem.weights * e * e).sum();
}

double residual(const DataTerm& d, const at::Tensor& x) {
  const at::Tensor e =
      d.problem.projector->forward(x.detach().reshape({-1}).to(at::kFloat).contiguous())
          .reshape({-1}) -
      d.problem.tau;
  return (d.problem.weights.to(at::kDouble) * (e * e).to(at::kDouble)).sum().item<double>();
}

namespace {

// Sum over axes and channels of the squared forward differences, [nz, ny, nx].
at::Tensor squared_gradient(const at::Tensor& field, const VolumeGeometry& v) {
  const at::Tensor f = field.reshape({v.nz, v.ny, v.nx, -1});
  at::Tensor sq = at::zeros({v.nz, v.ny, v.nx}, f.options());
  if (v.nx > 1) {
    const at::Tensor dx = f.slice(2, 1) - f.slice(2, 0, v.nx - 1);
    sq = sq + at::constant_pad_nd((dx * dx).sum(3), {0, 1});
  }
  if (v.ny > 1) {
    const at::Tensor dy = f.slice(1, 1) - f.slice(1, 0, v.ny - 1);
    sq = sq + at::constant_pad_nd((dy * dy).sum(3), {0, 0, 0, 1});
  }
  if (v.nz > 1) {
    const at::Tensor dz = f.slice(0, 1) - f.slice(0, 0, v.nz - 1);
    sq = sq + at::constant_pad_nd((dz * dz).sum(3), {0, 0, 0, 0, 0, 1});
  }
  return sq;
}

}  // namespace

at::Tensor smoothed_tv(const at::Tensor& field, const VolumeGeometry& v, double eps) {
  return (at::sqrt(squared_gradient(field, v) + eps * eps) - eps).sum();
}

at::Tensor huber_tv(const at::Tensor& field, const VolumeGeometry& v, double eps) {
  const at::Tensor sq = squared_gradient(field, v);
  // Both branches stay differentiable everywhere (no sqrt at 0).
  const at::Tensor quadratic = sq / (2.0 * eps);
  const at::Tensor linear = at::sqrt(sq.clamp_min(eps * eps)) - 0.5 * eps;
  return at::where(sq <= eps * eps, quadratic, linear).sum();
}

AdamLoopResult adam_loop(at::Tensor& param,
                         const std::function<at::Tensor(const at::Tensor&, int)>& objective,
                         const std::function<void(at::Tensor&)>& project,
                         const AdamLoopOptions& o, const ProgressCallback& progress) {
  AdamLoopResult r;
  param = param.detach().to(at::kFloat).contiguous().clone().set_requires_grad(true);
  torch::optim::Adam adam(std::vector<at::Tensor>{param}, torch::optim::AdamOptions(o.learning_rate));
  at::Tensor last_good = param.detach().clone();
  for (int it = 0; it < o.iterations; ++it) {
    adam.zero_grad();
    const at::Tensor loss = objective(param, it);
    const double value = loss.item<double>();
    if (!std::isfinite(value)) {
      // Return the last state whose objective was finite.
      r.finite = false;
      at::NoGradGuard no_grad;
      param.copy_(last_good);
      break;
    }
    last_good.copy_(param.detach());
    r.losses.push_back(value);
    loss.backward();
    adam.step();
    if (project) {
      at::NoGradGuard no_grad;
      project(param);
    }
    ++r.iterations;
    if (progress && !progress(it + 1, o.iterations)) break;
  }
  param = param.detach();
  if (!at::isfinite(param).all().item<bool>()) r.finite = false;
  return r;
}

at::Tensor sirt_start(const DataTerm& d, int iterations) {
  SirtOptions so;
  so.iterations = iterations;
  return SirtSolver(d.problem, so).run().mu.reshape({-1}).to(at::kFloat);
}

at::Tensor mu_tensor(const std::vector<double>& mu) {
  std::vector<float> f(mu.begin(), mu.end());
  return at::tensor(f, at::kFloat);
}

at::Tensor soft_assignment(const at::Tensor& x, const std::vector<double>& mu) {
  std::vector<double> sorted = mu;
  std::sort(sorted.begin(), sorted.end());
  double gap = sorted.back() - sorted.front();
  for (size_t k = 1; k < sorted.size(); ++k) {
    if (sorted[k] > sorted[k - 1]) gap = std::min(gap, sorted[k] - sorted[k - 1]);
  }
  const int64_t m = static_cast<int64_t>(mu.size());
  const at::Tensor z = (x.reshape({-1, 1}).to(at::kFloat) - mu_tensor(mu).reshape({1, m})) / gap;
  return at::softmax(-(z * z), 1).contiguous();
}

at::Tensor argmax_labels(const at::Tensor& theta, const VolumeGeometry& v) {
  return theta.detach().argmax(1).to(at::kByte).reshape({v.nz, v.ny, v.nx});
}

}  // namespace dxct::recon::baselines
