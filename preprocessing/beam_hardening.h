// Beam-hardening linearization of measured optical depths: a polynomial
// without constant term, tau_lin = sum_{k=1..K} c_k tau^k, that maps the
// measured (polychromatic) optical depth to the linear model mu * length.
// Fitted on a reference object of one known material (HTC2022: the solid
// disc) against the chord lengths of its segmentation, scaled by the
// material's calibrated mu (docs/calibration.md). Pure functions, no state.
// Tests: tests/preprocessing/test_beam_hardening.cpp.
#pragma once

#include <cstddef>
#include <vector>

namespace dxct::preprocessing {

// tau[i] <- sum_k coefficients[k-1] * tau[i]^k, in place. Non-finite values
// stay as they are (the scan's mask handles them); negative values (noise
// around 0) go through the same polynomial, which is close to c_1 tau there.
// tau_max > 0 (the largest depth the polynomial was fitted on): beyond it
// the polynomial goes on as its tangent there, not as a high power that may
// swing far from the data; 0: the polynomial everywhere.
void linearize_beam_hardening(float* tau, size_t n, const std::vector<double>& coefficients,
                              double tau_max = 0.0);

// The polynomial's slope at t, sum_k k c_k t^(k-1).
double beam_hardening_slope(const std::vector<double>& coefficients, double t);

// Least-squares fit of c_1..c_degree minimizing
// sum_i w_i (sum_k c_k measured_i^k - target_i)^2 over the pixels with
// w_i > 0 and finite values (weights may be null: all 1). Throws
// std::invalid_argument on degree < 1 or > 8 or too few usable pixels.
std::vector<double> fit_beam_hardening(const float* measured, const float* target,
                                       const float* weights, size_t n, int degree);

}  // namespace dxct::preprocessing
