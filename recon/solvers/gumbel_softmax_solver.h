// Design-space baseline (d) of the paper's Fig. 4 (Eq. 10): Gumbel-Softmax
// (Jang et al. 2017). Per voxel logits l_i, theta_i = softmax(l_i); each step
// draws G_ik ~ Gumbel(0, 1) and relaxed one-hots
//   X_i = softmax((log theta_i + G_i) / T_t),
// and minimizes
//   F_t(l) = s sum_r w_r ((A X mu)_r - tau_r)^2 + (2 / D) tv_weight TV_eps(theta)
// with Adam on l. The temperature is annealed geometrically from
// temperature_start to temperature_end over the iterations (high: explore,
// low: nearly discrete samples). s and D as categorical_solver.h. Start: logits
// log of a soft assignment of a SIRT start. Labels argmax_k l_ik.
// Tests: test_design_space_baselines.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct GumbelSoftmaxOptions {
  double learning_rate = 5e-2;  // Adam, on the logits
  int iterations = 1000;
  double temperature_start = 1.0;
  double temperature_end = 0.05;
  double tv_weight = 0.05;      // relative to the normalized data term
  double tv_epsilon = 1e-3;
  int init_sirt_iterations = 50;
  uint64_t seed = 0;
  void validate() const;  // throws std::invalid_argument naming the option
};

struct GumbelSoftmaxResult {
  at::Tensor theta;   // [N, m] float32, softmax of the logits
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  std::vector<double> loss_history;  // F_t of each step's sample
  bool finite = true;
};

// T_t for step t of `iterations` (geometric from start to end).
double gumbel_temperature(const GumbelSoftmaxOptions& options, int step);

GumbelSoftmaxResult reconstruct_gumbel_softmax(const Problem& problem,
                                               const GumbelSoftmaxOptions& options,
                                               const ProgressCallback& progress = {});

}  // namespace dxct::recon
