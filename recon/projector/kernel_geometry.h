// Conversion of validated geometry values to the plain structs the kernels
// (CPU and CUDA) read.
#pragma once

#include <vector>

#include "recon/geometry/geometry.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

inline kernel::GridDesc grid_desc(const VolumeGeometry& v) {
  kernel::GridDesc g;
  g.n[0] = v.nx;
  g.n[1] = v.ny;
  g.n[2] = v.nz;
  g.v[0] = v.vx_mm;
  g.v[1] = v.vy_mm;
  g.v[2] = v.vz_mm;
  for (int a = 0; a < 3; ++a) g.lo[a] = -0.5 * static_cast<double>(g.n[a]) * g.v[a];
  return g;
}

inline std::vector<kernel::ProjectionDesc> projection_descs(
    const ProjectionGeometry& geometry) {
  std::vector<kernel::ProjectionDesc> out(geometry.vectors.size());
  for (size_t p = 0; p < out.size(); ++p) {
    const auto& v = geometry.vectors[p];
    for (int k = 0; k < 3; ++k) {
      out[p].ray_or_src[k] = v[k];
      out[p].det[k] = v[3 + k];
      out[p].u[k] = v[6 + k];
      out[p].v[k] = v[9 + k];
    }
  }
  return out;
}

}  // namespace dxct::recon
