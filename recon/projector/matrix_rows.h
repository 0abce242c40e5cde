// Rows of the system matrix: the exact intersection lengths (mm) of a
// geometry's rays with the voxels, traced once by the DDA of
// recon/projector/ray_tracing.h into compressed sparse rows (one row per
// ray, in [projection][row][col] order). The cached matrix projector
// transposes them; the live pipeline traces each view's rows once, as the
// view arrives, and projects with ViewRowsProjector.
// Tests: tests/recon/test_projector.cpp (with every projector, and its own).
#pragma once

#include <cstdint>
#include <vector>

#include "recon/geometry/geometry.h"

namespace dxct::recon {

struct MatrixRows {
  std::vector<int64_t> start;  // ray_count + 1 offsets into columns/values
  std::vector<int32_t> columns;
  std::vector<float> values;
  int64_t rays() const { return static_cast<int64_t>(start.size()) - 1; }
  int64_t nonzeros() const { return static_cast<int64_t>(values.size()); }
  double bytes() const { return 8.0 * static_cast<double>(start.size()) + 8.0 * static_cast<double>(values.size()); }
};

// Traces every ray of the geometry (TBB, parallel over rays). Throws
// std::invalid_argument when the volume or the rays need more than 32-bit
// indices.
MatrixRows trace_matrix_rows(const ProjectionGeometry& geometry, const VolumeGeometry& volume);

// An upper bound of the nonzeros a geometry would need (for the budget).
double estimate_matrix_nonzeros(const ProjectionGeometry& geometry, const VolumeGeometry& volume);

}  // namespace dxct::recon
