#include "apps/dxct/methods.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include "recon/geometry/label_grid.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/continuous_multilabeling_solver.h"
#include "recon/solvers/continuous_rounding_solver.h"
#include "recon/solvers/dart_solver.h"
#include "recon/solvers/entropy_relaxation_solver.h"
#include "recon/solvers/fbp_solver.h"
#include "recon/solvers/grid_refinement.h"
#include "recon/solvers/gumbel_softmax_solver.h"
#include "recon/solvers/sirt_solver.h"
#include "recon/solvers/tvr_dart_solver.h"

namespace dxct::apps {

std::vector<std::string> method_names() {
  return {"categorical",         "sirt",          "dart",           "tvr-dart",    "fbp",
          "continuous-rounding", "entropy-relaxation", "gumbel-softmax", "multilabeling"};
}

std::vector<uint8_t> labels_vector(const at::Tensor& labels) {
  const at::Tensor l = labels.to(at::kByte).contiguous().reshape({-1});
  return std::vector<uint8_t>(l.data_ptr<uint8_t>(), l.data_ptr<uint8_t>() + l.numel());
}

void check_method_name(const std::string& name) {
  std::string list;
  for (const auto& m : method_names()) {
    if (m == name) return;
    list += (list.empty() ? "" : ", ") + m;
  }
  throw std::invalid_argument("unknown method '" + name + "'; use one of: " + list);
}

void set_method_iterations(ReconConfig& config, const std::string& name, int iterations) {
  if (iterations < 0) throw std::invalid_argument("iterations must be >= 0");
  check_method_name(name);
  if (name == "categorical") config.categorical.iterations = iterations;
  if (name == "sirt") config.sirt.iterations = iterations;
  if (name == "dart") config.dart.dart_iterations = iterations;
  if (name == "tvr-dart") config.tvr_dart.iterations = iterations;
  if (name == "continuous-rounding") config.continuous_rounding.iterations = iterations;
  if (name == "entropy-relaxation") config.entropy_relaxation.iterations = iterations;
  if (name == "gumbel-softmax") config.gumbel_softmax.iterations = iterations;
  if (name == "multilabeling") config.multilabeling.iterations = iterations;
}

ReconConfig with_iteration_budget(ReconConfig config, const std::string& name, int budget, bool tvr_dart_start) {
  set_method_iterations(config, name, budget);
  config.categorical.tv_backoffs = 0;
  if (name == "categorical" && tvr_dart_start) {
    const int start = std::max(1, std::min(config.categorical.init_tvr_dart_iterations, budget / 2));
    config.categorical.init_tvr_dart_iterations = start;
    config.categorical.iterations = std::max(1, budget - start);
  }
  return config;
}

nlohmann::json start_json(const recon::StartReport& s) {
  nlohmann::json j = {{"method", recon::to_string(s.kind)}, {"iterations", s.iterations}, {"seconds", s.seconds}};
  if (s.kind == recon::InitKind::tvr_dart) {
    j["evaluations"] = s.evaluations;
    j["evaluation_budget_reached"] = s.budget_reached;
  }
  if (std::isfinite(s.label_objective)) {
    j["label_objective"] = s.label_objective;
    j["kept"] = s.kept;
  }
  return j;
}

void log_start(const recon::StartReport& s) {
  if (s.kind == recon::InitKind::tvr_dart) {
    spdlog::info("start: TVR-DART, {} iterations, {} objective evaluations{}, {:.2f} s", s.iterations,
                 s.evaluations, s.budget_reached ? " (its evaluation budget reached)" : "", s.seconds);
  } else if (s.iterations > 0) {
    spdlog::info("start: SIRT, {} iterations, {:.2f} s", s.iterations, s.seconds);
  }
}

namespace {

// The baselines' results share these fields.
template <class Result>
MethodRun from_result(const Result& r, const char* name) {
  if (!r.finite) {
    throw std::runtime_error(std::string("the ") + name + " solver diverged (NaN/inf); lower its step size");
  }
  MethodRun out;
  out.labels = r.labels;
  out.iterations = r.iterations;
  if (!r.loss_history.empty()) out.details["loss"] = r.loss_history.back();
  return out;
}

MethodRun from_categorical(const recon::CategoricalResult& r) {
  if (!r.finite) {
    throw std::runtime_error("the categorical solver diverged (NaN/inf) after " + std::to_string(r.iterations) +
                             " iterations; lower categorical.learning_rate in the config");
  }
  MethodRun out;
  out.labels = r.labels;
  out.iterations = r.iterations;
  out.details["loss"] = r.loss_history.empty() ? 0.0 : r.loss_history.back();
  out.details["mean_confidence"] = r.mean_confidence;
  out.details["confident_fraction"] = r.confident_fraction;
  out.details["data_scale"] = r.data_scale;
  out.details["start"] = start_json(r.start);
  out.details["labels_stable"] = r.labels_stable;
  log_start(r.start);
  if (r.labels_stable) spdlog::info("stopped after {} steps: the labels had settled", r.iterations);
  if (std::isfinite(r.label_objective)) out.details["label_objective"] = r.label_objective;
  if (r.start.kept) {
    spdlog::info("kept the start's labels: they fit the objective better than the final ones ({:.6g} against {:.6g})",
                 r.start.label_objective, r.label_objective);
  }
  out.details["tv_weight"] = r.tv_weight;
  if (r.tv_backoffs > 0) {
    out.details["tv_backoffs"] = r.tv_backoffs;
    out.details["backoff_kept"] = r.backoff_kept;
    out.details["backoff_objective"] = r.backoff_objective;
    spdlog::info("not converged: ran again from the start with a weaker TV prior {} time(s) "
                 "(categorical.tv_backoffs); {} (J at the run's own TV weight {:.6g}); TV weight of the result {:.4g}",
                 r.tv_backoffs, r.backoff_kept ? "kept its labels" : "kept the earlier labels, which fit J better",
                 r.backoff_objective, r.tv_weight);
  }
  // Converged: the distribution has concentrated (at least 90% of the
  // voxels with max_k theta > 0.99).
  out.details["converged"] = r.confident_fraction >= recon::kConvergedFraction;
  if (r.confident_fraction < recon::kConvergedFraction) {
    spdlog::warn("not converged: only {:.1f}% of voxels have max theta > 0.99 (mean {:.3f}); "
                 "run more iterations, or the data may fit several segmentations equally",
                 100 * r.confident_fraction, r.mean_confidence);
  }
  return out;
}

}  // namespace

std::optional<std::string> close_materials_warning(const std::vector<double>& mu,
                                                   recon::DataNormalization normalization) {
  if (normalization != recon::DataNormalization::range || mu.size() < 2) return std::nullopt;
  std::vector<size_t> order(mu.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return mu[a] < mu[b]; });
  const double range = mu[order.back()] - mu[order.front()];
  for (size_t k = 1; k < order.size(); ++k) {
    const double gap = mu[order[k]] - mu[order[k - 1]];
    if (!(range > 0) || gap >= kCloseMaterialsFraction * range) continue;
    char text[400];
    std::snprintf(text, sizeof text,
                  "materials %zu and %zu (mu %.6g and %.6g /mm) are %.2g%% of the attenuation range apart: with "
                  "categorical.normalization \"range\" the TV prior merges such materials; set it to \"gap\" "
                  "(docs/method.md, \"Nearly equal materials\")",
                  order[k - 1], order[k], mu[order[k - 1]], mu[order[k]], 100 * gap / range);
    return std::string(text);
  }
  return std::nullopt;
}

