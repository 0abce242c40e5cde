// CPU projector with a cached sparse system matrix: the rays are traced once
// (3D DDA, the same kernel as CpuRayProjector) into a CSR matrix A and its
// transpose; forward and back projections are then sparse products, parallel
// over rays (A) and over voxels (A^T), without races. Exact adjoint: both
// products use the same stored lengths. Memory: 16 bytes per nonzero.
#pragma once

#include <cstdint>
#include <vector>

#include "recon/projector/projector.h"

namespace dxct::recon {

class CpuMatrixProjector final : public Projector {
 public:
  CpuMatrixProjector(const ProjectionGeometry& geometry,
                     const VolumeGeometry& volume);
  at::Tensor forward(const at::Tensor& volume) const override;
  at::Tensor back(const at::Tensor& sinogram) const override;
  at::Tensor back_squared(const at::Tensor& weights) const override;
  std::string name() const override { return "cpu-matrix"; }

  int64_t nonzeros() const { return static_cast<int64_t>(values_.size()); }
  // An upper bound of the nonzeros a geometry would need (for the budget).
  static double estimate_nonzeros(const ProjectionGeometry& geometry,
                                  const VolumeGeometry& volume);

 private:
  template <class T, bool Squared>
  at::Tensor back_impl(const at::Tensor& sinogram) const;

  // A: rows = rays.
  std::vector<int64_t> row_start_;
  std::vector<int32_t> columns_;
  std::vector<float> values_;
  // A^T: rows = voxels.
  std::vector<int64_t> t_row_start_;
  std::vector<int32_t> t_columns_;
  std::vector<float> t_values_;
};

}  // namespace dxct::recon
