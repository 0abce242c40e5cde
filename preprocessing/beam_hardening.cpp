#include "preprocessing/beam_hardening.h"

#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

namespace dxct::preprocessing {

namespace {

// Horner: t (c1 + t (c2 + t (c3 + ...))).
double polynomial(const std::vector<double>& coefficients, double t) {
  double acc = 0.0;
  for (size_t k = coefficients.size(); k-- > 0;) acc = acc * t + coefficients[k];
  return acc * t;
}

}  // namespace

double beam_hardening_slope(const std::vector<double>& coefficients, double t) {
  double acc = 0.0;
  for (size_t k = coefficients.size(); k-- > 0;) acc = acc * t + static_cast<double>(k + 1) * coefficients[k];
  return acc;
}

void linearize_beam_hardening(float* tau, size_t n, const std::vector<double>& coefficients, double tau_max) {
  if (coefficients.empty()) return;
  const bool bounded = tau_max > 0 && std::isfinite(tau_max);
  const double at_max = bounded ? polynomial(coefficients, tau_max) : 0.0;
  const double slope_at_max = bounded ? beam_hardening_slope(coefficients, tau_max) : 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double t = tau[i];
    if (!std::isfinite(t)) continue;
    tau[i] = static_cast<float>(bounded && t > tau_max ? at_max + slope_at_max * (t - tau_max)
                                                       : polynomial(coefficients, t));
  }
}

std::vector<double> fit_beam_hardening(const float* measured, const float* target,
                                       const float* weights, size_t n, int degree) {
  if (degree < 1 || degree > 8) {
    throw std::invalid_argument("beam-hardening polynomial degree must be 1..8, found " +
                                std::to_string(degree));
  }
  const size_t d = static_cast<size_t>(degree);
  std::vector<double> ata(d * d, 0.0), atb(d, 0.0), powers(d);
  size_t used = 0;
  for (size_t i = 0; i < n; ++i) {
    const double w = weights ? weights[i] : 1.0;
    const double t = measured[i], y = target[i];
    if (!(w > 0) || !std::isfinite(t) || !std::isfinite(y)) continue;
    double p = t;
    for (size_t k = 0; k < d; ++k, p *= t) powers[k] = p;
    for (size_t a = 0; a < d; ++a) {
      atb[a] += w * powers[a] * y;
      for (size_t b = 0; b < d; ++b) ata[a * d + b] += w * powers[a] * powers[b];
    }
    ++used;
  }
  if (used < 2 * d) {
    throw std::invalid_argument("too few usable pixels (" + std::to_string(used) +
                                ") to fit a beam-hardening polynomial of degree " +
                                std::to_string(degree));
  }
  // Gaussian elimination with partial pivoting on the small normal system.
  for (size_t col = 0; col < d; ++col) {
    size_t pivot = col;
    for (size_t r = col + 1; r < d; ++r) {
      if (std::abs(ata[r * d + col]) > std::abs(ata[pivot * d + col])) pivot = r;
    }
    if (!(std::abs(ata[pivot * d + col]) > 0)) {
      throw std::invalid_argument("the beam-hardening fit is singular (all measured values equal?)");
    }
    if (pivot != col) {
      for (size_t k = 0; k < d; ++k) std::swap(ata[col * d + k], ata[pivot * d + k]);
      std::swap(atb[col], atb[pivot]);
    }
    for (size_t r = col + 1; r < d; ++r) {
      const double f = ata[r * d + col] / ata[col * d + col];
      for (size_t k = col; k < d; ++k) ata[r * d + k] -= f * ata[col * d + k];
      atb[r] -= f * atb[col];
    }
  }
  std::vector<double> c(d);
  for (size_t r = d; r-- > 0;) {
    double s = atb[r];
    for (size_t k = r + 1; k < d; ++k) s -= ata[r * d + k] * c[k];
    c[r] = s / ata[r * d + r];
  }
  return c;
}

}  // namespace dxct::preprocessing
