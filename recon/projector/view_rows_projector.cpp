#include "recon/projector/view_rows_projector.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

namespace dxct::recon {

namespace {
constexpr size_t kRayGrain = 64;
constexpr size_t kVoxelGrain = 4096;
// The partial volumes of a back projection take at most this much memory.
constexpr double kPartialBudgetBytes = 256.0 * 1024 * 1024;
}  // namespace

ViewRowsProjector::ViewRowsProjector(const ProjectionGeometry& geometry, const VolumeGeometry& volume,
                                     std::vector<std::shared_ptr<const MatrixRows>> views)
    : Projector(geometry, volume), views_(std::move(views)) {
  if (static_cast<int64_t>(views_.size()) != geometry.projection_count()) {
    throw std::invalid_argument("the view-rows projector got " + std::to_string(views_.size()) +
                                " views' rows for " + std::to_string(geometry.projection_count()) +
                                " projections");
  }
  const int64_t per_proj = geometry.rows * geometry.cols;
  for (size_t p = 0; p < views_.size(); ++p) {
    if (!views_[p] || views_[p]->rays() != per_proj) {
      throw std::invalid_argument("the rows of view " + std::to_string(p) + " are not those of a " +
                                  std::to_string(geometry.rows) + " x " + std::to_string(geometry.cols) +
                                  " detector");
    }
  }
}

at::Tensor ViewRowsProjector::forward(const at::Tensor& volume_in) const {
  const at::Tensor x = check_volume(volume_in);
  const auto& g = geometry();
  at::Tensor out = at::empty({g.projection_count(), g.rows, g.cols}, x.options());
  const int64_t per_proj = g.rows * g.cols;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "view_rows_forward", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    scalar_t* yp = out.data_ptr<scalar_t>();
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, g.ray_count(), kRayGrain),
                      [&](const tbb::blocked_range<int64_t>& range) {
                        for (int64_t r = range.begin(); r != range.end(); ++r) {
                          const MatrixRows& m = *views_[static_cast<size_t>(r / per_proj)];
                          const int64_t row = r % per_proj;
                          double sum = 0.0;
                          for (int64_t k = m.start[row]; k < m.start[row + 1]; ++k) {
                            sum += static_cast<double>(m.values[k]) * static_cast<double>(xp[m.columns[k]]);
                          }
                          yp[r] = static_cast<scalar_t>(sum);
                        }
                      });
  });
  return out;
}

template <class T, bool Squared>
at::Tensor ViewRowsProjector::back_impl(const at::Tensor& y) const {
  const auto& vol = volume();
  const int64_t n = vol.voxel_count();
  const int64_t views = static_cast<int64_t>(views_.size());
  const int64_t per_proj = geometry().rows * geometry().cols;
  // A fixed split (it depends on the thread count only), so that the sums
  // come out the same every time.
  const int64_t by_memory = std::max<int64_t>(
      1, static_cast<int64_t>(kPartialBudgetBytes / (static_cast<double>(sizeof(T)) * static_cast<double>(n))));
  const int64_t chunks = std::max<int64_t>(
      1, std::min({views, by_memory, static_cast<int64_t>(2 * tbb::this_task_arena::max_concurrency())}));
  // Partial volumes in the input's precision: float halves the memory
  // traffic of the scatter; each holds the sum of a few views only.
  std::vector<std::vector<T>> partial(static_cast<size_t>(chunks));
  const T* yp = y.data_ptr<T>();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, chunks, 1), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t c = range.begin(); c != range.end(); ++c) {
      std::vector<T>& acc = partial[static_cast<size_t>(c)];
      acc.assign(static_cast<size_t>(n), T(0));
      for (int64_t p = c * views / chunks; p < (c + 1) * views / chunks; ++p) {
        const MatrixRows& m = *views_[static_cast<size_t>(p)];
        const T* yv = yp + p * per_proj;
        for (int64_t row = 0; row < per_proj; ++row) {
          const T w = yv[row];
          if (w == T(0)) continue;
          for (int64_t k = m.start[row]; k < m.start[row + 1]; ++k) {
            const T a = static_cast<T>(m.values[k]);
            acc[m.columns[k]] += (Squared ? a * a : a) * w;
          }
        }
      }
    }
  });
  at::Tensor out = at::empty({vol.nz, vol.ny, vol.nx}, y.options());
  T* op = out.data_ptr<T>();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, kVoxelGrain), [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t i = range.begin(); i != range.end(); ++i) {
      double sum = 0.0;
      for (const auto& acc : partial) sum += static_cast<double>(acc[static_cast<size_t>(i)]);
      op[i] = static_cast<T>(sum);
    }
  });
  return out;
}

std::shared_ptr<const MatrixRows> trace_view_rows(const ProjectionGeometry& geometry, int64_t projection,
                                                  const VolumeGeometry& volume) {
  if (projection < 0 || projection >= geometry.projection_count()) {
    throw std::invalid_argument("projection " + std::to_string(projection) + " is not in a geometry of " +
                                std::to_string(geometry.projection_count()));
  }
  ProjectionGeometry one = geometry;
  one.vectors = {geometry.vectors[static_cast<size_t>(projection)]};
  return std::make_shared<const MatrixRows>(trace_matrix_rows(one, volume));
}

std::unique_ptr<ViewRowsProjector> make_view_rows_projector(const ProjectionGeometry& geometry,
                                                            const VolumeGeometry& volume) {
  std::vector<std::shared_ptr<const MatrixRows>> views;
  for (int64_t p = 0; p < geometry.projection_count(); ++p) views.push_back(trace_view_rows(geometry, p, volume));
  return std::make_unique<ViewRowsProjector>(geometry, volume, std::move(views));
}

at::Tensor ViewRowsProjector::back(const at::Tensor& sinogram) const {
  const at::Tensor y = check_sinogram(sinogram);
  if (y.scalar_type() == at::kDouble) return back_impl<double, false>(y);
  return back_impl<float, false>(y);
}

at::Tensor ViewRowsProjector::back_squared(const at::Tensor& weights) const {
  const at::Tensor y = check_sinogram(weights);
  if (y.scalar_type() == at::kDouble) return back_impl<double, true>(y);
  return back_impl<float, true>(y);
}

}  // namespace dxct::recon
