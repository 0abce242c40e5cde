// A projector restricted to a support: voxels outside the mask are known to
// be empty (attenuation 0, e.g. air around an object whose outline is
// known). A = A_inner diag(m):
//   forward(x) = A_inner (m o x),  back(y) = m o A_inner^T y,
//   back_squared(w) = m o (A_inner o A_inner)^T w      (m is 0/1).
// It is an exact adjoint pair when the inner one is. Solvers see zero data
// gradient outside the support; callers set those voxels' labels to the
// empty material. Tests: tests/recon/test_masked_projector.cpp.
#pragma once

#include <memory>

#include "recon/projector/projector.h"

namespace dxct::recon {

class MaskedProjector : public Projector {
 public:
  // mask: voxel_count() values, 0 or 1 (float32, any shape); throws
  // std::invalid_argument on a wrong size or values other than 0 and 1.
  MaskedProjector(std::unique_ptr<Projector> inner, const at::Tensor& mask);

  at::Tensor forward(const at::Tensor& volume) const override;
  at::Tensor back(const at::Tensor& sinogram) const override;
  at::Tensor back_squared(const at::Tensor& weights) const override;
  std::string name() const override;

  const at::Tensor& mask() const { return mask_; }  // [nz, ny, nx] float32

 private:
  at::Tensor masked(const at::Tensor& volume) const;
  std::unique_ptr<Projector> inner_;
  at::Tensor mask_;
};

}  // namespace dxct::recon
