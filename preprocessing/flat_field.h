// Dark/flat correction and -log: pure functions, no state, no threads.
//
// tau = -log((I - D) / (F - D)) per detector pixel. A pixel is invalid (its
// weight is 0 and its tau is 0) when any input is NaN or inf, when I - D <= 0
// (zero or negative counts after dark subtraction), when F - D <= 0 or below
// options.min_open_beam (a dead flat-field pixel), or when I or F >= saturation_counts (saturated: a flat
// pixel saturated in any of its frames reads as such in the mean,
// reference_mean_pixel). For data that
// is already optical depth, only non-finite pixels are invalid. A valid
// pixel's weight is 1, or its transmission with RayWeights::transmission.
// Tests: tests/preprocessing/test_flat_field.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>

namespace dxct::preprocessing {

struct InvalidPixelCounts {
  int64_t non_finite = 0;
  int64_t non_positive = 0;  // I - D <= 0 or F - D <= 0
  int64_t saturated = 0;
  int64_t total() const { return non_finite + non_positive + saturated; }
  InvalidPixelCounts& operator+=(const InvalidPixelCounts& other);
};

// How a valid pixel's weight in the data term is set (an invalid pixel's is 0
// either way).
enum class RayWeights {
  uniform,       // 1 (ordinary least squares)
  transmission,  // min(1, exp(-tau)): under photon noise var(tau) ~ 1 / counts,
                 // so this is the inverse variance relative to an open-beam ray
};

// "uniform" / "transmission"; throws std::invalid_argument naming the value
// and the allowed ones.
RayWeights parse_ray_weights(const std::string& name);
std::string to_string(RayWeights weights);

struct CorrectionOptions {
  // Counts at or above this are saturated; infinity disables the check.
  double saturation_counts = std::numeric_limits<double>::infinity();
  // F - D below this (but > 0) is a dead pixel as F - D <= 0 is: its depths
  // would be noise at full weight. open_beam_floor gives the usual value.
  double min_open_beam = 0.0;
  RayWeights ray_weights = RayWeights::uniform;
};

// One frame of n pixels: counts, dark and flat are each n values (dark and
// flat already averaged over their frames). Writes tau[n] and weight[n].
InvalidPixelCounts correct_intensity(const float* counts, const float* dark,
                                     const float* flat, size_t n, float* tau,
                                     float* weight,
                                     const CorrectionOptions& options = {});

// A pixel whose open beam F - D is below this fraction of the detector's
// median open beam is dead (or shadowed): open_beam_floor.
constexpr double kDeadPixelFraction = 0.01;

// kDeadPixelFraction times the median F - D over the n pixels with F - D > 0
// (0 when there are none): CorrectionOptions::min_open_beam for these
// averaged dark and flat frames.
double open_beam_floor(const float* dark, const float* flat, size_t n);

// One pixel of an averaged dark or flat: the mean of its frames, or, where
// a frame reached saturation_counts, the largest value (>= saturation_counts,
// so correct_intensity counts the pixel as saturated: a clipped flat would
// make every view's tau there too low).
inline float reference_mean_pixel(double sum, double largest, double frames, double saturation_counts) {
  return static_cast<float>(largest >= saturation_counts ? largest : sum / frames);
}

// Log data: copies tau, sets weight 0 (and tau 0) on non-finite pixels
// (saturation_counts does not apply to it).
InvalidPixelCounts mask_log(const float* tau_in, size_t n, float* tau,
                            float* weight, const CorrectionOptions& options = {});

// The valid pixels' weights as `weights` says, from their tau (weight 0
// stays 0): what correct_intensity and mask_log do with options.ray_weights.
void apply_ray_weights(RayWeights weights, const float* tau, float* weight, size_t n);

}  // namespace dxct::preprocessing
