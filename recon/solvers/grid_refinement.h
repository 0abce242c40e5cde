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
//   3. up to `iterations` more steps on the fine grid, the TV weight times
//      `tv_factor` of the scan-grid run's (the TVR-DART start's factor
//      included when that run started from TVR-DART), until the residual of
//      the fine labels stops falling (below);
//   4. labels on the scan's grid by block majority of the fine labels
//      (block_labels).
// Chosen on the tuning seeds 1-4 (docs/method.md, "Grid refinement"): fan30fine
// (a phantom 2x finer than the 128^2 grid, 30 fan views) 95.32 / 95.82 /
// 96.16 / 94.29% on the grid, 99.93 / 99.88 / 99.85 / 99.54% refined with
// 1000 fine steps (99.93 / 99.88 / 99.85 / 99.93% run to convergence); at 20
// parallel views on an object made of the grid's voxels 99.91 / 99.98 /
// 99.91 / 81.56% on the grid, 99.77 / 99.79 / 99.97 / 81.41% refined (from
// SIRT on the fine grid alone, start "fresh": 83.33 / 92.54% on seeds 1 / 2).
// Tried: iterations 500 / 1000 / 1500-2000 after a shorter scan-grid run,
// tv_factor 1 / 1.5 / 2 / 3 / 4, and a second, fresh run keeping the lower
// objective (at 20 views the lower objective was the worse segmentation:
// seed 2 92.91% against 99.91%). Tests: tests/recon/test_grid_refinement.cpp.
//
// Convergence: the residual of the hard labels (CategoricalSolver::
// label_residual) on the fine grid over the scan grid's, the ratio, is
// measured after `probe_iterations` fine steps and then every
// `check_iterations`; a ratio that fell by less than the fraction
// `min_decline` since the previous check ends the fine run. Few views need many fine steps: on
// fan30fine seed 102 the ratio falls 0.411 / 0.239 / 0.088 / 0.019 after
// 250 / 1000 / 1500 / 2000 steps (96.75% after 1000, 99.63% after 2000), on
// seed 1 it is flat after 500 (docs/method.md, "Grid refinement").
//
// Automatic (`grid_refinement` "auto", the default of `dxct reconstruct`):
// the fine grid is kept only when it explains the data far better than the
// scan's grid:
//   - a ratio above `probe_ratio` at the probe ends the fine run, not kept
//     (`probe_iterations` 0: no probe);
//   - at the end the fine labels are kept if their ratio is at most
//     `keep_ratio`, else the scan grid's result is returned unchanged.
// Noise and the model's other errors (beam hardening, scatter) stay in the
// residual on any grid, so only an object whose detail the scan grid cannot
// hold drops it far. Measured ratios (probe / end; docs/method.md,
// "Automatic refinement"): phantoms 2x finer than the grid 0.026-0.38 / 0.007-0.017, 4x
// finer 0.24 / 0.22-0.23 (kept, +0.9 to +2.0 points; one seed 0.48 / 0.45,
// not kept); an object made of the grid's voxels at 20 views 0.55-10, at 5e4
// photons 0.66-0.72, 45 views over 90 degrees 0.51-0.67 (all ended at the
// probe); the real gel phantom 0.38-0.45 / 0.37-0.44 (not kept; refined it
// loses 2-7 points).
#pragma once

#include <cmath>
#include <cstdint>
#include <string>

#include <ATen/Tensor.h>

#include "recon/geometry/geometry.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/problem.h"

