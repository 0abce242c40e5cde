// One detector pixel's row of the system matrix when it is modelled by
// several sub-rays (ProjectionGeometry::subrays): the sub-rays' visits of
// kernel::trace_pixel merged per voxel, so that the row holds each voxel
// once, with the mean of the sub-rays' lengths. The squared-length back
// projection (A o A)^T w needs the merged row (the square of a sum is not the
// sum of the squares); the matrix rows store it. CPU only.
#pragma once

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "recon/geometry/geometry.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

// Sub-rays along u and v for a geometry: subrays x subrays, 2D subrays x 1.
inline int subrays_u(const ProjectionGeometry& g) { return g.subrays; }
inline int subrays_v(const ProjectionGeometry& g) { return is_2d(g.type) ? 1 : g.subrays; }

// Fills `row` with (voxel, length), each voxel once: sorted by voxel, or in
// order along the ray when the pixel is one ray.
// `row` is the caller's buffer (cleared first), reused across pixels.
inline void trace_pixel_row(const kernel::GridDesc& grid, const kernel::ProjectionDesc& projection,
                            bool parallel, int64_t r, int64_t c, int64_t rows, int64_t cols, int su, int sv,
                            std::vector<std::pair<int64_t, double>>& row) {
  row.clear();
  kernel::trace_pixel(grid, projection, parallel, r, c, rows, cols, su, sv,
                      [&](int64_t i, double len) { row.emplace_back(i, len); });
  if (su * sv == 1) return;  // one ray visits each voxel once
  std::sort(row.begin(), row.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  size_t out = 0;
  for (size_t k = 0; k < row.size(); ++k) {
    if (out > 0 && row[out - 1].first == row[k].first) {
      row[out - 1].second += row[k].second;
    } else {
      row[out++] = row[k];
    }
  }
  row.resize(out);
}

}  // namespace dxct::recon
