// Matrix-free projector on a CUDA device (built when the libtorch found is a
// CUDA build). Tensors on the current CUDA device are projected in place;
// CPU tensors (the solvers' own, which run on the CPU) are copied to the
// device and the result back. The kernels are in ray_kernels.cu behind a
// plain-C boundary (ray_kernels.h).
#pragma once

#include <ATen/Tensor.h>

#include "recon/projector/projector.h"

namespace dxct::recon {

class CudaRayProjector final : public Projector {
 public:
  CudaRayProjector(const ProjectionGeometry& geometry, const VolumeGeometry& volume);
  at::Tensor forward(const at::Tensor& volume) const override;
  at::Tensor back(const at::Tensor& sinogram) const override;
  at::Tensor back_squared(const at::Tensor& weights) const override;
  std::string name() const override { return "cuda-ray"; }

 protected:
  bool on_cuda() const override { return true; }

 private:
  at::Tensor back_impl(const at::Tensor& y, bool squared) const;
  at::Tensor projections_;  // device bytes holding kernel::ProjectionDesc[n_proj]
};

}  // namespace dxct::recon
