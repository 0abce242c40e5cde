// Shared pieces of the gradient-based baselines (tvr_dart_solver.h and the
// design-space baselines of the paper's Fig. 4: continuous_rounding_solver.h,
// entropy_relaxation_solver.h, gumbel_softmax_solver.h,
// continuous_multilabeling_solver.h):
//   - the normalized data term s sum_r w_r ((A x)_r - tau_r)^2 with
//     s = 1 / (mean_i c_i (mu_max - mu_min)^2), c = (A o A)^T w, exactly the
//     normalization of categorical_solver.h, so that one TV weight serves many
//     scene sizes and is comparable across the methods;
//   - total variation of a field [N, C] as autograd expressions (smoothed
//     sqrt(|grad|^2 + eps^2) - eps, as total_variation.h, and Huber), forward
//     differences inside the grid, the magnitude across all channels;
//   - a projected Adam loop over one tensor;
//   - the soft assignment of a SIRT start to materials, argmax labels.
// Everything here works on the CPU tensors of a prepared() Problem.
// Tests: test_design_space_baselines.cpp, test_tvr_dart_solver.cpp.
#pragma once

#include <functional>
#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon::baselines {

// What every baseline needs from a prepared problem.
struct DataTerm {
  Problem problem;           // prepared(): flat float32 tau and weights
  double scale = 1.0;        // s, see above
  double tv_factor = 1.0;    // 2 / (number of grid axes longer than 1)
  double mu_min = 0.0, mu_range = 1.0;  // 1/mm
};

// Prepares and validates the problem; throws std::invalid_argument when no ray
// with a non-zero weight crosses the volume (everything masked).
DataTerm make_data_term(const Problem& problem);

// s sum_r w_r ((A x)_r - tau_r)^2 for x in 1/mm (any shape with one value per
// voxel), differentiable with respect to x (backward through A^T).
at::Tensor data_loss(const DataTerm& d, const at::Tensor& x);

// sum_r w_r ((A x)_r - tau_r)^2 without autograd (optical depth^2).
double residual(const DataTerm& d, const at::Tensor& x);

// sum_i sqrt(sum_c sum_axes (f_{i+e,c} - f_{i,c})^2 + eps^2) - eps for a field
// [N, C] (or [N], one channel) on the volume's grid.
at::Tensor smoothed_tv(const at::Tensor& field, const VolumeGeometry& volume, double eps);

// sum_i h(|grad f|_i), h(t) = t^2 / (2 eps) for t <= eps, t - eps / 2 above
// (the Huber norm of TVR-DART).
at::Tensor huber_tv(const at::Tensor& field, const VolumeGeometry& volume, double eps);

struct AdamLoopOptions {
  double learning_rate = 1e-2;
  int iterations = 1000;
};

struct AdamLoopResult {
  std::vector<double> losses;  // objective before each step
  int iterations = 0;
  bool finite = true;  // false: the objective became NaN/inf (stopped)
};

// Minimizes objective(param, iteration) (a scalar with autograd; iteration is
// 0-based) with Adam over param ([any], float32, updated in place); after each
// step project(param) runs without autograd (may be empty). Stops early when
// progress returns false or the objective is not finite (param is then the
// last state with a finite objective).
AdamLoopResult adam_loop(at::Tensor& param,
                         const std::function<at::Tensor(const at::Tensor&, int)>& objective,
                         const std::function<void(at::Tensor&)>& project,
                         const AdamLoopOptions& options, const ProgressCallback& progress);

// A SIRT start (iterations of SirtSolver, clamped) in 1/mm, [N].
at::Tensor sirt_start(const DataTerm& d, int iterations);

// Soft assignment theta_ik proportional to exp(-((x_i - mu_k) / gap)^2), gap
// the smallest spacing of the materials ([N, m] float32).
at::Tensor soft_assignment(const at::Tensor& x, const std::vector<double>& mu);

// argmax_k theta_ik as uint8 [nz, ny, nx].
at::Tensor argmax_labels(const at::Tensor& theta, const VolumeGeometry& volume);

// The materials as a float32 tensor [m].
at::Tensor mu_tensor(const std::vector<double>& mu);

}  // namespace dxct::recon::baselines
