#include "recon/solvers/sirt_solver.h"

#include <tuple>

#include <ATen/ATen.h>

#include "recon/solvers/measured_rays.h"

namespace dxct::recon {

SirtWeights sirt_weights(const Projector& a, const at::Tensor& weights,
                         const at::Tensor& back_weights, const at::Tensor& mask) {
  const auto& vol = a.volume();
  const at::Tensor m = mask.defined() ? mask.reshape({vol.nz, vol.ny, vol.nx})
                                      : at::ones({vol.nz, vol.ny, vol.nx}, weights.options());
  const at::Tensor row_sum = a.forward(m).reshape({-1});
  const at::Tensor col_sum = back_weights.reshape(m.sizes()) * m;
  SirtWeights out;
  out.row_inv = at::where(row_sum > 0, weights / row_sum.clamp_min(1e-30), at::zeros_like(row_sum));
  out.col_inv = at::where(col_sum > 0, m / col_sum.clamp_min(1e-30), at::zeros_like(col_sum));
  return out;
}

SirtSolver::SirtSolver(const Problem& problem, SirtOptions options)
    : problem_(prepared(problem)), options_(options) {
  const Projector& a = *problem_.projector;
  const auto& vol = a.volume();
  std::tie(lo_, hi_) = mu_range(problem_.mu_per_mm);
  const at::Tensor back_weights = a.back(problem_.weights);
  require_measured_rays(back_weights.sum().item<double>());
  norm_ = sirt_weights(a, problem_.weights, back_weights);
  x_ = at::zeros({vol.nz, vol.ny, vol.nx}, problem_.tau.options());
  if (options_.clamp) x_.clamp_(lo_, hi_);
}

void SirtSolver::step() {
  const Projector& a = *problem_.projector;
  const at::Tensor r = (problem_.tau - a.forward(x_).reshape({-1})) * norm_.row_inv;
  x_.add_(a.back(r).reshape(x_.sizes()) * norm_.col_inv);
  if (options_.clamp) x_.clamp_(lo_, hi_);
  ++done_;
}

double SirtSolver::residual() const {
  const at::Tensor e = problem_.projector->forward(x_).reshape({-1}) - problem_.tau;
  return (problem_.weights * e * e).sum().item<double>();
}

SirtResult SirtSolver::run(const ProgressCallback& progress) {
  for (int it = 0; it < options_.iterations; ++it) {
    step();
    if (progress && !progress(it + 1, options_.iterations)) break;
  }
  SirtResult out;
  out.mu = x_.clone();
  out.labels = threshold_labels(x_, problem_.mu_per_mm);
  out.iterations = done_;
  out.residual = residual();
  return out;
}

}  // namespace dxct::recon
