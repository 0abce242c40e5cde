// Dark/flat correction and -log: pure functions, no state, no threads.
//
// tau = -log((I - D) / (F - D)) per detector pixel. A pixel is invalid (its
// weight is 0 and its tau is 0) when any input is NaN or inf, when I - D <= 0
// (zero or negative counts after dark subtraction), when F - D <= 0 (a dead
// flat-field pixel), or when I >= saturation_counts (saturated). For data that
// is already optical depth, only non-finite pixels are invalid.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>

namespace dxct::preprocessing {

struct InvalidPixelCounts {
  int64_t non_finite = 0;
  int64_t non_positive = 0;  // I - D <= 0 or F - D <= 0
  int64_t saturated = 0;
  int64_t total() const { return non_finite + non_positive + saturated; }
  InvalidPixelCounts& operator+=(const InvalidPixelCounts& other);
};

struct CorrectionOptions {
  // Counts at or above this are saturated; infinity disables the check.
  double saturation_counts = std::numeric_limits<double>::infinity();
};

// One frame of n pixels: counts, dark and flat are each n values (dark and
// flat already averaged over their frames). Writes tau[n] and weight[n].
InvalidPixelCounts correct_intensity(const float* counts, const float* dark,
                                     const float* flat, size_t n, float* tau,
                                     float* weight,
                                     const CorrectionOptions& options = {});

// Log data: copies tau, sets weight 0 (and tau 0) on non-finite pixels.
InvalidPixelCounts mask_log(const float* tau_in, size_t n, float* tau,
                            float* weight);

}  // namespace dxct::preprocessing
