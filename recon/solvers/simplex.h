// Euclidean projection of each row of an [N, m] tensor onto the probability
// simplex {theta >= 0, sum theta = 1}: the sort-based algorithm of Wang &
// Carreira-Perpinan (2013), O(m log m) per row, parallel over rows.
// Non-finite rows become the uniform distribution. Tests: test_simplex.cpp.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <ATen/Tensor.h>

#include "recon/solvers/vector_clones.h"

namespace dxct::recon {

// One row of m <= 64 values, in place.
// Michelot's algorithm: the shift tau = (sum of the kept entries - 1) /
// (their count) is recomputed after dropping the entries at or below it,
// until none drops (at most m rounds, usually two). Same result as the sort.
// M > 0 fixes the row length at compile time (m is then ignored).
template <class T, int M = 0>
DXCT_FORCE_INLINE void project_row_to_simplex(T* row, int64_t m_runtime) {
  const int64_t m = M > 0 ? M : m_runtime;
  bool finite = true;
  double sum = 0.0;
  for (int64_t k = 0; k < m; ++k) {
    finite = finite && std::isfinite(row[k]);
    sum += row[k];
  }
  if (!finite) {
    for (int64_t k = 0; k < m; ++k) row[k] = T(1) / static_cast<T>(m);
    return;
  }
  double tau = (sum - 1.0) / static_cast<double>(m);
  for (int64_t round = 0; round < m; ++round) {
    double kept_sum = 0.0;
    int64_t kept = 0;
    for (int64_t k = 0; k < m; ++k) {
      if (row[k] > tau) {
        kept_sum += row[k];
        ++kept;
      }
    }
    const double next = (kept_sum - 1.0) / static_cast<double>(kept);
    if (next == tau) break;
    tau = next;
  }
  for (int64_t k = 0; k < m; ++k) {
    row[k] = static_cast<T>(std::max(0.0, static_cast<double>(row[k]) - tau));
  }
}

// `count` consecutive rows of M values each (M known at compile time), in
// place, vectorized across the rows (blocks of 64 rows transposed to one
// array per entry): each block is sorted descending by an odd-even
// transposition network of min/max compare-exchanges, and each row's shift is
// the largest prefix shift, tau = max_j (u_1 + ... + u_j - 1) / j (the prefix
// shifts rise up to the sort-based algorithm's rho and fall after it). No
// data-dependent branch; a block with a non-finite entry goes through the row
// version above. The fused categorical update projects its voxel rows with
// it (dxct_step_bench BM_CategoricalUpdate2d: the update took 1.4 ms with
// Michelot per voxel, 0.8 ms with this and the other vectorized loops).
template <class T, int M>
DXCT_FORCE_INLINE void project_rows_to_simplex_batch(T* rows, int64_t count) {
  static_assert(M > 0, "the batch version needs the row length at compile time");
  constexpr int64_t kBlock = 64;  // rows per pass: the scratch stays in registers/L1
  for (int64_t first = 0; first < count; first += kBlock) {
    const int64_t n = std::min(kBlock, count - first);
    T* block = rows + first * M;
    T x[M][kBlock], u[M][kBlock];  // x[k][r]: entry k of row r; u: x sorted in place
    bool finite = true;
    for (int64_t r = 0; r < n; ++r) {
      for (int k = 0; k < M; ++k) {
        x[k][r] = block[r * M + k];
        finite = finite && std::isfinite(x[k][r]);
      }
    }
    if (!finite) {
      for (int64_t r = 0; r < n; ++r) project_row_to_simplex<T, M>(block + r * M, M);
      continue;
    }
    for (int k = 0; k < M; ++k) {
      for (int64_t r = n; r < kBlock; ++r) x[k][r] = T(0);
      for (int64_t r = 0; r < kBlock; ++r) u[k][r] = x[k][r];
    }
    for (int round = 0; round < M; ++round) {
      for (int k = round & 1; k + 1 < M; k += 2) {
        for (int64_t r = 0; r < kBlock; ++r) {
          const T hi = std::max(u[k][r], u[k + 1][r]), lo = std::min(u[k][r], u[k + 1][r]);
          u[k][r] = hi;
          u[k + 1][r] = lo;
        }
      }
    }
    // tau = max_j (u_1 + ... + u_j - 1) / j.
    T running[kBlock], tau[kBlock];
    for (int64_t r = 0; r < kBlock; ++r) {
      running[r] = u[0][r];
      tau[r] = u[0][r] - T(1);
    }
    for (int j = 1; j < M; ++j) {
      const T rank = static_cast<T>(j + 1);
      for (int64_t r = 0; r < kBlock; ++r) {
        running[r] += u[j][r];
        tau[r] = std::max(tau[r], (running[r] - T(1)) / rank);
      }
    }
    // The shift on the unsorted entries, transposed back.
    for (int k = 0; k < M; ++k) {
      for (int64_t r = 0; r < kBlock; ++r) x[k][r] = std::max(T(0), x[k][r] - tau[r]);
    }
    for (int64_t r = 0; r < n; ++r) {
      for (int k = 0; k < M; ++k) block[r * M + k] = x[k][r];
    }
  }
}

void project_rows_to_simplex_(at::Tensor& theta);  // in place, float32/64 CPU

}  // namespace dxct::recon
