// Per-voxel pieces of the isotropic TV over Theta (total_variation.h), shared
// by the stand-alone TV gradient and the fused categorical update.
#pragma once

#include <cmath>
#include <cstdint>

namespace dxct::recon::tv {

struct Grid {
  int64_t nz, ny, nx, m;
};

// Indices of the forward neighbours (+x, +y, +z; -1 across a face) and the
// backward ones (-x, -y, -z) of voxel idx.
struct Neighbours {
  int64_t fwd[3], bwd[3];
};

inline Neighbours neighbours(const Grid& s, int64_t idx) {
  const int64_t j = idx % s.nx, i = (idx / s.nx) % s.ny, k = idx / (s.nx * s.ny);
  const int64_t plane = s.nx * s.ny;
  return {{j + 1 < s.nx ? idx + 1 : -1, i + 1 < s.ny ? idx + s.nx : -1,
           k + 1 < s.nz ? idx + plane : -1},
          {j > 0 ? idx - 1 : -1, i > 0 ? idx - s.nx : -1, k > 0 ? idx - plane : -1}};
}

// Adds weight * dTV/dtheta_{idx, c} to out[c] for every channel, given
// 1 / norm for every voxel.
template <class T>
inline void add_gradient_row(const T* th, const Grid& s, const double* inv_norm, int64_t idx,
                             double weight, double* out) {
  const Neighbours nb = neighbours(s, idx);
  const T* self = th + idx * s.m;
  const double own = weight * inv_norm[idx];
  for (int a = 0; a < 3; ++a) {
    // d TV_idx / d theta_idx: -(theta_fwd - theta_idx) / norm_idx.
    if (nb.fwd[a] >= 0) {
      const T* other = th + nb.fwd[a] * s.m;
      for (int64_t c = 0; c < s.m; ++c) {
        out[c] -= own * (static_cast<double>(other[c]) - static_cast<double>(self[c]));
      }
    }
    // d TV_prev / d theta_idx: (theta_idx - theta_prev) / norm_prev.
    if (nb.bwd[a] >= 0) {
      const T* prev = th + nb.bwd[a] * s.m;
      const double w = weight * inv_norm[nb.bwd[a]];
      for (int64_t c = 0; c < s.m; ++c) {
        out[c] += w * (static_cast<double>(self[c]) - static_cast<double>(prev[c]));
      }
    }
  }
}

}  // namespace dxct::recon::tv
