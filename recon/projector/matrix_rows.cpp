#include "recon/projector/matrix_rows.h"

#include <limits>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/projector/kernel_geometry.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

namespace {
constexpr size_t kRayGrain = 64;
}  // namespace

double estimate_matrix_nonzeros(const ProjectionGeometry& geometry, const VolumeGeometry& volume) {
  return static_cast<double>(geometry.ray_count()) * static_cast<double>(volume.nx + volume.ny + volume.nz);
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
  auto ray_of = [&](int64_t r) {
    const int64_t p = r / per_proj, rc = r % per_proj;
    return kernel::make_ray(projections[p], parallel, rc / cols, rc % cols, rows, cols);
  };

  // Pass 1: nonzeros per ray; pass 2: fill.
  MatrixRows m;
  m.start.assign(static_cast<size_t>(rays) + 1, 0);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rays, kRayGrain), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t r = range.begin(); r != range.end(); ++r) {
      int64_t count = 0;
      kernel::trace(grid, ray_of(r), [&](int64_t, double) { ++count; });
      m.start[r + 1] = count;
    }
  });
  for (int64_t r = 0; r < rays; ++r) m.start[r + 1] += m.start[r];
  const int64_t nnz = m.start[rays];
  m.columns.resize(static_cast<size_t>(nnz));
  m.values.resize(static_cast<size_t>(nnz));
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rays, kRayGrain), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t r = range.begin(); r != range.end(); ++r) {
      int64_t k = m.start[r];
      kernel::trace(grid, ray_of(r), [&](int64_t i, double len) {
        m.columns[k] = static_cast<int32_t>(i);
        m.values[k] = static_cast<float>(len);
        ++k;
      });
    }
  });
  return m;
}

}  // namespace dxct::recon
