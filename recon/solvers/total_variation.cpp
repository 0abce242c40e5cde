#include "recon/solvers/total_variation.h"

#include <stdexcept>
#include <vector>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include "recon/solvers/total_variation_kernel.h"

namespace dxct::recon {

template <class T>
double total_variation_inverse_norms(const T* theta, const VolumeGeometry& volume, int64_t m,
                                     double eps, double* inv_norm) {
  const tv::Grid s{volume.nz, volume.ny, volume.nx, m};
  return tbb::parallel_reduce(
      tbb::blocked_range<int64_t>(0, volume.voxel_count(), 2048), 0.0,
      [&](const tbb::blocked_range<int64_t>& r, double acc) {
        for (int64_t idx = r.begin(); idx != r.end(); ++idx) {
          const double norm = tv::norm_at(theta, s, idx, eps);
          inv_norm[idx] = 1.0 / norm;
          acc += norm - eps;
        }
        return acc;
      },
      [](double a, double b) { return a + b; });
}
template double total_variation_inverse_norms<float>(const float*, const VolumeGeometry&, int64_t,
                                                     double, double*);
template double total_variation_inverse_norms<double>(const double*, const VolumeGeometry&,
                                                      int64_t, double, double*);

double total_variation_add_gradient(const at::Tensor& theta_in, const VolumeGeometry& volume,
                                    double eps, double weight, at::Tensor& gradient) {
  const at::Tensor theta = theta_in.contiguous();
  if (theta.dim() != 2 || theta.size(0) != volume.voxel_count() || theta.size(1) > 64 ||
      !gradient.is_contiguous() ||
      gradient.sizes() != theta.sizes() || gradient.scalar_type() != theta.scalar_type()) {
    throw std::invalid_argument("total variation needs theta and gradient of shape [N, m]");
  }
  const int64_t n = volume.voxel_count(), m = theta.size(1);
  const tv::Grid s{volume.nz, volume.ny, volume.nx, m};
  std::vector<double> inv_norm(static_cast<size_t>(n));
  double value = 0.0;
  AT_DISPATCH_FLOATING_TYPES(theta.scalar_type(), "total_variation", [&] {
    const scalar_t* th = theta.data_ptr<scalar_t>();
    scalar_t* g = gradient.data_ptr<scalar_t>();
    value = total_variation_inverse_norms(th, volume, m, eps, inv_norm.data());
    if (weight == 0.0) return;
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, 2048),
                      [&](const tbb::blocked_range<int64_t>& r) {
                        double row[64];
                        for (int64_t idx = r.begin(); idx != r.end(); ++idx) {
                          for (int64_t c = 0; c < m; ++c) row[c] = 0.0;
                          tv::add_gradient_row(th, s, inv_norm.data(), idx, weight, row);
                          for (int64_t c = 0; c < m; ++c) g[idx * m + c] += static_cast<scalar_t>(row[c]);
                        }
                      });
  });
  return value;
}

}  // namespace dxct::recon
