// Where a categorical run misses, whose fault is it: the optimizer's or the
// objective's? On one bench scene (apps/dxct/bench_scenes.h) this runs the
// categorical method with a config and prints, for the labels of the truth,
// of the run's start, of the run, and of a run warm-started from the truth,
// the accuracy and the objective the method minimizes,
//   J(l) = data + tv = s sum_r w_r (A mu(l) - tau)_r^2 + tv_weight TV(onehot(l)),
// at the run's own TV weight (CategoricalSolver::label_objective). A run
// whose J is above the truth's stopped in a local minimum; a run whose J is
// below it found what the objective asks for, and that is not the truth.
// Prints CSV: labels,accuracy,mean_iou,J,data,tv.
// Usage: dxct_objective_probe --scenario limited90 --views 45 [--seed 101]
//                             [--size 256] [--config configs/tuned_256.json]
#include <cstdio>
#include <exception>
#include <string>

#include <ATen/ATen.h>
#include <CLI/CLI.hpp>

#include "apps/dxct/bench_scenes.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/recon_config.h"
#include "recon/metrics/metrics.h"
#include "recon/solvers/categorical_solver.h"

using namespace dxct;

namespace {

at::Tensor one_hot(const at::Tensor& labels, int materials) {
  return at::one_hot(labels.reshape({-1}).to(at::kLong), materials).to(at::kFloat);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"J of the truth against a categorical run's on one bench scene"};
  apps::BenchScene scene;
  scene.size = 256;
  std::string config_path;
  app.add_option("--scenario", scene.scenario, "full360, limited120, limited90, poisson")->required();
  app.add_option("--views", scene.n_proj, "projection count")->required();
  app.add_option("--seed", scene.seed, "phantom seed (default 101, the bench's)");
  app.add_option("--size", scene.size, "2D grid size (default 256)");
  app.add_option("--config", config_path, "JSON config (default: the built-in defaults)");
  CLI11_PARSE(app, argc, argv);
  try {
    const apps::ReconConfig config = config_path.empty() ? apps::ReconConfig{} : apps::load_recon_config(config_path);
    scene.ray_weights = config.ray_weights;
    scene.materials = apps::bench_materials(2);
    const apps::BuiltScene built = apps::build_bench_scene(scene);
    const recon::CategoricalOptions options = apps::categorical_options(config);

    const recon::CategoricalStart start = recon::make_categorical_start(built.problem, options);
    recon::CategoricalSolver solver(built.problem, options, start);
    const recon::CategoricalResult run = solver.run();
    // The data term alone: the same scale, no TV (a uniform start costs nothing).
    recon::CategoricalOptions data_only = options;
    data_only.tv_weight = 0.0;
    data_only.init = recon::InitKind::uniform;
    data_only.tv_backoffs = 0;
    const recon::CategoricalSolver data_term(built.problem, data_only);
    // From the truth, at the run's own TV weight (a warm start takes no
    // start factor, so it is given here; run.tv_weight is a back-off's).
    recon::CategoricalOptions warm = options;
    if (start.report.kind == recon::InitKind::tvr_dart) {
      warm.tv_weight *= recon::tvr_dart_start_tv_factor(options, built.projector->volume());
    }
    warm.tv_backoffs = 0;
    warm.init = recon::InitKind::uniform;
    recon::CategoricalSolver from_truth_solver(built.problem, warm);
    const at::Tensor truth = one_hot(at::tensor(std::vector<int64_t>(built.truth.begin(), built.truth.end())),
                                     scene.materials);
    from_truth_solver.set_theta(truth);
    const recon::CategoricalResult from_truth = from_truth_solver.run();

    std::printf("labels,accuracy,mean_iou,J,data,tv\n");
    auto row = [&](const char* name, const at::Tensor& theta) {
      const recon::SegmentationScores scores =
          recon::score_segmentation(apps::labels_vector(theta.argmax(1).to(at::kByte)), built.truth, scene.materials);
      const double j = solver.label_objective(theta), data = data_term.label_objective(theta);
      std::printf("%s,%.6f,%.6f,%.4f,%.4f,%.4f\n", name, scores.accuracy, scores.mean_iou, j, data, j - data);
    };
    row("truth", truth);
    row(recon::to_string(start.report.kind).c_str(), start.theta);
    row("categorical", run.theta);
    row("from-truth", from_truth.theta);
    std::fprintf(stderr, "categorical: %d steps, %d TV back-offs, start kept %d, TV weight %.6g\n", run.iterations,
                 run.tv_backoffs, run.start.kept ? 1 : 0, run.tv_weight);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dxct_objective_probe: %s\n", e.what());
    return 2;
  }
  return 0;
}
