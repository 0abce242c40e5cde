#include "acquisition/simulation/angles.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dxct::acquisition {

namespace {

constexpr double kTwoPi = 6.283185307179586476925286766559;

void check_count(int n, const char* what) {
  if (n < 1) {
    std::ostringstream msg;
    msg << what << ": n = " << n << " angles; use n >= 1";
    throw std::invalid_argument(msg.str());
  }
}

}  // namespace

std::vector<double> golden_ratio_angles(int n) {
  check_count(n, "golden_ratio_angles");
  const double phi = (std::sqrt(5.0) - 1.0) / 2.0;  // 0.6180339887...
  std::vector<double> angles(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * phi;
    double a = (t - std::floor(t)) * kTwoPi;
    if (a >= kTwoPi) a -= kTwoPi;  // guard the last ulp
    angles[static_cast<size_t>(k)] = a;
  }
  return angles;
}

std::vector<double> uniform_arc_angles(int n, double arc_rad,
                                       double start_rad) {
  check_count(n, "uniform_arc_angles");
  if (!(arc_rad > 0.0) || !std::isfinite(arc_rad)) {
    std::ostringstream msg;
    msg << "uniform_arc_angles: arc_rad = " << arc_rad
        << "; use a finite arc > 0 (e.g. pi or 2 pi)";
    throw std::invalid_argument(msg.str());
  }
  if (!std::isfinite(start_rad)) {
    std::ostringstream msg;
    msg << "uniform_arc_angles: start_rad = " << start_rad
        << "; use a finite start angle";
    throw std::invalid_argument(msg.str());
  }
  std::vector<double> angles(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    angles[static_cast<size_t>(k)] =
        start_rad + static_cast<double>(k) * arc_rad / static_cast<double>(n);
  }
  return angles;
}

}  // namespace dxct::acquisition
