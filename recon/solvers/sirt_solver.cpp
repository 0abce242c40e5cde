#include "recon/solvers/sirt_solver.h"

#include <algorithm>

#include <ATen/ATen.h>

namespace dxct::recon {

SirtSolver::SirtSolver(const Problem& problem, SirtOptions options)
    : problem_(problem), options_(options) {
  validate_problem(problem_);
  const Projector& a = *problem_.projector;
  const auto& vol = a.volume();
  problem_.tau = problem_.tau.reshape({-1}).to(at::kFloat).contiguous();
  problem_.weights = problem_.weights.reshape({-1}).to(at::kFloat).contiguous();
  // Left-out rays carry no data; keep their tau finite so 0 * tau stays 0.
  problem_.tau = at::where(problem_.weights > 0, problem_.tau, at::zeros_like(problem_.tau));
  lo_ = *std::min_element(problem_.mu_per_mm.begin(), problem_.mu_per_mm.end());
  hi_ = *std::max_element(problem_.mu_per_mm.begin(), problem_.mu_per_mm.end());
  const at::Tensor ones = at::ones({vol.voxel_count()}, problem_.tau.options());
  const at::Tensor row_sum = a.forward(ones).reshape({-1});
  row_inv_ = at::where(row_sum > 0, problem_.weights / row_sum.clamp_min(1e-30),
                       at::zeros_like(row_sum));
  const at::Tensor col_sum = a.back(problem_.weights).reshape({-1});
  col_inv_ = at::where(col_sum > 0, 1.0 / col_sum.clamp_min(1e-30), at::zeros_like(col_sum));
  x_ = at::zeros({vol.nz, vol.ny, vol.nx}, problem_.tau.options());
  if (options_.clamp) x_.clamp_(lo_, hi_);
}

void SirtSolver::step() {
  const Projector& a = *problem_.projector;
  const at::Tensor r = (problem_.tau - a.forward(x_).reshape({-1})) * row_inv_;
  x_.add_(a.back(r).reshape(x_.sizes()) * col_inv_.reshape(x_.sizes()));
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
