// Euclidean projection of each row of an [N, m] tensor onto the probability
// simplex {theta >= 0, sum theta = 1}: the sort-based algorithm of Wang &
// Carreira-Perpinan (2013), O(m log m) per row, parallel over rows.
// Non-finite rows become the uniform distribution. Tests: test_simplex.cpp.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <ATen/Tensor.h>

namespace dxct::recon {

// One row of m <= 64 values, in place.
// Michelot's algorithm: the shift tau = (sum of the kept entries - 1) /
// (their count) is recomputed after dropping the entries at or below it,
// until none drops (at most m rounds, usually two). Same result as the sort.
// M > 0 fixes the row length at compile time (m is then ignored).
template <class T, int M = 0>
inline void project_row_to_simplex(T* row, int64_t m_runtime) {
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

void project_rows_to_simplex_(at::Tensor& theta);  // in place, float32/64 CPU

}  // namespace dxct::recon
