// The categorical method's per-voxel work fused into one parallel pass over
// the voxels (after the forward and back projection of a step):
//   ideal gradient in closed form (categorical_solver.h) + tv_weight * dTV,
//   modified natural gradient g - <g, theta> (or the natural gradient
//   theta o (g - <g, theta>)), the optimizer update (Adam, SGD or SGD with
//   momentum, the same formulas as torch::optim's), the Euclidean projection
//   onto the simplex and the next expectation surrogate sum_k theta_k mu_k.
// Fusing keeps a step at the cost of a SIRT step (the separate tensor ops
// cost three times the projections on a 256^2 scan). Theta is read from
// `theta` and written to `theta_next` (neighbours must see the old values).
// Tests: test_categorical_update.cpp (against torch::optim).
#pragma once

#include <cstdint>

#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/total_variation_kernel.h"

namespace dxct::recon {

struct OptimizerSettings {
  OptimizerKind kind = OptimizerKind::adam;
  double learning_rate = 2e-2;
  double momentum = 0.9;
  double beta1 = 0.9, beta2 = 0.999, epsilon = 1e-8;  // Adam
};

struct FusedUpdate {
  const float* theta = nullptr;    // [N, m]
  float* theta_next = nullptr;     // [N, m]
  const float* b = nullptr;        // [N] A^T (w o e)
  const float* c = nullptr;        // [N] (A o A)^T w
  const float* mu_hat = nullptr;   // [N] surrogate values that gave e
  float* mu_hat_next = nullptr;    // [N] expectation under theta_next (optional)
  const float* inv_norm = nullptr;   // [N] TV 1/norm (null: no TV)
  tv::Grid grid{};
  const double* mu = nullptr;      // [m]
  double scale = 1.0;              // data-term normalization s
  double tv_weight = 0.0;
  bool natural = false;            // natural instead of modified natural
  OptimizerSettings optimizer;
  float* moment1 = nullptr;        // [N, m] Adam exp_avg / SGD momentum buffer
  float* moment2 = nullptr;        // [N, m] Adam exp_avg_sq
  int64_t step = 1;                // 1-based, for Adam's bias correction
  // Offsets (categorical_solver.h, OffsetOptions): null delta = off. delta is
  // updated in place (no neighbour reads it); the candidates of theta's
  // gradient and mu_hat_next use mu_k + delta_ik.
  float* delta = nullptr;              // [N, m] 1/mm
  float* delta_moment1 = nullptr;      // [N, m] on z = delta / sigma
  float* delta_moment2 = nullptr;      // [N, m] (Adam)
  const int64_t* surrogate_index = nullptr;  // [N] mode/sample; null: expectation
  const double* offset_sigma = nullptr;      // [m] 1/mm
  double offset_weight = 0.0;
  OptimizerSettings offset_optimizer;
  int64_t offset_step = 1;
};

void fused_categorical_update(const FusedUpdate& u);

}  // namespace dxct::recon
