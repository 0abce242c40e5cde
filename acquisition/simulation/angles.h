// Projection angle sets.
#pragma once

#include <vector>

namespace dxct::acquisition {

// n angles in [0, 2 pi): angle_k = frac(k * phi) * 2 pi with phi the golden
// ratio conjugate (0.618...), in acquisition order. Each new angle falls in
// the largest gap left by the earlier ones.
std::vector<double> golden_ratio_angles(int n);

// n angles uniformly spaced over [start, start + arc): start + k * arc / n.
std::vector<double> uniform_arc_angles(int n, double arc_rad,
                                       double start_rad = 0.0);

}  // namespace dxct::acquisition
