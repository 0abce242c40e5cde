// The fused categorical update's per-row kernels (categorical_update.h),
// shared by categorical_update.cpp (offsets off) and
// categorical_update_offsets.cpp (offsets on). The two instantiations live in
// separate files: in one file the second made the offsets-off step 5-10%
// slower (measured with dxct_step_bench, BM_CategoricalStep2d).
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/solvers/categorical_update.h"
#include "recon/solvers/simplex.h"
#include "recon/solvers/vector_clones.h"

namespace dxct::recon::detail {

// out[j * m + c] = weight * per_voxel[j] for every channel c of a row.
template <int M>
DXCT_FORCE_INLINE void expand_per_voxel(const float* per_voxel, int64_t nx, int64_t m_runtime,
                                         float weight, float* out) {
  const int64_t m = M > 0 ? M : m_runtime;
  for (int64_t j = 0; j < nx; ++j) {
    const float w = weight * per_voxel[j];
    for (int64_t c = 0; c < m; ++c) out[j * m + c] = w;
  }
}

// g += tv_weight * dTV/dtheta for one voxel row. Every term is a whole-row
// array operation over the row's theta entries (the per-voxel 1/norm
// expanded to the entries first), so each loop vectorizes:
//   dTV/dtheta_q = -(sum of forward differences) / norm_own
//                  + sum over backward neighbours of (theta_q - theta_nb) / norm_nb.
template <int M>
DXCT_FORCE_INLINE void add_tv_row(const FusedUpdate& u, int64_t k, int64_t i, float* g) {
  const tv::Grid& s = u.grid;
  const int64_t m = M > 0 ? M : s.m, nx = s.nx, plane = s.nx * s.ny, len = nx * m;
  const int64_t row0 = (k * s.ny + i) * nx;
  const float* th = u.theta + row0 * m;
  const float tvw = static_cast<float>(u.tv_weight);
  thread_local std::vector<float> fwd_sum, weight;
  fwd_sum.resize(static_cast<size_t>(len));
  weight.resize(static_cast<size_t>(len));
  float* f = fwd_sum.data();
  float* w = weight.data();
  // Sum over the forward neighbours of (theta_nb - theta), zero across faces.
  for (int64_t q = 0; q + m < len; ++q) f[q] = th[q + m] - th[q];
  for (int64_t q = std::max<int64_t>(len - m, 0); q < len; ++q) f[q] = 0.0f;
  if (i + 1 < s.ny) {
    const float* up = th + nx * m;
    for (int64_t q = 0; q < len; ++q) f[q] += up[q] - th[q];
  }
  if (k + 1 < s.nz) {
    const float* nb = th + plane * m;
    for (int64_t q = 0; q < len; ++q) f[q] += nb[q] - th[q];
  }
  const float* inv = u.inv_norm + row0;
  expand_per_voxel<M>(inv, nx, m, tvw, w);
  for (int64_t q = 0; q < len; ++q) g[q] -= w[q] * f[q];
  // Backward neighbour along x: its weight is the previous voxel's, w[q - m].
  for (int64_t q = m; q < len; ++q) g[q] += w[q - m] * (th[q] - th[q - m]);
  if (i > 0) {
    const float* prev = th - nx * m;
    expand_per_voxel<M>(inv - nx, nx, m, tvw, w);
    for (int64_t q = 0; q < len; ++q) g[q] += w[q] * (th[q] - prev[q]);
  }
  if (k > 0) {
    const float* prev = th - plane * m;
    expand_per_voxel<M>(inv - plane, nx, m, tvw, w);
    for (int64_t q = 0; q < len; ++q) g[q] += w[q] * (th[q] - prev[q]);
  }
}

// One optimizer step on z = delta / sigma for one voxel's offsets (in place),
// with dL/ddelta = 2 s b dmu_hat/ddelta + weight delta / sigma^2.
template <OptimizerKind Kind>
DXCT_FORCE_INLINE void update_offsets(const FusedUpdate& u, int64_t idx, int64_t m,
                                      const float* th, float bi, double step_size,
                                      double sqrt_bias2) {
  const OptimizerSettings& o = u.offset_optimizer;
  float* delta = u.delta + idx * m;
  float* m1 = u.delta_moment1 + idx * m;
  const int64_t chosen = u.surrogate_index != nullptr ? u.surrogate_index[idx] : -1;
  for (int64_t c = 0; c < m; ++c) {
    const double sigma = u.offset_sigma[c];
    const double dmu = u.surrogate_index != nullptr ? (c == chosen ? 1.0 : 0.0) : th[c];
    const double g_delta = 2.0 * u.scale * bi * dmu + u.offset_weight * delta[c] / (sigma * sigma);
    const double gz = sigma * g_delta;
    double dz;
    if constexpr (Kind == OptimizerKind::adam) {
      float* m2 = u.delta_moment2 + idx * m;
      m1[c] = static_cast<float>(o.beta1 * m1[c] + (1.0 - o.beta1) * gz);
      m2[c] = static_cast<float>(o.beta2 * m2[c] + (1.0 - o.beta2) * gz * gz);
      dz = step_size * m1[c] / (std::sqrt(static_cast<double>(m2[c])) / sqrt_bias2 + o.epsilon);
    } else if constexpr (Kind == OptimizerKind::momentum) {
      m1[c] = static_cast<float>(o.momentum * m1[c] + gz);
      dz = o.learning_rate * m1[c];
    } else {
      dz = o.learning_rate * gz;
    }
    delta[c] = static_cast<float>(delta[c] - sigma * dz);
  }
}

// One voxel row (fixed slice and row, all columns): the loops run along the
// contiguous column index without integer divisions. M > 0 is the material
// count known at compile time (the loops over materials unroll); M = 0 reads
// it from the grid. Compiled once per instruction set (vector_clones.h).
template <OptimizerKind Kind, int M, bool Offsets>
DXCT_VECTOR_CLONES void update_row(const FusedUpdate& u, int64_t k, int64_t i, double step_size,
                                   double sqrt_bias2, double offset_step_size,
                                   double offset_sqrt_bias2) {
  const tv::Grid& s = u.grid;
  const int64_t m = M > 0 ? M : s.m, nx = s.nx;
  const OptimizerSettings& o = u.optimizer;
  const float beta1 = static_cast<float>(o.beta1), beta2 = static_cast<float>(o.beta2);
  const float one_minus_beta1 = 1.0f - beta1, one_minus_beta2 = 1.0f - beta2;
  const float inv_sqrt_bias2 = static_cast<float>(1.0 / sqrt_bias2);
  const float eps = static_cast<float>(o.epsilon), lr = static_cast<float>(o.learning_rate);
  const float mom = static_cast<float>(o.momentum), step = static_cast<float>(step_size);
  float d[64], mu[64];
  for (int64_t c = 0; c < m; ++c) mu[c] = static_cast<float>(u.mu[c]);
  const int64_t row0 = (k * s.ny + i) * nx;
  const int64_t len = nx * m;  // the row's theta entries are contiguous
  thread_local std::vector<float> g_row;
  g_row.resize(static_cast<size_t>(len));
  float* gr = g_row.data();
  // The optimizer's step goes straight into the next Theta, projected there.
  float* nr = u.theta_next + row0 * m;
  const float* th_row = u.theta + row0 * m;

  // 1. Gradient per voxel: closed-form data term, TV, minus <g, theta>.
  // The closed form's per-voxel terms -2 b dbar - c v are the same for every
  // material, so the subtraction of <g, theta> below removes them (sum theta
  // = 1): the data term is s d_k (2 b + c d_k) alone, with no reduction over
  // the materials (tests/recon/test_categorical_update.cpp checks the step
  // against the full formula).
  const float sc = static_cast<float>(u.scale);
  for (int64_t j = 0; j < nx; ++j) {
    const int64_t idx = row0 + j;
    float* g = gr + j * m;
    const float bi2 = 2.0f * u.b[idx], ci = u.c[idx], mh = u.mu_hat[idx];
    for (int64_t c = 0; c < m; ++c) {
      if constexpr (Offsets) {
        d[c] = mu[c] + u.delta[idx * m + c] - mh;
      } else {
        d[c] = mu[c] - mh;
      }
    }
    for (int64_t c = 0; c < m; ++c) g[c] = sc * d[c] * (bi2 + ci * d[c]);
    // The offsets' step reads the old theta and delta of this voxel only.
    if constexpr (Offsets) {
      update_offsets<Kind>(u, idx, m, th_row + j * m, u.b[idx], offset_step_size, offset_sqrt_bias2);
    }
  }
  if (u.inv_norm != nullptr) add_tv_row<M>(u, k, i, gr);
  for (int64_t j = 0; j < nx; ++j) {
    const float* th = th_row + j * m;
    float* g = gr + j * m;
    float mean = 0.0f;
    for (int64_t c = 0; c < m; ++c) mean += th[c] * g[c];
    for (int64_t c = 0; c < m; ++c) g[c] = u.natural ? th[c] * (g[c] - mean) : g[c] - mean;
  }

  // 2. Optimizer, element-wise over the whole row (vectorizes).
  float* m1 = u.moment1 + row0 * m;
  if constexpr (Kind == OptimizerKind::adam) {
    float* m2 = u.moment2 + row0 * m;
    for (int64_t q = 0; q < len; ++q) {
      m1[q] = beta1 * m1[q] + one_minus_beta1 * gr[q];
      m2[q] = beta2 * m2[q] + one_minus_beta2 * gr[q] * gr[q];
      nr[q] = th_row[q] - step * m1[q] / (std::sqrt(m2[q]) * inv_sqrt_bias2 + eps);
    }
  } else if constexpr (Kind == OptimizerKind::momentum) {
    for (int64_t q = 0; q < len; ++q) {
      m1[q] = mom * m1[q] + gr[q];
      nr[q] = th_row[q] - lr * m1[q];
    }
  } else {
    for (int64_t q = 0; q < len; ++q) nr[q] = th_row[q] - lr * gr[q];
  }

  // 3. Back onto the simplex; the next expectation surrogate.
  if constexpr (M > 0) project_rows_to_simplex_batch<float, M>(nr, nx);
  for (int64_t j = 0; j < nx; ++j) {
    float* next = nr + j * m;
    if constexpr (M == 0) project_row_to_simplex<float, M>(next, m);
    float expectation = 0.0f;
    for (int64_t c = 0; c < m; ++c) {
      if constexpr (Offsets) {
        expectation += next[c] * (mu[c] + u.delta[(row0 + j) * m + c]);
      } else {
        expectation += next[c] * mu[c];
      }
    }
    if (u.mu_hat_next != nullptr) u.mu_hat_next[row0 + j] = expectation;
  }
}

struct StepSizes {
  double step_size, sqrt_bias2, offset_step_size, offset_sqrt_bias2;
};

template <OptimizerKind Kind, int M, bool Offsets>
void update_rows(const FusedUpdate& u, const StepSizes& z) {
  const int64_t rows = u.grid.nz * u.grid.ny;
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rows, 4), [&](const tbb::blocked_range<int64_t>& r) {
    for (int64_t row = r.begin(); row != r.end(); ++row) {
      update_row<Kind, M, Offsets>(u, row / u.grid.ny, row % u.grid.ny, z.step_size, z.sqrt_bias2,
                                   z.offset_step_size, z.offset_sqrt_bias2);
    }
  });
}

template <OptimizerKind Kind, bool Offsets>
void update_all_m(const FusedUpdate& u, const StepSizes& z) {
  switch (u.grid.m) {
    case 2: return update_rows<Kind, 2, Offsets>(u, z);
    case 3: return update_rows<Kind, 3, Offsets>(u, z);
    case 4: return update_rows<Kind, 4, Offsets>(u, z);
    case 5: return update_rows<Kind, 5, Offsets>(u, z);
    case 6: return update_rows<Kind, 6, Offsets>(u, z);
    case 7: return update_rows<Kind, 7, Offsets>(u, z);
    case 8: return update_rows<Kind, 8, Offsets>(u, z);
    default: return update_rows<Kind, 0, Offsets>(u, z);
  }
}

// Offsets on (categorical_update_offsets.cpp).
void fused_update_with_offsets(const FusedUpdate& u, const StepSizes& z);

}  // namespace dxct::recon::detail
