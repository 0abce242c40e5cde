// SIRT (Gilbert 1972) on the shared projectors, clamped to [mu_min, mu_max]:
//   x <- clamp(x + C A^T (W R (p - A x)))
// with R = 1 / (A 1) (inverse ray lengths), C = 1 / (A^T w) (inverse weighted
// column sums) and W = diag(w) (left-out rays have w = 0). Units: x in 1/mm,
// p in optical depth. The discrete result thresholds x at the midpoints
// between the known coefficients. Tests: test_sirt_solver.cpp.
#pragma once

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

// SIRT's normalizations restricted to the voxels in mask (a 0/1 volume;
// undefined: all voxels): row_inv = w / (A mask) and col_inv =
// mask / (A^T w), 0 where a sum is 0. back_weights is A^T w (callers that
// need it repeatedly compute it once).
struct SirtWeights {
  at::Tensor row_inv;  // [rays]
  at::Tensor col_inv;  // [nz, ny, nx]
};
SirtWeights sirt_weights(const Projector& projector, const at::Tensor& weights,
                         const at::Tensor& back_weights, const at::Tensor& mask = {});

struct SirtOptions {
  int iterations = 200;
  bool clamp = true;  // to [mu_min, mu_max]
};

struct SirtResult {
  at::Tensor mu;      // [nz, ny, nx] float32, 1/mm
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  double residual = 0.0;  // sum_r w_r (A x - p)_r^2
};

class SirtSolver {
 public:
  explicit SirtSolver(const Problem& problem, SirtOptions options = {});
  void step();
  const at::Tensor& mu() const { return x_; }
  double residual() const;
  SirtResult run(const ProgressCallback& progress = {});

 private:
  Problem problem_;
  SirtOptions options_;
  at::Tensor x_;
  SirtWeights norm_;
  double lo_, hi_;
  int done_ = 0;
};

}  // namespace dxct::recon
