#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/outputs.h"
#include "apps/dxct/progress_bar.h"
#include "apps/dxct/recon_config.h"
#include "recon/geometry/label_grid.h"
#include "recon/metrics/metrics.h"
#include "recon/projector/projector.h"
#include "storage/atomic_file.h"
#include "storage/scan_folder.h"

namespace dxct::apps {

namespace {

using Clock = std::chrono::steady_clock;

at::Tensor to_tensor(const std::vector<float>& values) {
  return at::from_blob(const_cast<float*>(values.data()), {static_cast<int64_t>(values.size())},
                       at::kFloat)
      .clone();
}

// The config's detector crop and binning, view by view, as dxct live does.
void apply_window(storage::Scan& scan, const preprocessing::DetectorWindow& window) {
  auto& g = scan.header.geometry;
  const auto size = preprocessing::windowed_size(window, g.rows, g.cols);
  const size_t in = static_cast<size_t>(g.rows * g.cols);
  std::vector<float> tau, weights, view_tau, view_weights, t, w;
  for (int64_t k = 0; k < g.projection_count(); ++k) {
    view_tau.assign(scan.tau.begin() + k * in, scan.tau.begin() + (k + 1) * in);
    view_weights.assign(scan.weights.begin() + k * in, scan.weights.begin() + (k + 1) * in);
    preprocessing::apply_window(window, g.rows, g.cols, view_tau, view_weights, t, w);
    tau.insert(tau.end(), t.begin(), t.end());
    weights.insert(weights.end(), w.begin(), w.end());
    auto& v = g.vectors[static_cast<size_t>(k)];
    v = preprocessing::windowed_vector(window, g.rows, g.cols, v);
  }
  scan.tau = std::move(tau);
  scan.weights = std::move(weights);
  g.rows = size.rows;
  g.cols = size.cols;
}

// The grid preprocessing.bin "auto" is chosen for: the refined one with
// --refine N, the scan's with --refine auto (whose fine grid may not be kept).
int binning_grid_refinement(const ReconConfig& config) {
  return config.grid_refinement == kAutoGridRefinement ? 1 : config.grid_refinement;
}

// preprocessing.bin "auto" against the grid the method runs on.
void resolve_auto_bin(ReconConfig& config, const storage::ScanHeader& h) {
  if (!config.window.is_auto()) return;
  config.window = preprocessing::resolved_window(config.window, h.geometry.type, h.geometry.rows, h.geometry.cols,
                                                 h.geometry.vectors,
                                                 recon::refined_volume(h.volume, binning_grid_refinement(config)));
  if (config.window.bin > 1) {
    spdlog::info("preprocessing.bin auto: views binned {} to 1 per axis, {} rays per binned pixel side "
                 "(preprocessing.subrays; \"bin\": 1 keeps every pixel)",
                 config.window.bin, preprocessing::resolved_subrays(config.window));
  }
}

}  // namespace

void run_reconstruct(const ReconstructCommand& c) {
  ReconConfig config = c.config ? load_recon_config(*c.config) : ReconConfig{};
  if (c.projector) config.projector = *c.projector;
  if (c.grid_refinement) {
    check_grid_refinement(*c.grid_refinement);
    config.grid_refinement = *c.grid_refinement;
  }
  check_refinement(config);
  const recon::ProjectorKind projector_kind = recon::parse_projector_kind(config.projector);
  check_method_name(c.method);
  if (c.iterations) {
    if (*c.iterations < 0) throw std::invalid_argument("--iterations must be >= 0");
    if (c.method != "fbp") set_method_iterations(config, c.method, *c.iterations);
  }

  check_output_folder(c.out);
  {
    std::error_code ec;
    if (std::filesystem::equivalent(c.scan, c.out, ec)) {
      throw std::invalid_argument("--out '" + c.out.string() + "' is the scan folder; give the result a folder "
                                  "of its own (e.g. '" + (c.out / "result").string() +
                                  "'), where it cannot replace the scan's files (a phantom's labels.tif)");
    }
  }
  storage::Scan scan = storage::read_scan_folder(c.scan, config.ray_weights);
  resolve_auto_bin(config, scan.header);
  if (!config.window.is_identity()) apply_window(scan, config.window);
  scan.header.geometry.subrays = preprocessing::resolved_subrays(config.window);
  const auto& h = scan.header;
  if (scan.invalid.total() > 0) {
    spdlog::warn("{} of {} detector pixels are invalid and left out of the loss ({} NaN/inf, {} "
                 "zero or negative counts, {} saturated)",
                 scan.invalid.total(), scan.tau.size(), scan.invalid.non_finite,
                 scan.invalid.non_positive, scan.invalid.saturated);
  }
  recon::ProjectorOptions po;
  po.kind = projector_kind;
  const auto t_setup = Clock::now();
  const auto projector = recon::make_projector(h.geometry, h.volume, po);
  recon::Problem problem;
  problem.projector = projector.get();
  problem.tau = to_tensor(scan.tau);
  problem.weights = to_tensor(scan.weights);
  for (const auto& m : h.materials) problem.mu_per_mm.push_back(m.mu_per_mm);
  problem = recon::prepared(problem);
  spdlog::info("{}: {} {} projections of {} x {}, volume {} x {} x {}, {} materials, projector {}",
               c.scan.string(), h.geometry.projection_count(), recon::to_string(h.geometry.type),
               h.geometry.rows, h.geometry.cols, h.volume.nz, h.volume.ny, h.volume.nx,
               h.materials.size(), projector->name());

  nlohmann::json summary;
  summary["method"] = c.method;
  summary["projector"] = projector->name();
  summary["projections"] = h.geometry.projection_count();
  summary["invalid_pixels"] = scan.invalid.total();
  summary["detector_bin"] = config.window.bin;
  summary["subrays"] = h.geometry.subrays;
  summary["ray_weights"] = preprocessing::to_string(config.ray_weights);
  at::Tensor labels;
  int iterations = 0;
  const auto t0 = Clock::now();
  {
    ProgressBar bar(c.method, c.progress);
    const MethodRun run = run_method_refined(c.method, problem, h.geometry, h.volume, po, config,
                                             [&](int done, int total) {
      bar.update(done, total);
      return true;
    });
    labels = run.labels;
    iterations = run.iterations;
    summary.update(run.details);
    if (c.method == "categorical") summary["config"] = to_json(config);
    if (c.method == "sirt") summary["config"] = {{"sirt", {{"iterations", config.sirt.iterations}}}};
    if (c.method == "dart") summary["config"] = to_json(config)["dart"];
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  summary["iterations"] = iterations;
  summary["seconds"] = seconds;
  summary["setup_seconds"] = std::chrono::duration<double>(t0 - t_setup).count();
  // Per returned iteration: a fine grid that "auto" did not keep and the
  // categorical method's start are timed apart (refinement_test.seconds_on_fine,
  // start.seconds).
  double fine_seconds_not_kept = 0.0;
  if (summary.contains("refinement_test") && !summary["refinement_test"]["kept"].get<bool>()) {
    fine_seconds_not_kept = summary["refinement_test"]["seconds_on_fine"].get<double>();
  }
  const double start_seconds = summary.contains("start") ? summary["start"]["seconds"].get<double>() : 0.0;
  summary["seconds_per_iteration"] =
      iterations > 0 ? std::max(seconds - fine_seconds_not_kept - start_seconds, 0.0) / iterations : 0.0;
  const double residual = recon::labels_residual(problem, labels);
  if (!std::isfinite(residual)) {
    throw std::runtime_error("the " + c.method + " result's residual is not finite; nothing was written. "
                             "Check the scan's values and the scene's scale (mu_per_mm in 1/mm, voxel_mm in mm)");
  }
  const double data_norm = (problem.weights * problem.tau * problem.tau).sum().item<double>();
  summary["residual"] = residual;
  summary["relative_residual"] = data_norm > 0 ? std::sqrt(residual / data_norm) : 0.0;

  const std::vector<uint8_t> out_labels = labels_vector(labels);
  if (!scan.truth.empty()) {
    const auto s = recon::score_segmentation(out_labels, scan.truth, static_cast<int>(h.materials.size()));
    summary["accuracy"] = s.accuracy;
    summary["mean_iou"] = s.mean_iou;
    summary["rnmp"] = s.rnmp;
    spdlog::info("accuracy {:.2f}%, mean IoU {:.4f}, rNMP {:.4f}", 100 * s.accuracy, s.mean_iou, s.rnmp);
  }
  ResultFolder result(c.out);
  write_labels_tiff(result.staging() / "labels.tif", out_labels, h.volume);
  summary["images"] =
      write_label_previews(result.staging(), out_labels, h.volume, static_cast<int>(h.materials.size()));
  storage::write_text_atomic(result.staging() / "summary.json", summary.dump(2) + "\n");
  result.commit();
  const std::string not_kept =
      fine_seconds_not_kept > 0 ? fmt::format(" ({:.2f} s of them on a finer grid, not kept)", fine_seconds_not_kept)
                                : "";
  spdlog::info("{} finished: {} iterations in {:.2f} s{}; wrote {}", c.method, iterations, seconds, not_kept,
               (c.out / "labels.tif").string());
}

}  // namespace dxct::apps
