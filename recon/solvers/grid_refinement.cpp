#include "recon/solvers/grid_refinement.h"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "recon/geometry/label_grid.h"

namespace dxct::recon {

namespace {

// Slices are refined too in 3D (refined_volume); a 2D image only in-plane.
int slice_factor(const VolumeGeometry& coarse, int factor) { return coarse.nz > 1 ? factor : 1; }

}  // namespace

void GridRefinementOptions::validate() const {
  if (iterations < 0) throw std::invalid_argument("refinement.iterations must be >= 0");
  if (!(tv_factor >= 0) || !std::isfinite(tv_factor)) {
    throw std::invalid_argument("refinement.tv_factor must be finite and >= 0");
  }
  if (start != "continue" && start != "fresh") {
    throw std::invalid_argument("refinement.start '" + start + "' is not one of: continue, fresh");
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

CategoricalResult run_categorical_refined(const Problem& coarse, const Problem& fine, int factor,
                                          const CategoricalOptions& categorical,
                                          const GridRefinementOptions& options,
                                          const ProgressCallback& progress) {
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
    CategoricalResult out = CategoricalSolver(fine, on_fine).run(report(0));
    out.labels = block_labels(out.theta, grid, factor);
    return out;
  }
  CategoricalSolver scan_grid(coarse, categorical);
  CategoricalResult first = scan_grid.run(report(0));
  if (factor == 1 || !first.finite || cancelled) return first;

  CategoricalOptions o = on_fine;
  o.iterations = options.iterations;
  o.init = InitKind::uniform;  // replaced by the scan-grid run's Theta
  if (scan_grid.start() == InitKind::tvr_dart) o.tv_weight *= tvr_dart_start_tv_factor(categorical, grid);
  CategoricalSolver refined(fine, o);
  refined.set_theta(upsample_theta(first.theta, grid, factor));
  CategoricalResult out = refined.run(report(categorical.iterations));
  out.iterations += first.iterations;
  out.loss_history.insert(out.loss_history.begin(), first.loss_history.begin(), first.loss_history.end());
  out.labels = block_labels(out.theta, grid, factor);
  return out;
}

}  // namespace dxct::recon
