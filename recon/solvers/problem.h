// What every solver reconstructs from: a projector, measured optical depths
// and per-ray weights (0 = left out), and the scene's known attenuations.
#pragma once

#include <functional>
#include <utility>
#include <vector>

#include <ATen/Tensor.h>

#include "recon/projector/projector.h"

namespace dxct::recon {

struct Problem {
  const Projector* projector = nullptr;
  at::Tensor tau;              // [rays] float32, optical depths
  at::Tensor weights;          // [rays] float32, w_r >= 0
  std::vector<double> mu_per_mm;  // known materials, label order
  // Optional: c = (A o A)^T w ([voxels] float32), when the caller keeps it up
  // to date (the live pipeline adds each frame's share as it arrives);
  // otherwise the solvers compute it with one squared back projection.
  at::Tensor squared_backprojection;
};

// Checks shapes, dtypes, finiteness of the weighted data and the material
// list, and that neither the data nor the largest mu across the volume's
// diagonal exceeds kMaxOpticalDepth; throws std::invalid_argument naming the
// problem.
constexpr double kMaxOpticalDepth = 1e4;
void validate_problem(const Problem& problem);

// A copy ready for the solvers: tau and weights flat, contiguous float32,
// and the data of left-out rays (weight 0, possibly NaN) set to 0 so that
// sums like A^T (w o e) stay finite. Validates first.
Problem prepared(const Problem& problem);

// The same data on another projector of the same rays (a refined grid's):
// its squared back projection, which belongs to the old grid, is dropped.
Problem on_projector(const Problem& problem, const Projector& projector);

// The smallest and largest known attenuation (1/mm).
std::pair<double, double> mu_range(const std::vector<double>& mu_per_mm);

// Called after each iteration (1-based); return false to stop early.
using ProgressCallback = std::function<bool(int iteration, int total)>;

// sum_r w_r e_r^2 of hard labels (any shape, one per voxel of the problem's
// volume; e = A mu[labels] - tau). problem: prepared (left-out rays have
// tau 0).
double labels_residual(const Problem& problem, const at::Tensor& labels);

// Threshold a continuous attenuation volume at the midpoints between the
// sorted coefficients; returns uint8 labels in the materials' order.
at::Tensor threshold_labels(const at::Tensor& mu_volume,
                            const std::vector<double>& mu_per_mm);

}  // namespace dxct::recon