namespace {

void warn_close_materials(const recon::Problem& problem, const ReconConfig& config) {
  if (auto w = close_materials_warning(problem.mu_per_mm, config.categorical.normalization)) spdlog::warn("{}", *w);
}

}  // namespace

MethodRun run_method(const std::string& name, const recon::Problem& problem, const ReconConfig& config,
                     const recon::ProgressCallback& progress) {
  check_method_name(name);
  MethodRun out;
  if (name == "categorical") {
    warn_close_materials(problem, config);
    recon::CategoricalSolver solver(problem, categorical_options(config));
    out = from_categorical(solver.run(progress));
  } else if (name == "sirt") {
    recon::SirtSolver sirt(problem, config.sirt);
    const auto r = sirt.run(progress);
    out.labels = r.labels;
    out.iterations = r.iterations;
  } else if (name == "dart") {
    const auto r = recon::reconstruct_dart(problem, config.dart, progress);
    out.labels = r.labels;
    out.iterations = r.iterations;
  } else if (name == "tvr-dart") {
    out = tvr_dart_run(recon::reconstruct_tvr_dart(problem, config.tvr_dart, progress));
  } else if (name == "continuous-rounding") {
    out = from_result(recon::reconstruct_continuous_rounding(problem, config.continuous_rounding, progress),
                      "continuous-rounding");
  } else if (name == "entropy-relaxation") {
    out = from_result(recon::reconstruct_entropy_relaxation(problem, config.entropy_relaxation, progress),
                      "entropy-relaxation");
  } else if (name == "gumbel-softmax") {
    out = from_result(recon::reconstruct_gumbel_softmax(problem, config.gumbel_softmax, progress),
                      "gumbel-softmax");
  } else if (name == "multilabeling") {
    out = from_result(recon::reconstruct_continuous_multilabeling(problem, config.multilabeling, progress),
                      "multilabeling");
  } else {
    out.labels = recon::reconstruct_fbp(problem).labels;
    out.iterations = 1;
  }
  return out;
}

MethodRun tvr_dart_run(const recon::TvrDartResult& run) {
  MethodRun out = from_result(run, "TVR-DART");
  out.details["evaluations"] = run.evaluations;
  out.details["evaluation_budget_reached"] = run.budget_reached;
  std::vector<double> levels(run.gray_levels_per_mm.begin(), run.gray_levels_per_mm.end());
  out.details["gray_levels_per_mm"] = levels;
  return out;
}

MethodRun run_categorical_from(const recon::Problem& problem, const ReconConfig& config,
                               const recon::CategoricalStart& start) {
  warn_close_materials(problem, config);
  return from_categorical(recon::CategoricalSolver(problem, categorical_options(config), start).run());
}

