#include "recon/solvers/total_variation.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/solvers/deterministic_sum.h"
#include "recon/solvers/total_variation_kernel.h"
#include "recon/solvers/vector_clones.h"

namespace dxct::recon {

namespace {

// One voxel row: squared forward differences summed over channels and axes,
// as whole-row array operations in the precision N of the norms (float for
// the fused categorical update: twice the lanes of double). M > 0: channel
// count known at compile time.
template <class T, class N, int M>
DXCT_FORCE_INLINE double row_inverse_norms(const T* theta, const tv::Grid& s, int64_t k, int64_t i, double eps,
                         N* inv_norm) {
  const int64_t m = M > 0 ? M : s.m, nx = s.nx, len = nx * m;
  const int64_t row0 = (k * s.ny + i) * nx;
  const T* th = theta + row0 * m;
  thread_local std::vector<N> sq;
  sq.resize(static_cast<size_t>(len));
  N* q = sq.data();
  for (int64_t e = 0; e + m < len; ++e) {
    const N d = static_cast<N>(th[e + m]) - static_cast<N>(th[e]);
    q[e] = d * d;
  }
  for (int64_t e = std::max<int64_t>(len - m, 0); e < len; ++e) q[e] = N(0);
  if (i + 1 < s.ny) {
    const T* up = th + nx * m;
    for (int64_t e = 0; e < len; ++e) {
      const N d = static_cast<N>(up[e]) - static_cast<N>(th[e]);
      q[e] += d * d;
    }
  }
  if (k + 1 < s.nz) {
    const T* nb = th + s.nx * s.ny * m;
    for (int64_t e = 0; e < len; ++e) {
      const N d = static_cast<N>(nb[e]) - static_cast<N>(th[e]);
      q[e] += d * d;
    }
  }
  // Per voxel: the channels' sum, then norm and 1 / norm as array operations.
  thread_local std::vector<N> norms;
  norms.resize(static_cast<size_t>(nx));
  N* norm = norms.data();
  const N eps2 = static_cast<N>(eps * eps);
  for (int64_t j = 0; j < nx; ++j) {
    N sum = eps2;
    for (int64_t c = 0; c < m; ++c) sum += q[j * m + c];
    norm[j] = sum;
  }
  N* out = inv_norm + row0;
  for (int64_t j = 0; j < nx; ++j) {
    norm[j] = std::sqrt(norm[j]);
    out[j] = N(1) / norm[j];
  }
  double total = 0.0;
  for (int64_t j = 0; j < nx; ++j) total += static_cast<double>(norm[j]) - eps;
  return total;
}

// A range of voxel rows, compiled once per instruction set (vector_clones.h).
template <class T, class N, int M>
DXCT_VECTOR_CLONES double inverse_norms_of_rows(const T* theta, const tv::Grid& s, double eps,
                                                N* inv_norm, int64_t first, int64_t last) {
  double total = 0.0;
  for (int64_t row = first; row != last; ++row) {
    total += row_inverse_norms<T, N, M>(theta, s, row / s.ny, row % s.ny, eps, inv_norm);
  }
  return total;
}

template <class T, class N, int M>
double all_inverse_norms(const T* theta, const tv::Grid& s, double eps, N* inv_norm) {
  return deterministic_sum(s.nz * s.ny, 8, [&](int64_t first, int64_t last) {
    return inverse_norms_of_rows<T, N, M>(theta, s, eps, inv_norm, first, last);
  });
}

}  // namespace

template <class T, class N>
double total_variation_inverse_norms(const T* theta, const VolumeGeometry& volume, int64_t m,
                                     double eps, N* inv_norm) {
  const tv::Grid s{volume.nz, volume.ny, volume.nx, m};
  switch (m) {
    case 2: return all_inverse_norms<T, N, 2>(theta, s, eps, inv_norm);
    case 3: return all_inverse_norms<T, N, 3>(theta, s, eps, inv_norm);
    case 4: return all_inverse_norms<T, N, 4>(theta, s, eps, inv_norm);
    case 5: return all_inverse_norms<T, N, 5>(theta, s, eps, inv_norm);
    case 6: return all_inverse_norms<T, N, 6>(theta, s, eps, inv_norm);
    case 7: return all_inverse_norms<T, N, 7>(theta, s, eps, inv_norm);
    case 8: return all_inverse_norms<T, N, 8>(theta, s, eps, inv_norm);
    default: return all_inverse_norms<T, N, 0>(theta, s, eps, inv_norm);
  }
}
template double total_variation_inverse_norms<float, float>(const float*, const VolumeGeometry&,
                                                            int64_t, double, float*);
template double total_variation_inverse_norms<float, double>(const float*, const VolumeGeometry&,
                                                             int64_t, double, double*);
template double total_variation_inverse_norms<double, double>(const double*, const VolumeGeometry&,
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
