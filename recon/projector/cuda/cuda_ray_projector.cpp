#include "recon/projector/cuda/cuda_ray_projector.h"

#include <cstring>
#include <stdexcept>

#include <ATen/ATen.h>
#include <c10/cuda/CUDAStream.h>

#include "recon/projector/cuda/ray_kernels.h"
#include "recon/projector/kernel_geometry.h"

namespace dxct::recon {

namespace {

void check(int code, const char* what) {
  if (code != 0) {
    throw std::runtime_error(std::string("CUDA ") + what + " failed: " + cuda::error_string(code));
  }
}

}  // namespace

CudaRayProjector::CudaRayProjector(const ProjectionGeometry& geometry, const VolumeGeometry& volume)
    : Projector(geometry, volume) {
  const auto descs = projection_descs(geometry);
  const int64_t bytes = static_cast<int64_t>(descs.size() * sizeof(kernel::ProjectionDesc));
  at::Tensor host = at::empty({bytes}, at::TensorOptions().dtype(at::kByte));
  std::memcpy(host.data_ptr<uint8_t>(), descs.data(), static_cast<size_t>(bytes));
  projections_ = host.to(at::kCUDA);
}

at::Tensor CudaRayProjector::forward(const at::Tensor& volume_in) const {
  const at::Tensor x = check_volume(volume_in).to(at::kCUDA).contiguous();
  const auto& g = geometry();
  at::Tensor y = at::empty({g.projection_count(), g.rows, g.cols}, x.options());
  cuda::DeviceGeometry dg{grid_desc(volume()),
                          reinterpret_cast<const kernel::ProjectionDesc*>(projections_.data_ptr<uint8_t>()),
                          g.projection_count(), g.rows, g.cols, is_parallel(g.type)};
  void* stream = c10::cuda::getCurrentCUDAStream().stream();
  if (x.scalar_type() == at::kDouble) {
    check(cuda::forward_f64(dg, x.data_ptr<double>(), y.data_ptr<double>(), stream), "forward");
  } else {
    check(cuda::forward_f32(dg, x.data_ptr<float>(), y.data_ptr<float>(), stream), "forward");
  }
  return y.to(volume_in.device());
}

at::Tensor CudaRayProjector::back_impl(const at::Tensor& y_in, bool squared) const {
  const at::Tensor y = check_sinogram(y_in).to(at::kCUDA).contiguous();
  const auto& v = volume();
  const auto& g = geometry();
  at::Tensor x = at::zeros({v.nz, v.ny, v.nx}, y.options());
  cuda::DeviceGeometry dg{grid_desc(v),
                          reinterpret_cast<const kernel::ProjectionDesc*>(projections_.data_ptr<uint8_t>()),
                          g.projection_count(), g.rows, g.cols, is_parallel(g.type)};
  void* stream = c10::cuda::getCurrentCUDAStream().stream();
  if (y.scalar_type() == at::kDouble) {
    check(cuda::back_f64(dg, y.data_ptr<double>(), x.data_ptr<double>(), squared, stream), "back projection");
  } else {
    check(cuda::back_f32(dg, y.data_ptr<float>(), x.data_ptr<float>(), squared, stream), "back projection");
  }
  return x.to(y_in.device());
}

at::Tensor CudaRayProjector::back(const at::Tensor& s) const { return back_impl(s, false); }
at::Tensor CudaRayProjector::back_squared(const at::Tensor& w) const { return back_impl(w, true); }

}  // namespace dxct::recon
