// Filtered back projection: FBP for parallel beams, FDK-style weighted
// filtered back projection for fan (2D) and cone (3D) beams with a flat
// detector (Feldkamp, Davis & Kress 1984; Kak & Slaney ch. 3).
//
// Per projection: detector coordinates are scaled to the plane through the
// origin parallel to the detector (magnification SD/SO), divergent data are
// cosine-weighted by SO / sqrt(SO^2 + a^2 + b^2), each row is convolved with
// the discrete Ram-Lak kernel, and every voxel gathers the bilinearly
// interpolated filtered value at its projection, weighted by (SO / L)^2 with
// L the voxel's distance from the source along the detector normal. The sum
// is scaled by pi / n_proj (exact for uniform views over 180 or 360 degrees;
// short fan scans get no Parker weights, so use FBP there as a preview).
// A left-out pixel (weight 0: masked, dead, saturated) is filled in along
// its detector row from the measured pixels beside it; other weights do not
// enter. Output in 1/mm; labels by midpoint thresholds. Tests:
// test_fbp_solver.cpp.
#pragma once

#include <ATen/Tensor.h>

#include "recon/solvers/problem.h"

namespace dxct::recon {

struct FbpResult {
  at::Tensor mu;      // [nz, ny, nx] float32
  at::Tensor labels;  // [nz, ny, nx] uint8
};

FbpResult reconstruct_fbp(const Problem& problem);

}  // namespace dxct::recon
