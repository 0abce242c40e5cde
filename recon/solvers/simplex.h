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
template <class T>
inline void project_row_to_simplex(T* row, int64_t m) {
  constexpr int64_t kMaxStack = 64;
  T sorted[kMaxStack];
  bool finite = true;
  for (int64_t k = 0; k < m; ++k) {
    finite = finite && std::isfinite(row[k]);
    sorted[k] = row[k];
  }
  if (!finite) {
    for (int64_t k = 0; k < m; ++k) row[k] = T(1) / static_cast<T>(m);
    return;
  }
  // Insertion sort, descending: m is small (the number of materials).
  for (int64_t k = 1; k < m; ++k) {
    const T x = sorted[k];
    int64_t j = k - 1;
    while (j >= 0 && sorted[j] < x) {
      sorted[j + 1] = sorted[j];
      --j;
    }
    sorted[j + 1] = x;
  }
  double cumulative = 0.0, shift = 0.0;
  for (int64_t k = 0; k < m; ++k) {
    cumulative += sorted[k];
    const double candidate = (cumulative - 1.0) / static_cast<double>(k + 1);
    if (sorted[k] - candidate > 0) shift = candidate;
  }
  for (int64_t k = 0; k < m; ++k) {
    row[k] = static_cast<T>(std::max(0.0, static_cast<double>(row[k]) - shift));
  }
}


void project_rows_to_simplex_(at::Tensor& theta);  // in place, float32/64 CPU

}  // namespace dxct::recon
