// Plain-C boundary of the CUDA projector kernels: device pointers, sizes and
// the kernels' geometry structs (recon/projector/ray_tracing.h); no libtorch.
// Every function launches on the given stream, checks the launch and returns
// cudaSuccess or the CUDA error code (as int, so this header needs no CUDA
// headers).
#pragma once

#include <stdint.h>

#include "recon/projector/ray_tracing.h"

namespace dxct::recon::cuda {

struct DeviceGeometry {
  kernel::GridDesc grid;
  const kernel::ProjectionDesc* projections;  // device array [n_proj]
  int64_t n_proj, rows, cols;
  bool parallel;
};

// y[r] = sum_i A_ri x[i]
int forward_f32(const DeviceGeometry& g, const float* x, float* y, void* stream);
int forward_f64(const DeviceGeometry& g, const double* x, double* y, void* stream);
// x[i] += sum_r A_ri y[r]   (squared: A_ri^2); x must be zeroed first.
int back_f32(const DeviceGeometry& g, const float* y, float* x, bool squared, void* stream);
int back_f64(const DeviceGeometry& g, const double* y, double* x, bool squared, void* stream);
const char* error_string(int code);

}  // namespace dxct::recon::cuda
