// CPU projector over matrix rows traced per view (recon/projector/matrix_rows.h),
// for the live pipeline: each view's rows are traced once when the view
// arrives and shared by every later round, so assembling a round's
// projector costs nothing (no tracing, no transpose).
//
// Forward: sparse rows, parallel over rays. Back projections scatter each
// view's rows into one of a fixed number of partial volumes (views split
// into contiguous chunks, one partial volume each, in the input's precision),
// then sum the partials in chunk order: race-free and deterministic for a
// given thread count. Exact adjoint: both use the same stored lengths.
// Tests: tests/recon/test_projector.cpp (with every projector, and its own).
#pragma once

#include <memory>
#include <vector>

#include "recon/projector/matrix_rows.h"
#include "recon/projector/projector.h"

namespace dxct::recon {

class ViewRowsProjector final : public Projector {
 public:
  // views[p]: the rows of geometry.vectors[p] alone (rows * cols rays).
  ViewRowsProjector(const ProjectionGeometry& geometry, const VolumeGeometry& volume,
                    std::vector<std::shared_ptr<const MatrixRows>> views);
  at::Tensor forward(const at::Tensor& volume) const override;
  at::Tensor back(const at::Tensor& sinogram) const override;
  at::Tensor back_squared(const at::Tensor& weights) const override;
  std::string name() const override { return "cpu-view-rows"; }

 private:
  template <class T, bool Squared>
  at::Tensor back_impl(const at::Tensor& sinogram) const;

  std::vector<std::shared_ptr<const MatrixRows>> views_;
};

// The rows of projection p of a geometry alone.
std::shared_ptr<const MatrixRows> trace_view_rows(const ProjectionGeometry& geometry, int64_t projection,
                                                  const VolumeGeometry& volume);
// A view-rows projector for a whole geometry, each view traced on its own.
std::unique_ptr<ViewRowsProjector> make_view_rows_projector(const ProjectionGeometry& geometry,
                                                            const VolumeGeometry& volume);

}  // namespace dxct::recon
