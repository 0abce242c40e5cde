// DART (Batenburg & Sijbers 2011) on the shared projectors: a SIRT start,
// then per DART iteration
//   1. segment x at the midpoints between the known coefficients (s);
//   2. free the boundary voxels (a neighbour in the 3x3 / 3x3x3 window has
//      another label) plus each other voxel with probability free_probability;
//   3. fix the rest at s, subtract their projection from the data, and run
//      sirt_iterations SIRT steps on the free voxels only (the row and column
//      sums restricted to them);
//   4. smooth the free voxels: x <- (1 - smoothing) x + smoothing * mean of
//      the 3x3 (3x3x3) neighbourhood.
// Output: the final segmentation (labels) and x (1/mm). Tests:
// test_dart_solver.cpp.
#pragma once

#include <cstdint>

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct DartOptions {
  int sirt_start_iterations = 200;
  int dart_iterations = 50;
  int sirt_iterations = 5;  // per DART iteration, on the free voxels
  double free_probability = 0.15;
  double smoothing = 0.1;  // as ASTRA's DART toolbox
  uint64_t seed = 0;
  void validate() const;
};

struct DartResult {
  at::Tensor mu;      // [nz, ny, nx] float32
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;  // DART iterations done
};

DartResult reconstruct_dart(const Problem& problem, const DartOptions& options,
                            const ProgressCallback& progress = {});

}  // namespace dxct::recon
