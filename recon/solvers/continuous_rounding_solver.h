// Design-space baseline (b) of the paper's Fig. 4: continuous optimization of
// the attenuation with rounding. Objective, for x in [mu_min, mu_max] (1/mm):
//   F(x) = s sum_r w_r ((A x)_r - tau_r)^2 + (2 / D) tv_weight TV_eps(x / dmu)
// (s and the TV factor as categorical_solver.h, dmu = mu_max - mu_min,
// TV_eps the smoothed isotropic TV of baseline_support.h), minimized by Adam
// on u = (x - mu_min) / dmu with projection onto [0, 1] after each step, from a
// SIRT start; then x is thresholded at the midpoints between the materials
// (recon::threshold_labels). The rounding is not part of the optimization,
// which is the formulation's weakness the paper points out.
// Tests: test_design_space_baselines.cpp.
#pragma once

#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct ContinuousRoundingOptions {
  double learning_rate = 1e-2;  // Adam, on u in [0, 1]
  int iterations = 1000;
  double tv_weight = 0.01;      // relative to the normalized data term
  double tv_epsilon = 1e-3;     // units of dmu
  int init_sirt_iterations = 50;
  void validate() const;  // throws std::invalid_argument naming the option
};

struct ContinuousRoundingResult {
  at::Tensor mu;      // [nz, ny, nx] float32, 1/mm
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  std::vector<double> loss_history;  // F before each step
  bool finite = true;
};

ContinuousRoundingResult reconstruct_continuous_rounding(const Problem& problem,
                                                         const ContinuousRoundingOptions& options,
                                                         const ProgressCallback& progress = {});

}  // namespace dxct::recon