namespace dxct::recon {

// How to refine (the factor, how much, is the caller's: grid_refinement).
struct GridRefinementOptions {
  int iterations = 3000;  // at most this many steps on the fine grid after the scan-grid run
  double tv_factor = 2.0;  // the fine grid's TV weight over the scan grid's
  // "continue" (steps 1-4 above) or "fresh": the fine grid alone from the
  // method's own start (categorical iterations, the TV weight times
  // tv_factor), no scan-grid run. Fresh can reach a better minimum when the
  // scan grid's run is wrong in whole regions (docs/method.md, "Accuracy in detail") and is
  // much worse with few views (20 views, seeds 1 / 2: 83.33 / 92.54%
  // against 99.77 / 99.79%).
  std::string start = "continue";
  // The checks (above); automatic needs start "continue".
  bool automatic = false;
  int probe_iterations = 250;
  double probe_ratio = 0.5;
  int check_iterations = 250;  // then every this many fine steps (0: no checks)
  double min_decline = 0.05;   // a ratio that fell by less since the last check ends the fine run
  double keep_ratio = 0.3;
  void validate() const;  // throws std::invalid_argument naming the field
};

// What the fine run measured (run_categorical_refined).
struct RefinementTest {
  bool kept = false;               // the fine grid's labels were returned
  double probe_ratio = NAN;        // fine / scan-grid residual after probe_iterations (NaN: not reached)
  double final_ratio = NAN;        // at the fine run's end (NaN: stopped at the probe)
  int fine_iterations = 0;         // fine steps run
  // Why the fine run ended: "iterations" (all of them), "probe", "converged"
  // (a check found the ratio no longer falling), "stable" (no fine label
  // changed for categorical.stable_label_steps steps), "cancelled", "diverged"
  // (the fine run, or the scan grid's before it), "exact" (auto: the scan
  // grid's labels fit the data exactly, no fine step).
  std::string ended = "iterations";
  // After the scan grid's run, kept or not: the fine solver's set-up and
  // steps (the fine projector is built before both runs, by the caller).
  double seconds_on_fine = 0.0;
};

// grid_refinement "auto" (the default of dxct reconstruct and of dxct live's
// final round) tries the factor 2 for a categorical run with `options` on
// `volume`, or stays on the scan's grid (1) where offsets are on (not
// supported on a refined grid), no step is asked for (iterations 0: the
// start alone, which `--iterations 0` shows) or the 2x grid would exceed
// kMaxAutoRefinedVoxels: below it the fine run's memory (Theta and the
// optimizer's state, a few GB at 2^24 voxels and 7 materials) is no
// surprise, an explicit factor may go further. why_not (optional) receives
// the reason for 1, for a log line; empty for 2.
constexpr int64_t kMaxAutoRefinedVoxels = int64_t{1} << 24;
int auto_refinement_factor(const VolumeGeometry& volume, const CategoricalOptions& options,
                           std::string* why_not = nullptr);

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

// Theta on `coarse` from the fine Theta [N_fine, m]: the mean of each block's
// rows ([N_coarse, m], on the simplex where the fine rows are), a voxel's
// confidence on the scan's grid (dxct live's final round).
at::Tensor block_mean_theta(const at::Tensor& fine_theta, const VolumeGeometry& coarse, int factor);

// Steps 1-4 above. `coarse` and `fine` are the same data on the scan's grid
// and on the grid refined by `factor` (their projectors' volumes must say
// so; factor 1 runs step 1 only and ignores `fine`). The result's labels are on the scan's grid; theta, confidence and
// residual are the fine grid's; iterations counts both runs. Offsets are not
// supported (refused). Progress reports both runs as one. With
// options.automatic the result is the scan grid's run (iterations, theta,
// residual, loss history: its own) unless the fine grid is kept; `test`
// (optional) receives what was measured. A scan grid whose labels fit the
// data exactly (residual 0) is kept without a fine step. Cancelled during the
// continued fine run, or diverging there, either mode returns the scan grid's
// result (test->kept false).
CategoricalResult run_categorical_refined(const Problem& coarse, const Problem& fine, int factor,
                                          const CategoricalOptions& categorical,
                                          const GridRefinementOptions& options,
                                          const ProgressCallback& progress = {},
                                          RefinementTest* test = nullptr);

}  // namespace dxct::recon
