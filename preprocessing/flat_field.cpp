#include "preprocessing/flat_field.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace dxct::preprocessing {

RayWeights parse_ray_weights(const std::string& name) {
  if (name == "uniform") return RayWeights::uniform;
  if (name == "transmission") return RayWeights::transmission;
  throw std::invalid_argument("unknown ray weights '" + name + "'; use one of: uniform, transmission");
}

std::string to_string(RayWeights weights) {
  return weights == RayWeights::transmission ? "transmission" : "uniform";
}

void apply_ray_weights(RayWeights weights, const float* tau, float* weight, size_t n) {
  if (weights == RayWeights::uniform) return;
  for (size_t p = 0; p < n; ++p) {
    // Capped at an open-beam ray's: counts above the flat are noise (or a
    // hot pixel), not a ray that is surer than an unattenuated one.
    if (weight[p] > 0) weight[p] *= static_cast<float>(std::exp(-std::max(0.0, static_cast<double>(tau[p]))));
  }
}

InvalidPixelCounts& InvalidPixelCounts::operator+=(
    const InvalidPixelCounts& other) {
  non_finite += other.non_finite;
  non_positive += other.non_positive;
  saturated += other.saturated;
  return *this;
}

double open_beam_floor(const float* dark, const float* flat, size_t n) {
  std::vector<double> open;
  open.reserve(n);
  for (size_t p = 0; p < n; ++p) {
    const double f = static_cast<double>(flat[p]) - static_cast<double>(dark[p]);
    if (f > 0 && std::isfinite(f)) open.push_back(f);
  }
  if (open.empty()) return 0.0;
  auto middle = open.begin() + static_cast<std::ptrdiff_t>(open.size() / 2);
  std::nth_element(open.begin(), middle, open.end());
  return kDeadPixelFraction * *middle;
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
    if (!(signal > 0) || !(open_beam > 0) || open_beam < options.min_open_beam) {
      ++invalid.non_positive;
      continue;
    }
    if (i >= saturation || f >= saturation) {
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
  apply_ray_weights(options.ray_weights, tau, weight, n);
  return invalid;
}

InvalidPixelCounts mask_log(const float* tau_in, size_t n, float* tau,
                            float* weight, const CorrectionOptions& options) {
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
  apply_ray_weights(options.ray_weights, tau, weight, n);
  return invalid;
}

}  // namespace dxct::preprocessing
