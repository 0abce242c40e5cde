// Euclidean projection of each row of an [N, m] tensor onto the probability
// simplex {theta >= 0, sum theta = 1}: the sort-based algorithm of Wang &
// Carreira-Perpinan (2013), O(m log m) per row, parallel over rows.
// Non-finite rows become the uniform distribution. Tests: test_simplex.cpp.
#pragma once

#include <ATen/Tensor.h>

namespace dxct::recon {

void project_rows_to_simplex_(at::Tensor& theta);  // in place, float32/64 CPU

}  // namespace dxct::recon
