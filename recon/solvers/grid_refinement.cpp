#include "recon/solvers/grid_refinement.h"

#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <ATen/ATen.h>

#include "recon/geometry/label_grid.h"

namespace dxct::recon {

namespace {

// Slices are refined too in 3D (refined_volume); a 2D image only in-plane.
int slice_factor(const VolumeGeometry& coarse, int factor) { return coarse.nz > 1 ? factor : 1; }

// The fine run's result `out` as the whole run's: both runs' iterations and
// losses, the labels back on the scan's grid.
CategoricalResult joined(CategoricalResult out, const CategoricalResult& first, const VolumeGeometry& grid,
                         int factor) {
  out.iterations += first.iterations;
  out.start = first.start;
  out.loss_history.insert(out.loss_history.begin(), first.loss_history.begin(), first.loss_history.end());
  out.labels = block_labels(out.theta, grid, factor);
  return out;
}

// RefinementTest::ended of a run that was cancelled, diverged, or else ended
// for `otherwise`.
std::string ended_as(bool cancelled, bool finite, std::string otherwise) {
  return cancelled ? "cancelled" : !finite ? "diverged" : otherwise;
}

// The fine run of `refined`, which starts from `first`, the scan grid's
// result, with the checks of grid_refinement.h: convergence always, the
// probe and the keep test when options.automatic (which needs the scan
// grid's residual > 0); t0: when the work on the fine grid began.
CategoricalResult run_checked(CategoricalSolver& refined, const CategoricalResult& first, const VolumeGeometry& grid,
                              int factor, const GridRefinementOptions& options, const ProgressCallback& report,
                              int total, const ProgressCallback& progress, std::chrono::steady_clock::time_point t0,
                              RefinementTest* test) {
  RefinementTest measured;
  const double on_grid = first.residual;
  bool stopped = false, cancelled = false;
  // Convergence compares the fine residuals themselves (the ratio's fall is
  // theirs, and a scan grid that fits exactly, residual 0, gives no ratio).
  double previous = NAN;  // the fine residual at the last check (NaN: none yet)
  const auto is_check = [&](int it) {
    if (it == options.probe_iterations) return true;
    return options.check_iterations > 0 && it > options.probe_iterations &&
           (it - options.probe_iterations) % options.check_iterations == 0;
  };
  CategoricalResult out = refined.run([&](int it, int n) {
    cancelled = !report(it, n);
    if (cancelled || it >= n || !is_check(it)) return !cancelled;
    const double residual = refined.label_residual();
    if (it == options.probe_iterations) {
      measured.probe_ratio = residual / on_grid;
      stopped = options.automatic && measured.probe_ratio > options.probe_ratio;
      if (stopped) measured.ended = "probe";
    } else if (residual >= (1.0 - options.min_decline) * previous) {  // 0 after 0: converged too
      measured.ended = "converged";
      return false;
    }
    previous = residual;
    return !stopped;
  });
  measured.fine_iterations = out.iterations;
  if (out.labels_stable) measured.ended = "stable";
  measured.ended = ended_as(cancelled, out.finite, measured.ended);
  if (!stopped && !cancelled && out.finite) {
    measured.final_ratio = out.residual / on_grid;
    measured.kept = !options.automatic || measured.final_ratio <= options.keep_ratio;
  }
  measured.seconds_on_fine = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (test != nullptr) *test = measured;
  // The bar ends where the run does.
  if (!cancelled && progress && out.iterations < options.iterations) progress(total, total);
  if (!measured.kept) return first;
  return joined(std::move(out), first, grid, factor);
}

}  // namespace

void GridRefinementOptions::validate() const {
  if (iterations < 0) throw std::invalid_argument("refinement.iterations must be >= 0");
  if (!(tv_factor >= 0) || !std::isfinite(tv_factor)) {
    throw std::invalid_argument("refinement.tv_factor must be finite and >= 0");
  }
  if (start != "continue" && start != "fresh") {
    throw std::invalid_argument("refinement.start '" + start + "' is not one of: continue, fresh");
  }
  if (probe_iterations < 0) throw std::invalid_argument("refinement.probe_iterations must be >= 0");
  if (check_iterations < 0) throw std::invalid_argument("refinement.check_iterations must be >= 0");
  if (!(min_decline >= 0 && min_decline < 1)) {
    throw std::invalid_argument("refinement.min_decline must be in [0, 1)");
  }
  for (const auto& [name, value] : {std::pair{"probe_ratio", probe_ratio}, std::pair{"keep_ratio", keep_ratio}}) {
    if (!(value > 0) || !std::isfinite(value)) {
      throw std::invalid_argument(std::string("refinement.") + name + " must be finite and > 0");
    }
  }
  if (automatic && start != "continue") {
    throw std::invalid_argument("grid_refinement \"auto\" continues the scan grid's run; set refinement.start "
                                "to \"continue\" or grid_refinement to a factor");
  }
}

at::Tensor upsample_theta(const at::Tensor& theta, const VolumeGeometry& coarse, int factor) {
  if (theta.dim() != 2 || theta.size(0) != coarse.voxel_count()) {
    throw std::invalid_argument("upsample_theta: theta must be [" + std::to_string(coarse.voxel_count()) +
                                ", m]");
  }
  const int64_t m = theta.size(1);
  return theta.reshape({coarse.nz, coarse.ny, coarse.nx, m})
      .repeat_interleave(slice_factor(coarse, factor), 0)
      .repeat_interleave(factor, 1)
      .repeat_interleave(factor, 2)
      .reshape({-1, m})
      .contiguous();
}

at::Tensor block_labels(const at::Tensor& fine_theta, const VolumeGeometry& coarse, int factor) {
  const VolumeGeometry fine = refined_volume(coarse, factor);
  if (fine_theta.dim() != 2 || fine_theta.size(0) != fine.voxel_count()) {
    throw std::invalid_argument("block_labels: theta must have one row per voxel of the refined grid (" +
                                std::to_string(fine.voxel_count()) + ")");
  }
  const at::Tensor argmax = fine_theta.argmax(1).to(at::kByte).contiguous();
  const std::vector<uint8_t> labels(argmax.data_ptr<uint8_t>(), argmax.data_ptr<uint8_t>() + argmax.numel());
  const std::vector<uint8_t> blocks = downsample_labels(labels, fine.nz, fine.ny, fine.nx, factor);
  return at::tensor(at::ArrayRef<uint8_t>(blocks), at::kByte).reshape({coarse.nz, coarse.ny, coarse.nx});
}

at::Tensor block_mean_theta(const at::Tensor& fine_theta, const VolumeGeometry& coarse, int factor) {
  const VolumeGeometry fine = refined_volume(coarse, factor);
  if (fine_theta.dim() != 2 || fine_theta.size(0) != fine.voxel_count()) {
    throw std::invalid_argument("block_mean_theta: theta must have one row per voxel of the refined grid (" +
                                std::to_string(fine.voxel_count()) + ")");
  }
  const int64_t m = fine_theta.size(1);
  const int64_t fz = slice_factor(coarse, factor);
  return fine_theta.reshape({coarse.nz, fz, coarse.ny, factor, coarse.nx, factor, m})
      .mean(std::vector<int64_t>{1, 3, 5})
      .reshape({-1, m})
      .contiguous();
}

int auto_refinement_factor(const VolumeGeometry& volume, const CategoricalOptions& options, std::string* why_not) {
  const char* why = options.offsets.enabled ? "offsets are on"
                    : options.iterations == 0 ? "no steps asked for (iterations 0: the start alone)"
                    : refined_volume(volume, 2).voxel_count() > kMaxAutoRefinedVoxels
                        ? "its 2x grid would exceed 2^24 voxels"
                        : nullptr;
  if (why_not != nullptr) *why_not = why != nullptr ? why : "";
  return why != nullptr ? 1 : 2;
}

CategoricalResult run_categorical_refined(const Problem& coarse, const Problem& fine, int factor,
                                          const CategoricalOptions& categorical,
                                          const GridRefinementOptions& options,
                                          const ProgressCallback& progress, RefinementTest* test) {
  if (test != nullptr) *test = RefinementTest{};
  options.validate();
  if (factor < 1) throw std::invalid_argument("grid_refinement must be >= 1");
  if (categorical.offsets.enabled) {
    throw std::invalid_argument("grid refinement does not support offsets; set grid_refinement to 1 "
                                "or categorical.offsets.enabled to false");
  }
  const VolumeGeometry& grid = coarse.projector->volume();
  const bool fresh = factor > 1 && options.start == "fresh";
  const int total = categorical.iterations + (factor > 1 && !fresh ? options.iterations : 0);
  bool cancelled = false;  // progress returned false: no fine run either
  const auto report = [&](int offset) {
    return [&progress, &cancelled, offset, total](int it, int) {
      cancelled = progress && !progress(offset + it, total);
      return !cancelled;
    };
  };
  if (factor > 1) {
    const VolumeGeometry& fine_grid = fine.projector->volume();
    const VolumeGeometry expected = refined_volume(grid, factor);
    if (fine_grid.nz != expected.nz || fine_grid.ny != expected.ny || fine_grid.nx != expected.nx) {
      throw std::invalid_argument("run_categorical_refined: the fine problem's volume is not the scan grid "
                                  "refined by " + std::to_string(factor));
    }
  }
  // The fine grid's options: rays per voxel counted as on the scan's grid
  // (refined_grid_options), the TV weight times tv_factor.
  CategoricalOptions on_fine = refined_grid_options(categorical, factor, grid);
  on_fine.tv_weight = categorical.tv_weight * options.tv_factor;
  if (fresh) {
    const auto t0 = std::chrono::steady_clock::now();
    CategoricalResult out = CategoricalSolver(fine, on_fine).run(report(0));
    out.labels = block_labels(out.theta, grid, factor);
    if (test != nullptr) {  // the fine grid's run is the only one: its labels are returned
      test->kept = true;
      test->fine_iterations = out.iterations;
      test->ended = ended_as(cancelled, out.finite, out.labels_stable ? "stable" : "iterations");
      test->seconds_on_fine = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    return out;
  }
  CategoricalSolver scan_grid(coarse, categorical);
  CategoricalResult first = scan_grid.run(report(0));
  if (factor == 1 || !first.finite || cancelled) {
    if (test != nullptr) test->ended = ended_as(cancelled, first.finite, "iterations");
    return first;
  }
  const auto fine_start = std::chrono::steady_clock::now();
  if (options.automatic && !(first.residual > 0)) {  // the scan grid fits exactly: nothing to explain
    if (test != nullptr) test->ended = "exact";
    if (progress) progress(total, total);
    return first;
  }

  CategoricalOptions o = on_fine;
  o.iterations = options.iterations;
  o.init = InitKind::uniform;  // replaced by the scan-grid run's Theta
  if (scan_grid.start() == InitKind::tvr_dart) o.tv_weight *= tvr_dart_start_tv_factor(categorical, grid);
  CategoricalSolver refined(fine, o);
  refined.set_theta(upsample_theta(first.theta, grid, factor));
  return run_checked(refined, first, grid, factor, options, report(categorical.iterations), total, progress, fine_start,
                     test);
}

}  // namespace dxct::recon
