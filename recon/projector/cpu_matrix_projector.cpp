#include "recon/projector/cpu_matrix_projector.h"

#include <stdexcept>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/projector/matrix_rows.h"

namespace dxct::recon {

namespace {
constexpr size_t kRayGrain = 64;
constexpr size_t kVoxelGrain = 256;
}  // namespace

double CpuMatrixProjector::estimate_nonzeros(const ProjectionGeometry& geometry,
                                             const VolumeGeometry& volume) {
  return estimate_matrix_nonzeros(geometry, volume);
}

CpuMatrixProjector::CpuMatrixProjector(const ProjectionGeometry& geometry,
                                       const VolumeGeometry& volume)
    : Projector(geometry, volume) {
  MatrixRows m = trace_matrix_rows(geometry, volume);
  row_start_ = std::move(m.start);
  columns_ = std::move(m.columns);
  values_ = std::move(m.values);
  const int64_t rays = geometry.ray_count();
  const int64_t nnz = row_start_[rays];

  // Transpose by counting sort (rays stay in increasing order per voxel).
  const int64_t n = volume.voxel_count();
  t_row_start_.assign(static_cast<size_t>(n) + 1, 0);
  for (int64_t k = 0; k < nnz; ++k) ++t_row_start_[columns_[k] + 1];
  for (int64_t i = 0; i < n; ++i) t_row_start_[i + 1] += t_row_start_[i];
  t_columns_.resize(static_cast<size_t>(nnz));
  t_values_.resize(static_cast<size_t>(nnz));
  std::vector<int64_t> fill(t_row_start_.begin(), t_row_start_.end() - 1);
  for (int64_t r = 0; r < rays; ++r) {
    for (int64_t k = row_start_[r]; k < row_start_[r + 1]; ++k) {
      const int64_t dst = fill[columns_[k]]++;
      t_columns_[dst] = static_cast<int32_t>(r);
      t_values_[dst] = values_[k];
    }
  }
}

at::Tensor CpuMatrixProjector::forward(const at::Tensor& volume_in) const {
  const at::Tensor x = check_volume(volume_in);
  const auto& g = geometry();
  at::Tensor out = at::empty({g.projection_count(), g.rows, g.cols}, x.options());
  const int64_t rays = g.ray_count();
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "cpu_matrix_forward", [&] {
    const scalar_t* xp = x.data_ptr<scalar_t>();
    scalar_t* yp = out.data_ptr<scalar_t>();
    const int64_t* start = row_start_.data();
    const int32_t* col = columns_.data();
    const float* val = values_.data();
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, rays, kRayGrain),
                      [&](const tbb::blocked_range<int64_t>& range) {
                        for (int64_t r = range.begin(); r != range.end(); ++r) {
                          double sum = 0.0;
                          for (int64_t k = start[r]; k < start[r + 1]; ++k) {
                            sum += static_cast<double>(val[k]) *
                                   static_cast<double>(xp[col[k]]);
                          }
                          yp[r] = static_cast<scalar_t>(sum);
                        }
                      });
  });
  return out;
}

template <class T, bool Squared>
at::Tensor CpuMatrixProjector::back_impl(const at::Tensor& y) const {
  const auto& vol = volume();
  at::Tensor out = at::empty({vol.nz, vol.ny, vol.nx}, y.options());
  const T* yp = y.data_ptr<T>();
  T* op = out.data_ptr<T>();
  const int64_t* start = t_row_start_.data();
  const int32_t* col = t_columns_.data();
  const float* val = t_values_.data();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, vol.voxel_count(), kVoxelGrain),
                    [&](const tbb::blocked_range<int64_t>& range) {
                      for (int64_t i = range.begin(); i != range.end(); ++i) {
                        double sum = 0.0;
                        for (int64_t k = start[i]; k < start[i + 1]; ++k) {
                          const double a = static_cast<double>(val[k]);
                          sum += (Squared ? a * a : a) *
                                 static_cast<double>(yp[col[k]]);
                        }
                        op[i] = static_cast<T>(sum);
                      }
                    });
  return out;
}

at::Tensor CpuMatrixProjector::back(const at::Tensor& sinogram) const {
  const at::Tensor y = check_sinogram(sinogram);
  if (y.scalar_type() == at::kDouble) return back_impl<double, false>(y);
  return back_impl<float, false>(y);
}

at::Tensor CpuMatrixProjector::back_squared(const at::Tensor& weights) const {
  const at::Tensor y = check_sinogram(weights);
  if (y.scalar_type() == at::kDouble) return back_impl<double, true>(y);
  return back_impl<float, true>(y);
}

}  // namespace dxct::recon
