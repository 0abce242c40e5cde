// Design-space baseline (e) of the paper's Fig. 4: continuous multilabeling in
// the style of Zisler, Petra, Schnoerr & Schnoerr (2016). The relaxed
// assignment Theta (per voxel a point of the simplex) minimizes
//   F_t(Theta) = s sum_r w_r ((A Theta mu)_r - tau_r)^2
//              + (2 / D) tv_weight sum_i |(grad Theta)_i|            (TV, not smoothed)
//              + alpha_t sum_i (1 - |theta_i|^2)                     (concave: discreteness)
// by the first-order primal-dual algorithm of Chambolle & Pock (2011) with
// the diagonal preconditioning of Pock & Chambolle (2011): one dual variable
// for the data term (its prox in closed form, so the data term is handled
// exactly, not linearized) and one for the TV, the primal prox the Euclidean
// projection onto the simplex. The concave term is linearized at the current
// iterate (a DC step), its weight alpha_t ramped linearly from 0 to
// discretization_weight over the first discretization_ramp fraction of the
// iterations: the balance between data and discretization is the method's
// known sensitivity. s and D as categorical_solver.h. Start: a soft
// assignment of a SIRT start. Labels argmax_k theta_ik. One forward and one
// back projection per iteration.
// Tests: test_design_space_baselines.cpp.
#pragma once

#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct ContinuousMultilabelingOptions {
  int iterations = 1000;
  double tv_weight = 0.03;            // relative to the normalized data term
  double discretization_weight = 1.0; // alpha at the end of the ramp, per voxel
  double discretization_ramp = 0.8;   // fraction of the iterations, (0, 1]
  double step_scale = 1.0;            // sigma = step_scale sigma0, tau = tau0 / step_scale
  int init_sirt_iterations = 50;
  void validate() const;  // throws std::invalid_argument naming the option
};

struct ContinuousMultilabelingResult {
  at::Tensor theta;   // [N, m] float32
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  // s sum w e^2 + (2 / D) tv_weight TV(Theta) after each iteration (without
  // the ramped concave term).
  std::vector<double> loss_history;
  bool finite = true;
};

ContinuousMultilabelingResult reconstruct_continuous_multilabeling(
    const Problem& problem, const ContinuousMultilabelingOptions& options,
    const ProgressCallback& progress = {});

}  // namespace dxct::recon
