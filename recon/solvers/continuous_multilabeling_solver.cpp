#include "recon/solvers/continuous_multilabeling_solver.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>

#include "recon/solvers/baseline_support.h"
#include "recon/solvers/simplex.h"

namespace dxct::recon {

void ContinuousMultilabelingOptions::validate() const {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("continuous_multilabeling." + what);
  };
  if (iterations < 0) fail("iterations must be >= 0, got " + std::to_string(iterations));
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    fail("tv_weight must be a finite number >= 0, got " + std::to_string(tv_weight));
  }
  if (!(discretization_weight >= 0) || !std::isfinite(discretization_weight)) {
    fail("discretization_weight must be a finite number >= 0, got " +
         std::to_string(discretization_weight));
  }
  if (!(discretization_ramp > 0 && discretization_ramp <= 1)) {
    fail("discretization_ramp must be in (0, 1], got " + std::to_string(discretization_ramp));
  }
  if (!(step_scale > 0) || !std::isfinite(step_scale)) {
    fail("step_scale must be a finite number > 0, got " + std::to_string(step_scale));
  }
  if (init_sirt_iterations < 0) {
    fail("init_sirt_iterations must be >= 0, got " + std::to_string(init_sirt_iterations));
  }
}

namespace {

// Forward differences of f [nz, ny, nx, m] along `axis` (0..2), 0 at the last
// index, and the adjoint of that operator.
at::Tensor forward_difference(const at::Tensor& f, int64_t axis) {
  const int64_t n = f.size(axis);
  at::Tensor d = at::zeros_like(f);
  if (n > 1) d.slice(axis, 0, n - 1).copy_(f.slice(axis, 1) - f.slice(axis, 0, n - 1));
  return d;
}

at::Tensor forward_difference_adjoint(const at::Tensor& p, int64_t axis) {
  // p is 0 at the last index: (D^T p)_j = p_{j-1} - p_j, p_{-1} = 0.
  const int64_t n = p.size(axis);
  at::Tensor out = -p;
  if (n > 1) out.slice(axis, 1).add_(p.slice(axis, 0, n - 1));
  return out;
}

}  // namespace

