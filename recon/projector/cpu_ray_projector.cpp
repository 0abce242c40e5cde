#include "recon/projector/cpu_ray_projector.h"

#include <algorithm>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include "recon/projector/kernel_geometry.h"
#include "recon/projector/pixel_row.h"

namespace dxct::recon {

namespace {
constexpr int64_t kRayGrain = 32;
// The back projection's per-chunk buffers may use at most this many bytes.
constexpr double kBufferBudgetBytes = 4.0e9;
}  // namespace

CpuRayProjector::CpuRayProjector(const ProjectionGeometry& geometry,
                                 const VolumeGeometry& volume)
    : Projector(geometry, volume),
      grid_(grid_desc(volume)),
      projections_(projection_descs(geometry)),
      parallel_(is_parallel(geometry.type)) {}

at::Tensor CpuRayProjector::forward(const at::Tensor& volume_in) const {
  const at::Tensor x = check_volume(volume_in);
  const auto& g = geometry();
  at::Tensor out = at::empty({g.projection_count(), g.rows, g.cols}, x.options());
  const int64_t rays = g.ray_count();
  const int64_t per_proj = g.rows * g.cols;
  const int su = subrays_u(g), sv = subrays_v(g);
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "cpu_ray_forward", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    scalar_t* yp = out.data_ptr<scalar_t>();
    tbb::parallel_for(
        tbb::blocked_range<int64_t>(0, rays, kRayGrain),
        [&](const tbb::blocked_range<int64_t>& range) {
          for (int64_t r = range.begin(); r != range.end(); ++r) {
            const int64_t p = r / per_proj, rc = r % per_proj;
            double sum = 0.0;
            kernel::trace_pixel(grid_, projections_[p], parallel_, rc / g.cols, rc % g.cols, g.rows, g.cols, su,
                                sv, [&](int64_t i, double len) { sum += len * static_cast<double>(xp[i]); });
            yp[r] = static_cast<scalar_t>(sum);
          }
        });
  });
  return out;
}

template <class T, bool Squared>
at::Tensor CpuRayProjector::back_impl(const at::Tensor& y) const {
  const auto& g = geometry();
  const auto& vol = volume();
  const int64_t n = vol.voxel_count();
  const int64_t rays = g.ray_count();
  const int64_t per_proj = g.rows * g.cols;
  const int su = subrays_u(g), sv = subrays_v(g);
  // Squared lengths need each voxel's length summed over the sub-rays first.
  const bool merge = Squared && su * sv > 1;
  const T* yp = y.data_ptr<T>();

  // A fixed split of the rays into chunks, each summed into its own buffer
  // and the buffers summed in chunk order: the result does not depend on
  // which thread took which rays (the machine's load, not its thread
  // count), as the deterministic sums of the solvers
  // (recon/solvers/deterministic_sum.h) require. Two chunks per thread (for
  // the balance that work stealing gave; each chunk's buffer is zeroed and
  // summed on every call), as many as the buffer budget allows.
  const int threads = tbb::this_task_arena::max_concurrency();
  const int fit = static_cast<int>(std::max(
      1.0, kBufferBudgetBytes / (static_cast<double>(n) * sizeof(double))));
  const int64_t chunks =
      std::max<int64_t>(1, std::min<int64_t>({int64_t{2} * threads, fit, (rays + kRayGrain - 1) / kRayGrain}));
  std::vector<std::vector<double>> buffers(static_cast<size_t>(chunks));
  tbb::enumerable_thread_specific<PixelRow> rows_of_pixel;
  tbb::parallel_for(
      tbb::blocked_range<int64_t>(0, chunks, 1),
      [&](const tbb::blocked_range<int64_t>& chunk_range) {
        for (int64_t c = chunk_range.begin(); c != chunk_range.end(); ++c) {
          std::vector<double>& acc = buffers[static_cast<size_t>(c)];
          acc.assign(static_cast<size_t>(n), 0.0);
          auto& pixel_row = rows_of_pixel.local();
          for (int64_t r = c * rays / chunks; r < (c + 1) * rays / chunks; ++r) {
            const double w = static_cast<double>(yp[r]);
            if (w == 0.0) continue;
            const int64_t p = r / per_proj, rc = r % per_proj;
            if (merge) {
              pixel_row.trace(grid_, projections_[p], parallel_, rc / g.cols, rc % g.cols, g.rows, g.cols, su, sv);
              for (const auto& [i, len] : pixel_row.entries()) acc[i] += w * len * len;
              continue;
            }
            kernel::trace_pixel(grid_, projections_[p], parallel_, rc / g.cols, rc % g.cols, g.rows, g.cols, su,
                                sv, [&](int64_t i, double len) { acc[i] += Squared ? w * len * len : w * len; });
          }
        }
      },
      tbb::simple_partitioner());

  at::Tensor out = at::zeros({vol.nz, vol.ny, vol.nx}, y.options());
  T* op = out.data_ptr<T>();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, 4096),
                    [&](const tbb::blocked_range<int64_t>& range) {
                      for (int64_t i = range.begin(); i != range.end(); ++i) {
                        double s = 0.0;
                        for (const auto& b : buffers) s += b[i];
                        op[i] = static_cast<T>(s);
                      }
                    });
  return out;
}

at::Tensor CpuRayProjector::back(const at::Tensor& sinogram) const {
  const at::Tensor y = check_sinogram(sinogram);
  if (y.scalar_type() == at::kDouble) return back_impl<double, false>(y);
  return back_impl<float, false>(y);
}

at::Tensor CpuRayProjector::back_squared(const at::Tensor& weights) const {
  const at::Tensor y = check_sinogram(weights);
  if (y.scalar_type() == at::kDouble) return back_impl<double, true>(y);
  return back_impl<float, true>(y);
}

}  // namespace dxct::recon
