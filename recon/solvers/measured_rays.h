// The check every solver makes before it starts: some ray with a non-zero
// weight must cross the volume, or there is nothing to reconstruct from and
// a solver would return its start (all air) as if it were a result.
#pragma once

#include <cmath>
#include <stdexcept>

namespace dxct::recon {

// backprojected_weight: a sum or mean of A^T w or of (A o A)^T w (the
// squared entries of A weighted by w), > 0 exactly when a ray of positive
// weight crosses a voxel (weights are >= 0).
inline void require_measured_rays(double backprojected_weight) {
  if (!(backprojected_weight > 0) || !std::isfinite(backprojected_weight)) {
    throw std::invalid_argument(
        "no ray with a non-zero weight crosses the volume; check the geometry "
        "and the data (every pixel may be masked as invalid)");
  }
}

}  // namespace dxct::recon