ContinuousMultilabelingResult reconstruct_continuous_multilabeling(
    const Problem& problem, const ContinuousMultilabelingOptions& o,
    const ProgressCallback& progress) {
  o.validate();
  const baselines::DataTerm d = baselines::make_data_term(problem);
  const Problem& p = d.problem;
  const Projector& a = *p.projector;
  const VolumeGeometry& v = a.volume();
  const int64_t n = v.voxel_count();
  const int64_t m = static_cast<int64_t>(p.mu_per_mm.size());
  const at::Tensor mu = baselines::mu_tensor(p.mu_per_mm).reshape({m, 1});
  double mu_abs_max = 0.0, mu_abs_sum = 0.0;
  for (double x : p.mu_per_mm) {
    mu_abs_max = std::max(mu_abs_max, std::abs(x));
    mu_abs_sum += std::abs(x);
  }
  const std::vector<int64_t> axes = [&] {
    std::vector<int64_t> ax;
    if (v.nz > 1) ax.push_back(0);
    if (v.ny > 1) ax.push_back(1);
    if (v.nx > 1) ax.push_back(2);
    return ax;
  }();
  const double n_axes = static_cast<double>(std::max<size_t>(1, axes.size()));
  const double tv_weight = d.tv_factor * o.tv_weight;

  // Diagonal preconditioning (Pock & Chambolle 2011, alpha = 1) of
  // K = [A (. mu); grad]: sigma_r = 1 / (row sum of A * |mu|_1), sigma_tv =
  // 1/2, tau_i = 1 / (column sum of A * max|mu| + 2 D), the same for every
  // material of voxel i so that the primal prox stays the Euclidean simplex
  // projection (a smaller tau than the per-entry bound: still convergent).
  const at::Tensor used = (p.weights > 0).to(at::kFloat);
  const at::Tensor row_sum = a.forward(at::ones({n}, at::kFloat)).reshape({-1});
  const at::Tensor col_sum = a.back(used).reshape({n, 1});
  const at::Tensor sigma_data =
      o.step_scale * used / (row_sum * mu_abs_sum).clamp_min(1e-12);
  const double sigma_tv = o.step_scale * 0.5;
  const at::Tensor tau = 1.0 / (o.step_scale * (col_sum * mu_abs_max + 2.0 * n_axes));
  // F(z) = s sum w (z - b)^2 = sum (a_r / 2)(z - b)^2, a_r = 2 s w_r; prox of
  // sigma F*: q = (v - sigma b) / (1 + sigma / a_r); rays with w = 0 keep q = 0.
  const at::Tensor curvature = 2.0 * d.scale * p.weights;
  const at::Tensor data_shrink = used / (1.0 + sigma_data / curvature.clamp_min(1e-30));

  at::Tensor theta = baselines::soft_assignment(baselines::sirt_start(d, o.init_sirt_iterations),
                                                p.mu_per_mm);
  at::Tensor y = a.forward(at::matmul(theta, mu).reshape({-1})).reshape({-1});  // A Theta mu
  at::Tensor y_bar = y;
  at::Tensor theta_bar = theta;
  at::Tensor q = at::zeros_like(p.tau);
  std::vector<at::Tensor> dual(axes.size());
  for (auto& t : dual) t = at::zeros({v.nz, v.ny, v.nx, m}, at::kFloat);
  const double ramp = std::max(1.0, o.discretization_ramp * o.iterations);

  ContinuousMultilabelingResult r;
  for (int it = 0; it < o.iterations; ++it) {
    // Dual ascent at the extrapolated point.
    q = (q + sigma_data * (y_bar - p.tau)) * data_shrink;
    const at::Tensor grid_bar = theta_bar.reshape({v.nz, v.ny, v.nx, m});
    at::Tensor norm_sq = at::zeros({v.nz, v.ny, v.nx, 1}, at::kFloat);
    for (size_t k = 0; k < axes.size(); ++k) {
      dual[k] = dual[k] + sigma_tv * forward_difference(grid_bar, axes[k]);
      norm_sq = norm_sq + (dual[k] * dual[k]).sum(3, true);
    }
    if (tv_weight > 0) {
      const at::Tensor shrink = 1.0 / (at::sqrt(norm_sq) / tv_weight).clamp_min(1.0);
      for (auto& t : dual) t = t * shrink;
    } else {
      for (auto& t : dual) t.zero_();
    }
    // Primal descent: K^T of the duals, the linearized concave term, the
    // simplex projection.
    at::Tensor kt = a.back(q).reshape({n, 1}) * mu.reshape({1, m});
    at::Tensor div = at::zeros({v.nz, v.ny, v.nx, m}, at::kFloat);
    for (size_t k = 0; k < axes.size(); ++k) div = div + forward_difference_adjoint(dual[k], axes[k]);
    kt = kt + div.reshape({n, m});
    const double alpha = o.discretization_weight * std::min(1.0, it / ramp);
    at::Tensor next = (theta - tau * (kt - 2.0 * alpha * theta)).contiguous();
    project_rows_to_simplex_(next);
    const at::Tensor y_next = a.forward(at::matmul(next, mu).reshape({-1})).reshape({-1});
    theta_bar = 2.0 * next - theta;
    y_bar = 2.0 * y_next - y;
    theta = next;
    y = y_next;

    const at::Tensor e = y - p.tau;
    double loss = d.scale * (p.weights * e * e).sum().item<double>();
    if (tv_weight > 0) loss += tv_weight * baselines::smoothed_tv(theta, v, 1e-8).item<double>();
    if (!std::isfinite(loss)) {
      r.finite = false;
      break;
    }
    r.loss_history.push_back(loss);
    ++r.iterations;
    if (progress && !progress(it + 1, o.iterations)) break;
  }
  r.theta = theta.contiguous();
  r.labels = baselines::argmax_labels(theta, v);
  return r;
}

}  // namespace dxct::recon
