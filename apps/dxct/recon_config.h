// Reconstruction settings from a JSON config file (--config F). Every key is
// optional; unknown keys are refused with the list of allowed ones. The
// built-in defaults equal configs/default.json.
//
// {
//   "projector": "auto" | "ray" | "matrix" | "cuda",
//   "grid_refinement": "auto" | 1 | 2 | 3 | 4   (reconstruct on a finer grid,
//                                        methods.h run_method_refined: dxct
//                                        reconstruct and the HTC2022 scene; live,
//                                        bench and tune refuse a factor but 1,
//                                        the HTC2022 scene "auto" (its default: 1);
//                                        "auto": the categorical method tries 2
//                                        and keeps it only when it fits the
//                                        data far better, other methods 1;
//                                        the default; live's rounds and bench
//                                        and tune take it as 1, live's final
//                                        round as reconstruct does)
//   "refinement": { "iterations", "tv_factor", "start", "probe_iterations",
//                   "probe_ratio", "check_iterations", "min_decline", "keep_ratio" }
//                  (how the categorical method refines: recon/solvers/grid_refinement.h)
//   "categorical": { "iterations", "learning_rate", "tv_weight",
//                    "tv_epsilon", "surrogate", "gradient", "simplex", "optimizer",
//                    "momentum", "init", "init_sirt_iterations", "init_tvr_dart_iterations",
//                    "init_tvr_dart_tv_factor", "init_tvr_dart_tv_factor_3d",
//                    "tv_reference_rays_per_voxel", "seed", "stable_label_steps",
//                    "keep_better_start", "tv_backoffs", "tv_backoff_factor",
//                    "normalization",
//                    "offsets": { "enabled", "weight", "sigma_per_mm",
//                                 "sigma_fraction", "learning_rate" } },
//                   (offsets: per-voxel attenuation offsets, docs/offsets.md)
//   "sirt": { "iterations" },
//   "dart": { "sirt_start_iterations", "dart_iterations", "sirt_iterations",
//             "free_probability", "smoothing", "seed" },
//   "tvr_dart": { "sharpness", "tv_weight", "huber_epsilon", "iterations",
//                 "sirt_start_iterations", "estimate_gray_levels", "evaluations_per_iteration" },
//                 (also the categorical TVR-DART start's, but for its iterations)
//   "continuous_rounding" | "entropy_relaxation" | "gumbel_softmax" |
//   "multilabeling": { "iterations", "tv_weight" },
//   "live": { "round_iterations", "final_iterations", "round_seconds" },  (dxct live)
//   "preprocessing": { "crop": [row0, col0, rows, cols], "bin", "subrays",
//                      "weights": "uniform" | "transmission" }
//                   (detector window, preprocessing/detector_window.h;
//                    rows/cols 0: to the edge; 2D: row0 0, rows 0;
//                    weights: preprocessing/flat_field.h)
// }
#pragma once

#include <filesystem>
#include <string>

#include <nlohmann/json_fwd.hpp>

#include "preprocessing/detector_window.h"
#include "preprocessing/flat_field.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/continuous_multilabeling_solver.h"
#include "recon/solvers/continuous_rounding_solver.h"
#include "recon/solvers/dart_solver.h"
#include "recon/solvers/grid_refinement.h"
#include "recon/solvers/entropy_relaxation_solver.h"
#include "recon/solvers/gumbel_softmax_solver.h"
#include "recon/solvers/tvr_dart_solver.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::apps {

// dxct live: solver steps per refinement round while the scan runs, and of
// the final round after its end (both warm-started from the last round);
// a round that has run round_seconds while new views wait ends early (0: never);
// final_offline_run: the final round also runs as dxct reconstruct would and
// keeps the better fit (pipeline::RefinerOptions).
struct LiveConfig {
  int round_iterations = 100;
  int final_iterations = 400;
  double round_seconds = 0.4;
  bool final_offline_run = true;
};

// The command line's categorical defaults: the solver's, with the automatic
// start (TVR-DART in 2D, SIRT in 3D).
inline recon::CategoricalOptions default_categorical() {
  recon::CategoricalOptions o;
  o.init = recon::InitKind::automatic;
  return o;
}

inline constexpr int kMaxGridRefinement = 4;
// grid_refinement "auto" (recon/solvers/grid_refinement.h, automatic).
inline constexpr int kAutoGridRefinement = 0;

struct ReconConfig {
  std::string projector = "auto";
  // 1..kMaxGridRefinement or kAutoGridRefinement (the default: dxct
  // reconstruct's categorical method and dxct live's final round try 2;
  // elsewhere the scan's grid).
  int grid_refinement = kAutoGridRefinement;
  recon::GridRefinementOptions refinement;
  recon::CategoricalOptions categorical = default_categorical();
  recon::SirtOptions sirt;
  recon::DartOptions dart;
  LiveConfig live;
  // bin "auto" by default: a detector finer than the grid is binned to it
  // (docs/live.md, "Config"); 1 where the pixels are as wide.
  preprocessing::DetectorWindow window = preprocessing::auto_binned_window();
  // preprocessing.weights: each valid ray's weight in the data term
  // (preprocessing/flat_field.h), applied before the window.
  preprocessing::RayWeights ray_weights = preprocessing::RayWeights::uniform;
  recon::TvrDartOptions tvr_dart;
  // The design-space baselines of the paper's Fig. 4 (iterations and
  // tv_weight configurable; the rest as their headers say).
  recon::ContinuousRoundingOptions continuous_rounding;
  recon::EntropyRelaxationOptions entropy_relaxation;
  recon::GumbelSoftmaxOptions gumbel_softmax;
  recon::ContinuousMultilabelingOptions multilabeling;
};

ReconConfig parse_recon_config(const nlohmann::json& json);
// The categorical options a run uses: config.categorical with the TVR-DART
// start's settings from config.tvr_dart (its iterations stay
// init_tvr_dart_iterations), so that the start is the configured baseline.
recon::CategoricalOptions categorical_options(const ReconConfig& config);
// Throws std::invalid_argument unless 1 <= factor <= kMaxGridRefinement or
// factor is kAutoGridRefinement.
void check_grid_refinement(int factor);
// config.refinement's validate(), with "auto" (which refuses
// refinement.start "fresh": auto continues the scan grid's run).
void check_refinement(const ReconConfig& config);
// For the commands that run on the scan's grid only (live, bench, tune):
// throws std::invalid_argument naming `command` when the config asks for a
// refined grid, rather than ignoring it; "auto" (the default) means the
// scan's grid there, but for dxct live's final round, which refines as dxct
// reconstruct does (pipeline/live_refiner.h).
void require_scan_grid(const ReconConfig& config, const std::string& command);
// Throws std::invalid_argument when the config crops, bins or sub-samples
// the detector (preprocessing.crop / bin / subrays other than the
// defaults), for a command that would not apply them; `why` says so ("dxct
// bench simulates its scans on the reconstruction grid").
void require_no_detector_window(const ReconConfig& config, const std::string& why);
ReconConfig load_recon_config(const std::filesystem::path& path);
nlohmann::json to_json(const ReconConfig& config);

}  // namespace dxct::apps
