// Design-space baseline (c) of the paper's Fig. 4: convex combinations of the
// reference materials with a discreteness-promoting entropy penalty
// (Gkioulekas et al. 2013; Nindel et al. 2021). Per voxel theta_i on the
// simplex, the blended attenuation mu_hat = Theta mu enters the data term:
//   F_t(Theta) = s sum_r w_r ((A Theta mu)_r - tau_r)^2
//              + (2 / D) tv_weight TV_eps(Theta)
//              + beta_t sum_i H(theta_i),   H(theta) = -sum_k theta_k log theta_k,
// with beta_t ramped linearly from 0 to entropy_weight over the first
// entropy_ramp fraction of the iterations (the blend is fitted first, then
// pushed to a vertex), s and D as categorical_solver.h. Adam on Theta from a
// soft assignment of a SIRT start, Euclidean projection onto the simplex
// after each step; labels argmax_k theta_ik.
// Tests: test_design_space_baselines.cpp.
#pragma once

#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct EntropyRelaxationOptions {
  double learning_rate = 2e-2;  // Adam, on Theta
  int iterations = 1000;
  double tv_weight = 0.03;      // relative to the normalized data term
  double tv_epsilon = 1e-3;
  double entropy_weight = 0.05; // beta at the end of the ramp, per voxel
  double entropy_ramp = 0.8;    // fraction of the iterations to reach it, (0, 1]
  int init_sirt_iterations = 50;
  void validate() const;  // throws std::invalid_argument naming the option
};

struct EntropyRelaxationResult {
  at::Tensor theta;   // [N, m] float32
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  std::vector<double> loss_history;  // F_t before each step
  bool finite = true;
};

EntropyRelaxationResult reconstruct_entropy_relaxation(const Problem& problem,
                                                       const EntropyRelaxationOptions& options,
                                                       const ProgressCallback& progress = {});

}  // namespace dxct::recon