MethodRun run_method_refined(const std::string& name, const recon::Problem& problem,
                             const recon::ProjectionGeometry& geometry, const recon::VolumeGeometry& volume,
                             const recon::ProjectorOptions& projector_options, const ReconConfig& config,
                             const recon::ProgressCallback& progress) {
  // "auto": the categorical method tries 2 and keeps it only when it fits
  // the data far better (recon/solvers/grid_refinement.h,
  // auto_refinement_factor); the other methods stay on the scan's grid. An
  // explicit factor may go up to 512^3.
  constexpr int64_t kMaxRefinedVoxels = int64_t{512} * 512 * 512;
  const bool automatic = config.grid_refinement == kAutoGridRefinement;
  int f = config.grid_refinement;
  if (automatic) {
    std::string why_not;
    f = name == "categorical" ? recon::auto_refinement_factor(volume, categorical_options(config), &why_not) : 1;
    if (!why_not.empty()) {
      spdlog::info("grid_refinement auto: staying on the scan's grid ({}{})", why_not,
                   config.categorical.offsets.enabled ? "" : "; --refine 2 runs it anyway");
    }
  }
  if (f == 1) {
    MethodRun run = run_method(name, problem, config, progress);
    run.details["grid_refinement"] = 1;
    return run;
  }
  const recon::VolumeGeometry fine = recon::refined_volume(volume, f);
  if (fine.voxel_count() > kMaxRefinedVoxels) {
    throw std::invalid_argument("grid_refinement " + std::to_string(f) + " makes the " +
                                std::to_string(volume.nz) + " x " + std::to_string(volume.ny) + " x " +
                                std::to_string(volume.nx) + " volume " + std::to_string(fine.voxel_count()) +
                                " voxels (at most 512^3); use a smaller --refine");
  }
  const auto projector = recon::make_projector(geometry, fine, projector_options);
  const recon::Problem refined = recon::on_projector(problem, *projector);
  MethodRun run;
  if (name == "categorical") {
    // Coarse to fine: the scan-grid run, continued on the refined grid.
    recon::GridRefinementOptions options = config.refinement;
    options.automatic = automatic;
    recon::RefinementTest test;
    warn_close_materials(problem, config);
    run = from_categorical(recon::run_categorical_refined(problem, refined, f, categorical_options(config), options,
                                                          progress, &test));
    // What the fine run measured (an explicit factor keeps it unless it was
    // cancelled or diverged).
    run.details["refinement_test"] = refinement_test_json(test);
    run.details["grid_refinement"] = test.kept ? f : 1;
    log_refinement(test, options, f);
    return run;
  } else {
    run = run_method(name, refined, config, progress);
    const std::vector<uint8_t> coarse =
        recon::downsample_labels(labels_vector(run.labels), fine.nz, fine.ny, fine.nx, f);
    run.labels = at::tensor(at::ArrayRef<uint8_t>(coarse), at::kByte).reshape({volume.nz, volume.ny, volume.nx});
  }
  run.details["grid_refinement"] = f;
  return run;
}

nlohmann::json refinement_test_json(const recon::RefinementTest& test) {
  const auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  return {{"kept", test.kept},
          {"probe_ratio", number(test.probe_ratio)},
          {"final_ratio", number(test.final_ratio)},
          {"fine_iterations", test.fine_iterations},
          {"ended", test.ended},
          {"seconds_on_fine", test.seconds_on_fine}};
}

// The ratio: the fine labels' residual over the scan grid's.
void log_refinement(const recon::RefinementTest& test, const recon::GridRefinementOptions& options, int factor) {
  // Cancelled, or the scan grid's own run diverged (no fine step): its result says so.
  if (test.ended == "cancelled" || (test.fine_iterations == 0 && test.ended == "diverged")) return;
  if (test.ended == "diverged") {
    spdlog::warn("the run on the {}x grid diverged after {} fine steps; the scan grid's result is returned",
                 factor, test.fine_iterations);
  } else if (!options.automatic) {
    spdlog::info("refined {}x: {} fine steps ({})", factor, test.fine_iterations, test.ended);
  } else if (test.ended == "exact") {
    spdlog::info("grid_refinement auto: stayed on the scan's grid (its labels fit the data exactly)");
  } else if (test.kept) {
    spdlog::info("grid_refinement auto: kept the {}x grid (residual ratio {:.3g} after {} fine steps, at most {})",
                 factor, test.final_ratio, test.fine_iterations, options.keep_ratio);
  } else if (test.ended == "probe") {
    spdlog::info("grid_refinement auto: stayed on the scan's grid (residual ratio {:.3g} after {} fine steps, "
                 "above the probe's {})", test.probe_ratio, test.fine_iterations, options.probe_ratio);
  } else {
    spdlog::info("grid_refinement auto: stayed on the scan's grid (residual ratio {:.3g} after {} fine steps, "
                 "above {})", test.final_ratio, test.fine_iterations, options.keep_ratio);
  }
}

}  // namespace dxct::apps
