#include "recon/projector/matrix_rows.h"

#include <algorithm>
#include <limits>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "recon/projector/kernel_geometry.h"
#include "recon/projector/pixel_row.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

namespace {
constexpr size_t kRayGrain = 64;
}  // namespace

double estimate_matrix_nonzeros(const ProjectionGeometry& geometry, const VolumeGeometry& volume) {
  // A pixel of several sub-rays covers a strip: its merged row holds at
  // most the sub-rays' voxels, and about twice one ray's when the pixel is
  // a voxel wide (auto binning), so count up to 4 rays' worth.
  const int subrays = subrays_u(geometry) * subrays_v(geometry);
  return static_cast<double>(geometry.ray_count()) * static_cast<double>(volume.nx + volume.ny + volume.nz) *
         static_cast<double>(std::min(subrays, 4));
}

MatrixRows trace_matrix_rows(const ProjectionGeometry& geometry, const VolumeGeometry& volume) {
  if (volume.voxel_count() > std::numeric_limits<int32_t>::max() ||
      geometry.ray_count() > std::numeric_limits<int32_t>::max()) {
    throw std::invalid_argument(
        "the cached matrix projector indexes with 32 bits; use the 'ray' projector for this size");
  }
  const kernel::GridDesc grid = grid_desc(volume);
  const auto projections = projection_descs(geometry);
  const bool parallel = is_parallel(geometry.type);
  const int64_t rays = geometry.ray_count();
  const int64_t per_proj = geometry.rows * geometry.cols;
  const int64_t rows = geometry.rows, cols = geometry.cols;
  const int su = subrays_u(geometry), sv = subrays_v(geometry);
  // Ray r's row: its pixel's sub-rays merged per voxel (pixel_row.h).
  tbb::enumerable_thread_specific<PixelRow> buffers;
  auto row_of = [&](int64_t r) -> const std::vector<PixelRow::Entry>& {
    const int64_t p = r / per_proj, rc = r % per_proj;
    PixelRow& row = buffers.local();
    row.trace(grid, projections[p], parallel, rc / cols, rc % cols, rows, cols, su, sv);
    return row.entries();
  };

  MatrixRows m;
  m.start.assign(static_cast<size_t>(rays) + 1, 0);
  const auto fill = [&m](int64_t r, const std::vector<PixelRow::Entry>& row) {
    int64_t k = m.start[r];
    for (const auto& [i, len] : row) {
      m.columns[k] = static_cast<int32_t>(i);
      m.values[k] = static_cast<float>(len);
      ++k;
    }
  };
  // Pass 1 counts the nonzeros per ray, pass 2 fills. A pixel of sub-rays
  // keeps its merged row from pass 1 (merging costs more than holding the
  // rows for a moment); a one-ray pixel just counts its visits, and traces
  // again in pass 2.
  const bool keep = su * sv > 1;
  std::vector<std::vector<PixelRow::Entry>> kept(keep ? static_cast<size_t>(rays) : 0);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rays, kRayGrain), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t r = range.begin(); r != range.end(); ++r) {
      if (keep) {
        kept[r] = row_of(r);
        m.start[r + 1] = static_cast<int64_t>(kept[r].size());
      } else {
        const int64_t p = r / per_proj, rc = r % per_proj;
        int64_t count = 0;
        kernel::trace(grid, kernel::make_ray(projections[p], parallel, rc / cols, rc % cols, rows, cols),
                      [&](int64_t, double) { ++count; });
        m.start[r + 1] = count;
      }
    }
  });
  for (int64_t r = 0; r < rays; ++r) m.start[r + 1] += m.start[r];
  const int64_t nnz = m.start[rays];
  m.columns.resize(static_cast<size_t>(nnz));
  m.values.resize(static_cast<size_t>(nnz));
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rays, kRayGrain), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t r = range.begin(); r != range.end(); ++r) fill(r, keep ? kept[r] : row_of(r));
  });
  return m;
}

}  // namespace dxct::recon
