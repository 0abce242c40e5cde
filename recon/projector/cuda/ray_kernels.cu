// CUDA kernels of the matrix-free projector: one thread per ray, the same
// traversal as the CPU (recon/projector/ray_tracing.h). The back projection
// accumulates with atomicAdd (double atomics need compute capability 6.0).
#include "recon/projector/cuda/ray_kernels.h"

#include <cuda_runtime.h>

namespace dxct::recon::cuda {

namespace {

constexpr int kThreads = 256;

__device__ inline kernel::Ray ray_of(const DeviceGeometry& g, int64_t r) {
  const int64_t per_proj = g.rows * g.cols;
  const int64_t p = r / per_proj, rc = r % per_proj;
  return kernel::make_ray(g.projections[p], g.parallel, rc / g.cols, rc % g.cols, g.rows, g.cols);
}

template <class T>
__global__ void forward_kernel(DeviceGeometry g, const T* __restrict__ x, T* __restrict__ y) {
  const int64_t r = static_cast<int64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (r >= g.n_proj * g.rows * g.cols) return;
  double sum = 0.0;
  kernel::trace(g.grid, ray_of(g, r), [&](int64_t i, double len) {
    sum += len * static_cast<double>(x[i]);
  });
  y[r] = static_cast<T>(sum);
}

template <class T>
__global__ void back_kernel(DeviceGeometry g, const T* __restrict__ y, T* __restrict__ x,
                            bool squared) {
  const int64_t r = static_cast<int64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
  if (r >= g.n_proj * g.rows * g.cols) return;
  const double w = static_cast<double>(y[r]);
  if (w == 0.0) return;
  kernel::trace(g.grid, ray_of(g, r), [&](int64_t i, double len) {
    atomicAdd(&x[i], static_cast<T>(squared ? w * len * len : w * len));
  });
}

unsigned blocks_for(const DeviceGeometry& g) {
  const int64_t rays = g.n_proj * g.rows * g.cols;
  return static_cast<unsigned>((rays + kThreads - 1) / kThreads);
}

template <class T>
int launch_forward(const DeviceGeometry& g, const T* x, T* y, void* stream) {
  if (g.n_proj * g.rows * g.cols == 0) return cudaSuccess;
  forward_kernel<T><<<blocks_for(g), kThreads, 0, static_cast<cudaStream_t>(stream)>>>(g, x, y);
  return static_cast<int>(cudaGetLastError());
}

template <class T>
int launch_back(const DeviceGeometry& g, const T* y, T* x, bool squared, void* stream) {
  if (g.n_proj * g.rows * g.cols == 0) return cudaSuccess;
  back_kernel<T><<<blocks_for(g), kThreads, 0, static_cast<cudaStream_t>(stream)>>>(g, y, x, squared);
  return static_cast<int>(cudaGetLastError());
}

}  // namespace

int forward_f32(const DeviceGeometry& g, const float* x, float* y, void* s) { return launch_forward(g, x, y, s); }
int forward_f64(const DeviceGeometry& g, const double* x, double* y, void* s) { return launch_forward(g, x, y, s); }
int back_f32(const DeviceGeometry& g, const float* y, float* x, bool sq, void* s) { return launch_back(g, y, x, sq, s); }
int back_f64(const DeviceGeometry& g, const double* y, double* x, bool sq, void* s) { return launch_back(g, y, x, sq, s); }
const char* error_string(int code) { return cudaGetErrorString(static_cast<cudaError_t>(code)); }

}  // namespace dxct::recon::cuda
