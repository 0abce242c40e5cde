// Label images on grids of different resolution (plain C++, no libtorch).
//
// A grid refined by an integer factor f splits every voxel into f x f (2D) or
// f x f x f (3D) voxels of 1/f the size, centred on the same origin, so that
// voxel (k, i, j) of the coarse grid covers the fine voxels (k f + a, i f + b,
// j f + c), 0 <= a, b, c < f. downsample_labels maps a fine label image back
// onto the coarse grid by block-wise majority, ties to the lowest label.
//
// Used by the phantom generator (a phantom finer than the reconstruction
// grid) and by the reconstruction on a refined grid (`grid_refinement`,
// apps/dxct/methods.h run_method_refined). Tests: tests/recon/test_label_grid.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include "recon/geometry/geometry.h"

namespace dxct::recon {

// The volume refined by `factor` (rows and columns; slices too in 3D).
// Throws std::invalid_argument when factor < 1.
VolumeGeometry refined_volume(const VolumeGeometry& volume, int factor);

// nz = 1 is a 2D image: only rows and columns are reduced. Otherwise all
// three axes are. Every reduced axis must be a multiple of factor; throws
// std::invalid_argument naming the shape otherwise.
std::vector<uint8_t> downsample_labels(const std::vector<uint8_t>& labels, int64_t nz, int64_t ny,
                                       int64_t nx, int factor);

}  // namespace dxct::recon
