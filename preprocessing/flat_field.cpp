#include "preprocessing/flat_field.h"

#include <cmath>

namespace dxct::preprocessing {

InvalidPixelCounts& InvalidPixelCounts::operator+=(
    const InvalidPixelCounts& other) {
  non_finite += other.non_finite;
  non_positive += other.non_positive;
  saturated += other.saturated;
  return *this;
}

// Each invalid pixel is counted once, in the first class that applies:
// non-finite, then non-positive, then saturated.
InvalidPixelCounts correct_intensity(const float* counts, const float* dark,
                                     const float* flat, size_t n, float* tau,
                                     float* weight,
                                     const CorrectionOptions& options) {
  InvalidPixelCounts invalid;
  const double saturation = options.saturation_counts;
  for (size_t p = 0; p < n; ++p) {
    const double i = counts[p], d = dark[p], f = flat[p];
    tau[p] = 0.0f;
    weight[p] = 0.0f;
    if (!std::isfinite(i) || !std::isfinite(d) || !std::isfinite(f)) {
      ++invalid.non_finite;
      continue;
    }
    const double signal = i - d, open_beam = f - d;
    if (!(signal > 0) || !(open_beam > 0)) {
      ++invalid.non_positive;
      continue;
    }
    if (i >= saturation) {
      ++invalid.saturated;
      continue;
    }
    const double t = -std::log(signal / open_beam);
    if (!std::isfinite(static_cast<float>(t))) {
      // Only reachable through float overflow of an extreme ratio.
      ++invalid.non_finite;
      continue;
    }
    tau[p] = static_cast<float>(t);
    weight[p] = 1.0f;
  }
  return invalid;
}

InvalidPixelCounts mask_log(const float* tau_in, size_t n, float* tau,
                            float* weight) {
  InvalidPixelCounts invalid;
  for (size_t p = 0; p < n; ++p) {
    if (std::isfinite(tau_in[p])) {
      tau[p] = tau_in[p];
      weight[p] = 1.0f;
    } else {
      tau[p] = 0.0f;
      weight[p] = 0.0f;
      ++invalid.non_finite;
    }
  }
  return invalid;
}

}  // namespace dxct::preprocessing
