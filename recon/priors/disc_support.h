// Object support from the data: the outline of a disc-shaped object (the
// HTC2022 acrylic discs) fitted to the edges of its shadow, so that voxels
// outside it can be fixed to air (a scene's prior knowledge, as the best
// model-based HTC2022 entry used).
//
// Per 2D fan or parallel projection, the first and last detector columns
// whose optical depth exceeds `edge_tau` (interpolated to sub-pixel) give two
// rays tangent to the object. A disc of centre c and radius R touches a
// tangent line with outward unit normal n through the point s when
// n . c + R = n . s, which is linear in (c_x, c_y, R): least squares over all
// edges, then edges whose residual is above max(3 x the median absolute
// residual, `min_outlier_mm`) are dropped (a cut in the rim, a truncated
// projection) and the fit repeated. Projections whose shadow reaches the end
// of the detector, or that see no object, contribute no edges. Plain C++.
// Tests: tests/recon/test_disc_support.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include "recon/geometry/geometry.h"

namespace dxct::recon {

struct DiscFit {
  double cx_mm = 0.0, cy_mm = 0.0, radius_mm = 0.0;
  int edges = 0;          // tangent lines used in the final fit
  double rms_mm = 0.0;    // their RMS residual
};

struct DiscFitOptions {
  double edge_tau = 0.05;       // optical depth that marks the object
  double min_outlier_mm = 0.3;  // never drop an edge closer than this
  int rounds = 3;               // outlier-rejection rounds
};

// tau: [n_proj][cols] (2D geometries: rows = 1). Throws
// std::invalid_argument on a 3D geometry, a size mismatch or fewer than 3
// usable edges.
DiscFit fit_disc_support(const ProjectionGeometry& geometry, const std::vector<float>& tau,
                         const DiscFitOptions& options = {});

// 1 for voxels whose centre lies within radius + margin of the centre, else
// 0: [ny][nx] of a 2D volume (docs/scan_format.md voxel centres).
std::vector<uint8_t> disc_mask(const VolumeGeometry& volume, const DiscFit& disc, double margin_mm);

}  // namespace dxct::recon
