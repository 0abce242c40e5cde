#include "recon/projector/masked_projector.h"

#include <stdexcept>

#include <ATen/ATen.h>

namespace dxct::recon {

namespace {
const Projector& required(const std::unique_ptr<Projector>& p) {
  if (!p) throw std::invalid_argument("MaskedProjector needs an inner projector");
  return *p;
}
}  // namespace

MaskedProjector::MaskedProjector(std::unique_ptr<Projector> inner, const at::Tensor& mask)
    : Projector(required(inner).geometry(), required(inner).volume()), inner_(std::move(inner)) {
  const auto& v = inner_->volume();
  if (!mask.defined() || mask.numel() != v.voxel_count()) {
    throw std::invalid_argument("the support mask must have one value per voxel (" +
                                std::to_string(v.voxel_count()) + ")");
  }
  mask_ = mask.to(at::kFloat).reshape({v.nz, v.ny, v.nx}).contiguous();
  if (!((mask_ == 0) | (mask_ == 1)).all().item<bool>()) {
    throw std::invalid_argument("the support mask must hold only 0 and 1");
  }
}

at::Tensor MaskedProjector::masked(const at::Tensor& volume) const {
  return volume * mask_.to(volume.dtype()).reshape(volume.sizes());
}

at::Tensor MaskedProjector::forward(const at::Tensor& volume) const {
  return inner_->forward(masked(check_volume(volume)));
}

at::Tensor MaskedProjector::back(const at::Tensor& sinogram) const {
  const at::Tensor b = inner_->back(sinogram);
  return b * mask_.to(b.dtype());
}

at::Tensor MaskedProjector::back_squared(const at::Tensor& weights) const {
  const at::Tensor c = inner_->back_squared(weights);
  return c * mask_.to(c.dtype());
}

std::string MaskedProjector::name() const { return inner_->name() + "+support"; }

}  // namespace dxct::recon
