// The reconstruction methods by name, on one Problem, with the settings of a
// ReconConfig: what `dxct reconstruct --method` and `dxct bench` run.
//   categorical  the paper's method (recon/solvers/categorical_solver.h)
//   sirt         SIRT, then thresholding at the midpoints between the mu
//   dart         DART (recon/solvers/dart_solver.h)
//   tvr-dart     TVR-DART (recon/solvers/tvr_dart_solver.h)
//   fbp          filtered back projection (FDK-style for fan/cone), thresholded
//   continuous-rounding, entropy-relaxation, gumbel-softmax, multilabeling:
//                the design-space baselines of the paper's Fig. 4 (b)-(e)
// Throws std::invalid_argument for an unknown name (listing the known ones)
// and std::runtime_error when a solver diverged.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <ATen/Tensor.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/recon_config.h"
#include "recon/solvers/problem.h"

namespace dxct::apps {

struct MethodRun {
  at::Tensor labels;  // [nz, ny, nx] uint8
  int iterations = 0;
  nlohmann::json details = nlohmann::json::object();  // method-specific numbers for summary.json
  // Seconds of work this run took over from another run instead of doing
  // it (dxct bench: the TVR-DART run that is both its tvr-dart row and the
  // categorical start), to be counted in its time.
  double reused_seconds = 0.0;
};

std::vector<std::string> method_names();

// summary.json's "start" of a categorical run: the start taken and its cost
// (method, iterations, seconds; TVR-DART's evaluations and whether its
// evaluation budget stopped it).
nlohmann::json start_json(const recon::StartReport& start);
// One log line for a start that ran (SIRT or TVR-DART), nothing for the others.
void log_start(const recon::StartReport& start);

// uint8 labels (any shape) as a flat vector, for scoring and writing.
std::vector<uint8_t> labels_vector(const at::Tensor& labels);
void check_method_name(const std::string& name);

// problem must be recon::prepared.
MethodRun run_method(const std::string& name, const recon::Problem& problem, const ReconConfig& config,
                     const recon::ProgressCallback& progress = {});

// run_method("tvr-dart", ...)'s result for a TVR-DART run already made.
MethodRun tvr_dart_run(const recon::TvrDartResult& run);

// run_method("categorical", ...) from a start that
// recon::make_categorical_start made with categorical_options(config).
MethodRun run_categorical_from(const recon::Problem& problem, const ReconConfig& config,
                               const recon::CategoricalStart& start);

// run_method on a grid refined by config.grid_refinement (f): the volume's
// voxels split into f x f (x f in 3D) voxels (recon/geometry/label_grid.h)
// and a projector for that grid, the same data. For data from a world finer
// than the grid (every real object): a coarse voxel that two materials share
// fits no single material, and the fit on the coarse grid moves boundaries
// to explain it, while on the finer grid the boundary can run through the
// voxel (docs/method.md, "Accuracy in detail"). The categorical method runs coarse to fine
// (recon/solvers/grid_refinement.h, config.refinement); the other methods run
// on the fine grid alone and their labels come back by block majority. f = 1
// is run_method. "auto" (kAutoGridRefinement): the categorical method tries
// f = 2 with the automatic test, everything else runs on the scan's grid;
// details gains "refinement_test". details gains "grid_refinement" (the
// factor whose labels were returned). problem: recon::prepared, its
// projector on volume.
MethodRun run_method_refined(const std::string& name, const recon::Problem& problem,
                             const recon::ProjectionGeometry& geometry, const recon::VolumeGeometry& volume,
                             const recon::ProjectorOptions& projector_options, const ReconConfig& config,
                             const recon::ProgressCallback& progress = {});

// What a categorical fine run measured, as summary.json's "refinement_test"
// (NaN ratios as null), and the log line that says what was decided (none
// for a cancelled run or a scan-grid run that diverged: their result says
// so). dxct reconstruct and dxct live's final round.
nlohmann::json refinement_test_json(const recon::RefinementTest& test);
void log_refinement(const recon::RefinementTest& test, const recon::GridRefinementOptions& options, int factor);

// The warning for a categorical run whose data normalization makes its TV
// prior merge two materials: with "range" the cost of a voxel changing
// between two materials is (gap / range)^2 of a change across the whole
// range, so materials closer than kCloseMaterialsFraction of the range are
// nearly free to merge under the TV term (0.0200 and 0.0202 /mm beside air:
// none of the 0.0200 insert found, against all of it with "gap";
// tests/recon/test_numerical_stability.cpp). Nothing for "gap", or
// materials farther apart. mu in label order (any order of values).
constexpr double kCloseMaterialsFraction = 0.05;
std::optional<std::string> close_materials_warning(const std::vector<double>& mu_per_mm,
                                                   recon::DataNormalization normalization);

// Sets the iteration count of `name` in config (categorical iterations, SIRT
// iterations, DART iterations).
void set_method_iterations(ReconConfig& config, const std::string& name, int iterations);

// config with a budget of `budget` iterations in all for `name` (Fig. 11's
// budgets): set_method_iterations, except that a categorical run from a
// TVR-DART start (init tvr-dart, or auto on limited-angle data, which takes
// it; the caller says which with tvr_dart_start) gives half the budget to
// the start, at most its configured count, and the rest to its steps, so
// that a small budget is a short run, start included. The categorical
// tv_backoffs are off: a run stopped by its budget is mixed by design, and a
// run again would take steps past the budget.
ReconConfig with_iteration_budget(ReconConfig config, const std::string& name, int budget, bool tvr_dart_start);

}  // namespace dxct::apps
