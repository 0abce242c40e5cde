#include "recon/solvers/total_variation.h"

#include <cmath>
#include <stdexcept>
#include <vector>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

namespace dxct::recon {

namespace {

struct Strides {
  int64_t nz, ny, nx, m;
};

// Forward difference along axis a at voxel (k, i, j), channel c; 0 at faces.
template <class T>
inline double forward_diff(const T* th, const Strides& s, int64_t k, int64_t i,
                           int64_t j, int a, int64_t c) {
  const int64_t idx = (k * s.ny + i) * s.nx + j;
  int64_t nb = -1;
  if (a == 0 && j + 1 < s.nx) nb = idx + 1;
  if (a == 1 && i + 1 < s.ny) nb = idx + s.nx;
  if (a == 2 && k + 1 < s.nz) nb = idx + s.nx * s.ny;
  if (nb < 0) return 0.0;
  return static_cast<double>(th[nb * s.m + c]) - static_cast<double>(th[idx * s.m + c]);
}

}  // namespace

double total_variation_add_gradient(const at::Tensor& theta_in,
                                    const VolumeGeometry& volume, double eps,
                                    double weight, at::Tensor& gradient) {
  const at::Tensor theta = theta_in.contiguous();
  if (theta.dim() != 2 || theta.size(0) != volume.voxel_count() ||
      !gradient.is_contiguous() || gradient.sizes() != theta.sizes()) {
    throw std::invalid_argument("total variation needs theta and gradient of shape [N, m]");
  }
  const Strides s{volume.nz, volume.ny, volume.nx, theta.size(1)};
  const int64_t n = volume.voxel_count();
  std::vector<double> inv_norm(static_cast<size_t>(n));
  double tv = 0.0;
  AT_DISPATCH_FLOATING_TYPES(theta.scalar_type(), "total_variation", [&] {
    const scalar_t* th = theta.data_ptr<scalar_t>();
    scalar_t* g = gradient.data_ptr<scalar_t>();
    tv = tbb::parallel_reduce(
        tbb::blocked_range<int64_t>(0, n, 1024), 0.0,
        [&](const tbb::blocked_range<int64_t>& r, double acc) {
          for (int64_t idx = r.begin(); idx != r.end(); ++idx) {
            const int64_t j = idx % s.nx, i = (idx / s.nx) % s.ny, k = idx / (s.nx * s.ny);
            double sq = eps * eps;
            for (int a = 0; a < 3; ++a)
              for (int64_t c = 0; c < s.m; ++c) {
                const double d = forward_diff(th, s, k, i, j, a, c);
                sq += d * d;
              }
            const double norm = std::sqrt(sq);
            inv_norm[idx] = 1.0 / norm;
            acc += norm - eps;
          }
          return acc;
        },
        [](double a, double b) { return a + b; });
    if (weight == 0.0) return;
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, 1024),
                      [&](const tbb::blocked_range<int64_t>& r) {
                        for (int64_t idx = r.begin(); idx != r.end(); ++idx) {
                          const int64_t j = idx % s.nx, i = (idx / s.nx) % s.ny,
                                        k = idx / (s.nx * s.ny);
                          for (int64_t c = 0; c < s.m; ++c) {
                            double sum = 0.0;
                            for (int a = 0; a < 3; ++a) {
                              sum -= forward_diff(th, s, k, i, j, a, c) * inv_norm[idx];
                            }
                            if (j > 0) sum += forward_diff(th, s, k, i, j - 1, 0, c) * inv_norm[idx - 1];
                            if (i > 0) sum += forward_diff(th, s, k, i - 1, j, 1, c) * inv_norm[idx - s.nx];
                            if (k > 0)
                              sum += forward_diff(th, s, k - 1, i, j, 2, c) * inv_norm[idx - s.nx * s.ny];
                            g[idx * s.m + c] += static_cast<scalar_t>(weight * sum);
                          }
                        }
                      });
  });
  return tv;
}

}  // namespace dxct::recon
