// Matrix-free CPU projector: every call traces the rays again (3D DDA).
// Forward is parallel over rays; back projections accumulate into one buffer
// per worker thread and sum them, so there are no races.
#pragma once

#include <vector>

#include "recon/projector/projector.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

class CpuRayProjector final : public Projector {
 public:
  CpuRayProjector(const ProjectionGeometry& geometry,
                  const VolumeGeometry& volume);
  at::Tensor forward(const at::Tensor& volume) const override;
  at::Tensor back(const at::Tensor& sinogram) const override;
  at::Tensor back_squared(const at::Tensor& weights) const override;
  std::string name() const override { return "cpu-ray"; }

 private:
  template <class T, bool Squared>
  at::Tensor back_impl(const at::Tensor& sinogram) const;

  kernel::GridDesc grid_;
  std::vector<kernel::ProjectionDesc> projections_;
  bool parallel_;
};

}  // namespace dxct::recon
