// The categorical method on a grid finer than the scan's (`--refine N`,
// `grid_refinement`), coarse to fine.
//
// A real object is not made of the scan grid's voxels: a voxel that two
// materials share has an attenuation between theirs, and on the scan's grid
// the fit moves boundaries to explain it. A run on the grid refined by f per
// axis (recon/geometry/label_grid.h) can put the boundary inside the voxel.
// From scratch that run has f^2 (2D) / f^3 (3D) times the unknowns and, with
// few views, loses what the scan's grid gets right (20 views, 128^2, tuning
// seeds 1 / 2: 99.91 / 99.98% on the grid, 83.33 / 92.54% refined from
// SIRT). So the refinement here continues the scan-grid run instead:
//   1. the categorical run on the scan's grid (its own start, iterations, TV);
//   2. Theta copied into every fine voxel of its coarse voxel;
//   3. `iterations` more steps on the fine grid, the TV weight times
//      `tv_factor` of the scan-grid run's (the TVR-DART start's factor
//      included when that run started from TVR-DART);
//   4. labels on the scan's grid by block majority of the fine labels
//      (block_labels).
// Chosen on the tuning seeds 1-4 (README "Method and defaults"): fan30fine
// (a phantom 2x finer than the 128^2 grid, 30 fan views) 95.32 / 95.82 /
// 96.16 / 94.29% on the grid, 99.93 / 99.88 / 99.85 / 99.54% refined; at 20
// parallel views on an object made of the grid's voxels 99.91 / 99.98 /
// 99.91 / 81.56% on the grid, 99.77 / 99.79 / 99.97 / 81.41% refined (from
// SIRT on the fine grid alone, start "fresh": 83.33 / 92.54% on seeds 1 / 2).
// Tried: iterations 500 / 1000 / 1500-2000 after a shorter scan-grid run,
// tv_factor 1 / 1.5 / 2 / 3 / 4, and a second, fresh run keeping the lower
// objective (at 20 views the lower objective was the worse segmentation:
// seed 2 92.91% against 99.91%). Tests: tests/recon/test_grid_refinement.cpp.
//
// Automatic (`grid_refinement` "auto", `dxct reconstruct --refine auto`): steps
// 1-3 run, but the fine grid is kept only when it explains
// the data far better than the scan's grid, measured by the residual of the
// hard labels (CategoricalSolver::label_residual) on each grid:
//   - after `probe_iterations` fine steps, a fine residual above
//     `probe_ratio` x the scan grid's ends the fine run (it saves time: the
//     decision is the next check's; 0 or at least `iterations`: no probe);
//   - after all of them, the fine labels are kept if their residual is at
//     most `keep_ratio` x the scan grid's, else the scan grid's result is
//     returned unchanged.
// Noise and the model's other errors (beam hardening, scatter) stay in the
// residual on any grid, so only an object whose detail the scan grid cannot
// hold gives a tenfold drop. The thresholds and what they decide on phantoms
// and on the real gel phantom: README "Method and defaults".
#pragma once

#include <cmath>
#include <string>

#include <ATen/Tensor.h>

#include "recon/geometry/geometry.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/problem.h"

namespace dxct::recon {

// How to refine (the factor, how much, is the caller's: grid_refinement).
struct GridRefinementOptions {
  int iterations = 1000;  // steps on the fine grid after the scan-grid run
  double tv_factor = 2.0;  // the fine grid's TV weight over the scan grid's
  // "continue" (steps 1-4 above) or "fresh": the fine grid alone from the
  // method's own start (categorical iterations, the TV weight times
  // tv_factor), no scan-grid run. Fresh can reach a better minimum when the
  // scan grid's run is wrong in whole regions (README "Accuracy") and is
  // much worse with few views (20 views, seeds 1 / 2: 83.33 / 92.54%
  // against 99.77 / 99.79%).
  std::string start = "continue";
  // The automatic test (above); needs start "continue".
  bool automatic = false;
  int probe_iterations = 200;
  double probe_ratio = 0.3;
  double keep_ratio = 0.1;
  void validate() const;  // throws std::invalid_argument naming the field
};

// What the automatic test measured (run_categorical_refined, automatic).
struct RefinementTest {
  bool kept = false;               // the fine grid's labels were returned
  double probe_ratio = NAN;        // fine / scan-grid residual after probe_iterations (NaN: not reached)
  double final_ratio = NAN;        // after every fine step (NaN: stopped at the probe)
  int fine_iterations = 0;         // fine steps run
  double seconds_on_fine = 0.0;    // after the scan grid's run (the fine solver's set-up included), kept or not
};

// Theta [N_coarse, m] of `coarse` copied into the fine voxels of the grid
// refined by factor: [N_fine, m].
at::Tensor upsample_theta(const at::Tensor& theta, const VolumeGeometry& coarse, int factor);

// Labels [nz, ny, nx] (uint8) on `coarse` from the fine Theta [N_fine, m]:
// the block majority of the fine voxels' argmax, ties to the lowest label
// (downsample_labels, the convention of a phantom's truth on a coarser grid).
// Tried instead: the largest sum of Theta over the block (fan30fine seeds
// 1 / 2: 99.46 / 99.41% against 99.93 / 99.88%; 30 views at 5e4 photons:
// 99.07 / 99.19% against 98.85 / 98.99%).
at::Tensor block_labels(const at::Tensor& fine_theta, const VolumeGeometry& coarse, int factor);

// Steps 1-4 above. `coarse` and `fine` are the same data on the scan's grid
// and on the grid refined by `factor` (their projectors' volumes must say
// so; factor 1 runs step 1 only and ignores `fine`). The result's labels are on the scan's grid; theta, confidence and
// residual are the fine grid's; iterations counts both runs. Offsets are not
// supported (refused). Progress reports both runs as one. With
// options.automatic the result is the scan grid's run (iterations, theta,
// residual, loss history: its own) unless the fine grid is kept; `test`
// (optional) receives what was measured. A scan grid whose labels fit the
// data exactly (residual 0) is kept without a fine step. Cancelled during the
// fine run, or diverging there, the automatic mode returns the scan grid's
// result.
CategoricalResult run_categorical_refined(const Problem& coarse, const Problem& fine, int factor,
                                          const CategoricalOptions& categorical,
                                          const GridRefinementOptions& options,
                                          const ProgressCallback& progress = {},
                                          RefinementTest* test = nullptr);

}  // namespace dxct::recon
