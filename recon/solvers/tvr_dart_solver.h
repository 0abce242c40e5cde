// TVR-DART (Zhuge, Palenstijn & Batenburg 2016) on the shared projectors.
//
// A continuous volume u is mapped through the soft segmentation
//   S(u) = g_0 + sum_j (g_{j+1} - g_j) sigmoid(2 k_j (u - t_j)),
//   t_j = (g_j + g_{j+1}) / 2,  k_j = K / (g_{j+1} - g_j),
// a smooth step between the sorted gray levels g_j, and the objective
//   F(u) = s sum_r w_r ((A S(u))_r - tau_r)^2 + (2 / D) lambda HuberTV(S(u) / dmu)
// is minimized with L-BFGS (torch::optim::LBFGS, history 5, strong-Wolfe
// line search). With the gray levels fixed the objective and its gradient
// are evaluated in closed form (tvr_dart_objective.h: one forward and one back
// projection); the joint gray-level stage (and a CUDA projector) goes through
// autograd. Labels: u thresholded at the t_j.
//
// Choices, against the reference TVRDART.py (astra-toolbox ContributedTools)
// and the paper (section 4.4):
//   - K relative to the gray-level gaps, the logistic 1 / (1 + exp(-2 k x))
//     and the thresholds at the midpoints, as the reference. Default K = 4,
//     the reference's default (DT(K=4)); the paper used 8 on its synthetic
//     phantoms and 0.1 on real data. Measured here (128^2 5-material phantom,
//     20 views, 1000 iterations) K = 4 reached ~0.96 where K = 8 was a few
//     points lower on 64^2: sharper steps flatten S' away from the thresholds
//     and L-BFGS stalls in more local minima.
//   - Huber norm of the isotropic forward-difference gradient (zero across the
//     grid's faces), eps = 1e-4, as the reference. The reference works on
//     data divided by max(SIRT) so that gray levels are near [0, 1]; here u,
//     S and the gray levels are measured in units of dmu = mu_max - mu_min
//     relative to mu_min (S / dmu in [0, 1]), so eps has the same meaning.
//   - Data normalization: the reference's unnormalized sum of squares grows
//     with the number of rays, so its lambda (10 in the reference, 1e-3 in the
//     paper, which uses its own scaling) does not carry across scene sizes.
//     Here the data term is normalized as categorical_solver.h does (s = 1 /
//     (mean_i c_i dmu^2), c = (A o A)^T w) and lambda is relative to that, so
//     tv_weight is comparable to CategoricalOptions::tv_weight.
//   - Start: SIRT (recon::SirtSolver, 200 iterations, clamped), as the
//     reference's DT() workflow.
//   - Gray levels: known (the Problem's mu) by default. With
//     estimate_gray_levels the reference's two-stage schedule is kept in
//     spirit: stage 1 optimizes u and the gray levels jointly (the gray levels
//     as extra parameters of the same L-BFGS; the reference alternates 2
//     L-BFGS steps on u with 5 on the parameters), stage 2 reconstructs with
//     the estimated gray levels fixed. The lowest gray level is estimated too
//     (the reference pins the background at 0); K is not estimated.
// Tests: test_tvr_dart_solver.cpp.
#pragma once

#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct TvrDartOptions {
  double sharpness = 4.0;      // K, relative to each gray-level gap
  double tv_weight = 0.01;     // lambda, relative to the normalized data term
  double huber_epsilon = 1e-4; // in units of mu_max - mu_min
  int iterations = 1000;       // L-BFGS iterations (stage 2; the paper caps at 10,000)
  int history_size = 5;
  int sirt_start_iterations = 200;
  bool estimate_gray_levels = false;
  int estimation_iterations = 300;          // stage 1 L-BFGS iterations (joint u, g)
  std::vector<double> initial_gray_levels;  // 1/mm, label order; empty: mu_per_mm
  // A stage stops after evaluations_per_iteration x its iterations objective
  // evaluations (0: no limit). The strong-Wolfe line search takes about 1.2
  // evaluations per iteration on the synthetic phantoms and on HTC2022's ta
  // (181 views), but 5 on the test sinogram 01a, where 1000 iterations took
  // 707 s instead of about 100 (both measured before session 21, with the
  // float32 autograd objective; the closed-form one in double takes 1.15 on
  // the test's disc scene); the budget keeps such data from stalling a
  // run without binding on the others. Checked between L-BFGS iterations;
  // one line search can go up to 25 evaluations past it.
  double evaluations_per_iteration = 3.0;
  void validate() const;  // throws std::invalid_argument naming the option
};

struct TvrDartResult {
  at::Tensor mu;       // [nz, ny, nx] float32, S(u) in 1/mm
  at::Tensor labels;   // [nz, ny, nx] uint8
  int iterations = 0;  // L-BFGS iterations, both stages
  int evaluations = 0;  // objective and gradient evaluations, both stages
  bool budget_reached = false;  // a stage stopped at its evaluation budget
  std::vector<double> gray_levels_per_mm;  // label order (estimated or given)
  std::vector<double> loss_history;        // objective after each chunk of iterations
  bool finite = true;  // false: the objective became NaN/inf (stopped)
};

TvrDartResult reconstruct_tvr_dart(const Problem& problem, const TvrDartOptions& options,
                                   const ProgressCallback& progress = {});

}  // namespace dxct::recon
