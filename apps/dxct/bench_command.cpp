// dxct bench: the paper's comparisons at CPU scale (docs/bench.md).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include "apps/dxct/bench_scenes.h"
#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/option_checks.h"
#include "apps/dxct/plots.h"
#include "apps/dxct/recon_config.h"
#include "recon/metrics/metrics.h"
#include "recon/solvers/categorical_solver.h"
#include "storage/atomic_file.h"

namespace dxct::apps {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// The sizes of one run of the bench (--quick or full).
struct BenchPlan {
  int64_t size_2d = 256;
  int64_t size_3d = 48;
  double feature_scale_3d = kBenchFeatureScale3d;
  std::vector<int> views_2d{10, 20, 30, 45, 60, 90};
  std::vector<int> views_3d{12, 24, 48};
  int fig11_views = 45;
  std::map<std::string, std::vector<int>> fig11_budgets{
      {"categorical", {100, 300, 1000, 2000, 3000}}, {"sirt", {20, 50, 200, 1000}}, {"dart", {5, 10, 25, 50}},
      {"tvr-dart", {30, 100, 300, 1000}}};
  int64_t size_fig4 = 128;
  std::vector<int> views_fig4{10, 15, 25, 40, 60};
  int64_t size_fig5 = 128;
  int fig5_views = 32;
  int fig5_iterations = 1000;
  int fig5_every = 20;
};

BenchPlan quick_or_full(bool quick) {
  BenchPlan p;
  if (!quick) return p;
  p.size_2d = 96;
  p.size_3d = 24;
  p.feature_scale_3d = kQuickBenchFeatureScale3d;
  p.views_2d = {15, 45};
  p.views_3d = {12, 24};
  p.fig11_views = 30;
  p.fig11_budgets = {{"categorical", {100, 300, 500, 2000, 3000}}, {"sirt", {20, 200, 1000}}, {"dart", {5, 20, 50}},
                     {"tvr-dart", {30, 300, 1000}}};
  p.size_fig4 = 64;
  p.views_fig4 = {10, 25};
  p.size_fig5 = 64;
  p.fig5_iterations = 300;
  p.fig5_every = 20;
  return p;
}

BenchPlan plan_for(const BenchCommand& c) {
  auto too_small = [](const std::string& flag) {
    return flag + " must be >= " + std::to_string(acquisition::kMinPhantomSize) + " (the phantoms' smallest grid)";
  };
  BenchPlan p = quick_or_full(c.quick);
  if (c.size_2d) {
    if (*c.size_2d < acquisition::kMinPhantomSize) throw std::invalid_argument(too_small("--size"));
    p.size_2d = p.size_fig4 = p.size_fig5 = *c.size_2d;
  }
  if (c.size_3d) {
    if (*c.size_3d < acquisition::kMinPhantomSize) throw std::invalid_argument(too_small("--size-3d"));
    p.size_3d = *c.size_3d;
  }
  for (int v : c.views_2d) {
    if (v < 1) throw std::invalid_argument("--views must be >= 1");
  }
  for (int v : c.views_3d) {
    if (v < 1) throw std::invalid_argument("--views-3d must be >= 1");
  }
  if (!c.views_2d.empty()) {
    p.views_2d = p.views_fig4 = c.views_2d;
    p.fig11_views = p.fig5_views = c.views_2d.back();
  }
  if (!c.views_3d.empty()) p.views_3d = c.views_3d;
  if (c.fig5_iterations) {
    if (*c.fig5_iterations < 1) throw std::invalid_argument("--fig5-iterations must be >= 1");
    p.fig5_iterations = *c.fig5_iterations;
    p.fig5_every = std::max(1, p.fig5_iterations / 50);
  }
  return p;
}

struct Row {
  std::string figure, scenario, method;
  int n_proj = 0;
  double accuracy = 0, mean_iou = 0, seconds = 0;
  int iterations = 0, dims = 2;  // iterations: the steps the run took
  int64_t size = 0;
  uint64_t seed = 0;
  // The iteration budget the run was given: Fig. 11's (a categorical run may
  // stop before it, categorical.stable_label_steps); 0: the config's.
  int budget = 0;
};

void write_markdown(const fs::path& path, const std::vector<Row>& runs, const std::string& command_line);

// results.csv and results.md, rewritten (atomically) when the run starts
// and after every run, so that an interrupted bench keeps what it measured
// and the two files always describe the same runs (this bench's, never an
// earlier one's in the same folder).
class ResultsTable {
 public:
  ResultsTable(fs::path out, std::string command_line)
      : out_(std::move(out)), command_line_(std::move(command_line)) {
    write();
  }
  void add(Row row) {
    rows_.push_back(std::move(row));
    write();
  }
  const std::vector<Row>& rows() const { return rows_; }

 private:
  void write() const {
    std::ostringstream csv;
    csv << "scenario,method,n_proj,accuracy,mean_iou,seconds,iterations,figure,dims,size,seed,budget\n";
    for (const auto& r : rows_) {
      csv << r.scenario << ',' << r.method << ',' << r.n_proj << ',' << r.accuracy << ',' << r.mean_iou << ','
          << r.seconds << ',' << r.iterations << ',' << r.figure << ',' << r.dims << ',' << r.size << ','
          << r.seed << ',';
      if (r.budget > 0) csv << r.budget;
      csv << '\n';
    }
    storage::write_text_atomic(out_ / "results.csv", csv.str());
    write_markdown(out_ / "results.md", rows_, command_line_);
  }

  fs::path out_;
  std::string command_line_;
  std::vector<Row> rows_;
};

using Runner = std::function<MethodRun(const recon::Problem&)>;

Row run_one(const std::string& figure, const BenchScene& scene, const BuiltScene& built,
            const std::string& method, const Runner& runner, int budget = 0) {
  const auto t0 = Clock::now();
  const MethodRun run = runner(built.problem);
  Row row;
  row.seconds = std::chrono::duration<double>(Clock::now() - t0).count() + run.reused_seconds;
  const auto score = recon::score_segmentation(labels_vector(run.labels), built.truth, scene.materials);
  row.figure = figure;
  row.scenario = scenario_label(scene.scenario, scene.dims);
  row.method = method;
  row.n_proj = scene.n_proj;
  row.accuracy = score.accuracy;
  row.mean_iou = score.mean_iou;
  row.iterations = run.iterations;
  row.dims = scene.dims;
  row.size = scene.size;
  row.seed = scene.seed;
  row.budget = budget;
  spdlog::info("{} {} {} views: {} accuracy {:.2f}%, mean IoU {:.4f}, {:.2f} s", figure, row.scenario,
               row.n_proj, method, 100 * row.accuracy, row.mean_iou, row.seconds);
  return row;
}

Runner named(const std::string& method, const ReconConfig& config) {
  return [method, config](const recon::Problem& p) { return run_method(method, p, config); };
}

// The rows averaged over phantom seeds: one row per figure, scenario,
// method, projection count and iteration budget (not the steps taken, which
// differ where a run stops early), in first-seen order, with
// the mean accuracy, mean IoU and seconds (seed: the first one's).
std::vector<Row> seed_means(const std::vector<Row>& rows) {
  std::vector<Row> out;
  std::vector<int> counts;
  for (const auto& r : rows) {
    auto same = [&](const Row& o) {
      return o.figure == r.figure && o.scenario == r.scenario && o.method == r.method && o.n_proj == r.n_proj &&
             o.budget == r.budget;
    };
    const auto it = std::find_if(out.begin(), out.end(), same);
    if (it == out.end()) {
      out.push_back(r);
      counts.push_back(1);
      continue;
    }
    const size_t k = static_cast<size_t>(it - out.begin());
    it->accuracy += r.accuracy;
    it->mean_iou += r.mean_iou;
    it->seconds += r.seconds;
    ++counts[k];
  }
  for (size_t k = 0; k < out.size(); ++k) {
    out[k].accuracy /= counts[k];
    out[k].mean_iou /= counts[k];
    out[k].seconds /= counts[k];
  }
  return out;
}

std::string seeds_note(const std::vector<uint64_t>& seeds) {
  if (seeds.size() < 2) return "";
  return " (mean of " + std::to_string(seeds.size()) + " phantoms)";
}

// Plots of one figure: accuracy (or IoU) against x per method, per scenario.
void plot_rows(const fs::path& path, const std::vector<Row>& rows, const std::string& figure,
               const std::string& scenario, bool x_is_seconds, bool iou, const std::string& title) {
  std::map<std::string, PlotSeries> by_method;
  std::vector<std::string> order;
  for (const auto& r : rows) {
    if (r.figure != figure || r.scenario != scenario) continue;
    if (!by_method.count(r.method)) order.push_back(r.method);
    auto& s = by_method[r.method];
    s.name = r.method;
    s.x.push_back(x_is_seconds ? std::max(r.seconds, 1e-3) : r.n_proj);
    s.y.push_back(100 * (iou ? r.mean_iou : r.accuracy));
  }
  if (order.empty()) return;
  std::vector<PlotSeries> series;
  for (const auto& m : order) series.push_back(by_method[m]);
  PlotOptions o;
  o.title = title;
  o.x_label = x_is_seconds ? "seconds" : "projections";
  o.y_label = iou ? "mean IoU (%)" : "accuracy (%)";
  o.log_x = x_is_seconds;
  write_line_plot(path, series, o);
}

// The Fig. 7 / Fig. 11 scenes: 2D with 6 materials, 3D with 7 and coarser
// features (small grids).
BenchScene fig7_scene(const BenchPlan& plan, const ReconConfig& config, const std::string& scenario, int dims,
                      int views, uint64_t seed) {
  BenchScene s;
  s.ray_weights = config.ray_weights;
  s.projector = config.projector;
  s.scenario = scenario;
  s.dims = dims;
  s.size = dims == 2 ? plan.size_2d : plan.size_3d;
  s.materials = bench_materials(dims);
  s.feature_scale = dims == 2 ? 1.0 : plan.feature_scale_3d;
  s.n_proj = views;
  s.seed = seed;
  return s;
}

// Where the categorical method starts from TVR-DART with the tvr-dart
// row's own settings (the config's tvr_dart section and as many
// iterations), that row's run is the start: one TVR-DART run per scene,
// made by whichever of the two rows comes first, its time counted in both.
class SharedTvrDart {
 public:
  SharedTvrDart(const ReconConfig& config, const recon::Problem& problem, const std::vector<std::string>& methods)
      : config_(config) {
    auto has = [&](const char* m) { return std::find(methods.begin(), methods.end(), m) != methods.end(); };
    const recon::CategoricalOptions o = categorical_options(config);
    active_ = has("categorical") && has("tvr-dart") &&
              recon::resolved_start(problem, o) == recon::InitKind::tvr_dart &&
              o.init_tvr_dart_iterations == config.tvr_dart.iterations;
  }
  // The runner of `method` for this scene: the plain one, or one that
  // makes or takes the shared run.
  Runner runner(const std::string& method) {
    if (!active_ || (method != "categorical" && method != "tvr-dart")) return named(method, config_);
    return [this, method](const recon::Problem& p) {
      const double reused = run_ ? seconds_ : 0.0;
      if (!run_) {
        const auto t0 = Clock::now();
        run_ = recon::reconstruct_tvr_dart(p, config_.tvr_dart);
        seconds_ = std::chrono::duration<double>(Clock::now() - t0).count();
      }
      MethodRun out =
          method == "tvr-dart"
              ? tvr_dart_run(*run_)
              : run_categorical_from(p, config_, recon::categorical_start_from_tvr_dart(p, *run_, seconds_));
      out.reused_seconds = reused;
      return out;
    };
  }

 private:
  const ReconConfig& config_;
  bool active_ = false;
  std::optional<recon::TvrDartResult> run_;
  double seconds_ = 0.0;
};

void figure7(const BenchPlan& plan, const BenchCommand& c, const ReconConfig& config, ResultsTable& table) {
  for (int dims : c.dims) {
    for (const auto& scenario : c.scenarios.empty() ? bench_scenarios() : c.scenarios) {
      for (int views : dims == 2 ? plan.views_2d : plan.views_3d) {
        for (uint64_t seed : c.seeds) {
          const BenchScene s = fig7_scene(plan, config, scenario, dims, views, seed);
          const BuiltScene built = build_bench_scene(s);
          SharedTvrDart shared(config, built.problem, c.methods);
          for (const auto& m : c.methods) table.add(run_one("fig7", s, built, m, shared.runner(m)));
        }
      }
      const std::string label = scenario_label(scenario, dims);
      plot_rows(c.out / ("fig7_" + label + ".png"), seed_means(table.rows()), "fig7", label, false, false,
                "Fig. 7 " + label + ": accuracy against projections" + seeds_note(c.seeds));
    }
  }
}

void figure11(const BenchPlan& plan, const BenchCommand& c, const ReconConfig& config, ResultsTable& table) {
  for (const auto& m : c.methods) {
    if (!plan.fig11_budgets.count(m)) {
      spdlog::warn("fig 11 has no iteration budgets for {}; it runs categorical, sirt, dart and tvr-dart only", m);
    }
  }
  for (int dims : c.dims) {
    const BenchScene s =
        fig7_scene(plan, config, "limited120", dims, dims == 2 ? plan.fig11_views : plan.views_3d.back(), c.seeds.front());
    const BuiltScene built = build_bench_scene(s);
    for (const auto& m : c.methods) {
      const auto budgets = plan.fig11_budgets.find(m);
      if (budgets == plan.fig11_budgets.end()) continue;
      for (int iterations : budgets->second) {
        // A budget of B is B iterations in all, as for the other methods:
        // "auto" takes the TVR-DART start on this limited-angle scene.
        const bool tvr_dart_start = config.categorical.init == recon::InitKind::tvr_dart ||
                                    config.categorical.init == recon::InitKind::automatic;
        const ReconConfig cfg = with_iteration_budget(config, m, iterations, tvr_dart_start);
        table.add(run_one("fig11", s, built, m, named(m, cfg), iterations));
      }
    }
    const std::string label = scenario_label("limited120", dims);
    plot_rows(c.out / ("fig11_" + label + ".png"), table.rows(), "fig11", label, true, false,
              "Fig. 11 " + label + " (" + std::to_string(s.n_proj) + " views): accuracy against time");
  }
}

// The config for Figs. 4 and 5, which compare formulations and optimizers,
// not starts: a TVR-DART start is replaced by the SIRT start (what "auto"
// takes for their full-angle scenes), because from it little is left for
// them to do (Fig. 5, quick: every strategy between 96.6% and 100% from
// its first step, against 74.5-98.5% from SIRT).
ReconConfig design_space_config(ReconConfig config) {
  if (config.categorical.init == recon::InitKind::tvr_dart) config.categorical.init = recon::InitKind::sirt;
  return config;
}

// Fig. 4j: the formulations of the design space on a 5-material 2D phantom.
void figure4(const BenchPlan& plan, const BenchCommand& c, const ReconConfig& given, ResultsTable& table) {
  const ReconConfig config = design_space_config(given);
  std::vector<std::pair<std::string, Runner>> formulations;
  // One iteration budget for every formulation: the categorical one's.
  for (const char* baseline : {"continuous-rounding", "entropy-relaxation", "gumbel-softmax", "multilabeling"}) {
    ReconConfig cfg = config;
    set_method_iterations(cfg, baseline, config.categorical.iterations);
    formulations.emplace_back(baseline, named(baseline, cfg));
  }
  auto variant = [&](const std::string& name, recon::Surrogate surrogate, recon::GradientKind gradient) {
    ReconConfig cfg = config;
    cfg.categorical.surrogate = surrogate;
    cfg.categorical.gradient = gradient;
    formulations.emplace_back(name, named("categorical", cfg));
  };
  variant("mode", recon::Surrogate::mode, recon::GradientKind::ideal);
  variant("sample", recon::Surrogate::sample, recon::GradientKind::ideal);
  variant("expectation-surrogate", recon::Surrogate::expectation, recon::GradientKind::surrogate);
  variant("expectation-ideal", recon::Surrogate::expectation, recon::GradientKind::ideal);
  for (int views : plan.views_fig4) {
    BenchScene s;
    s.ray_weights = config.ray_weights;
    s.projector = config.projector;
    s.scenario = "full360";
    s.size = plan.size_fig4;
    s.materials = 5;
    s.n_proj = views;
    s.seed = c.seeds.front();
    const BuiltScene built = build_bench_scene(s);
    for (const auto& [name, runner] : formulations) table.add(run_one("fig4", s, built, name, runner));
  }
  plot_rows(c.out / "fig4j_accuracy.png", table.rows(), "fig4", "full360-2d", false, false,
            "Fig. 4j: accuracy against projections (5 materials)");
  plot_rows(c.out / "fig4j_iou.png", table.rows(), "fig4", "full360-2d", false, true,
            "Fig. 4j: mean IoU against projections (5 materials)");
}

// Fig. 5: loss and accuracy against iteration, 4 simplex strategies x 3
// optimizers, written to convergence.csv.
void figure5(const BenchPlan& plan, const BenchCommand& c, const ReconConfig& given) {
  const ReconConfig config = design_space_config(given);
  BenchScene s;
  s.ray_weights = config.ray_weights;
  s.projector = config.projector;
  s.scenario = "full360";
  s.size = plan.size_fig5;
  s.materials = 5;
  s.n_proj = plan.fig5_views;
  s.seed = c.seeds.front();
  const BuiltScene built = build_bench_scene(s);
  std::ostringstream csv;
  csv << "simplex,optimizer,iteration,loss,accuracy,seconds,learning_rate\n";
  std::vector<PlotSeries> loss_series, accuracy_series;
  for (auto simplex : {recon::SimplexMethod::modified_natural, recon::SimplexMethod::natural,
                       recon::SimplexMethod::projected, recon::SimplexMethod::softmax}) {
    for (auto optimizer : {recon::OptimizerKind::sgd, recon::OptimizerKind::momentum, recon::OptimizerKind::adam}) {
      const std::string name = recon::to_string(simplex) + " + " + recon::to_string(optimizer);
      // The config's learning rate, or a third, or a tenth of it: the first
      // whose run ends below its first step's loss (else the lowest final
      // loss). Plain SGD's stable step shrinks with the grid (a ray crosses
      // more voxels), so the config's rate, tuned for Adam, makes it diverge
      // at 128^2 (loss 1.6e3 -> 3.7e5 in 20 steps) where momentum and Adam
      // converge. Not the lowest final loss of the three: a smaller rate
      // leaves Theta mixed, which fits the data better and segments worse
      // (quick, modified natural + Adam: 64.55 and 91.24% at a tenth,
      // 72.69 and 98.51% at the config's rate).
      struct Trace {
        PlotSeries loss, acc;
        std::ostringstream csv;
        double first_loss = 0, final_loss = std::numeric_limits<double>::infinity();
        double learning_rate = 0;
      };
      std::optional<Trace> best;
      const double configured = categorical_options(config).learning_rate;
      for (double factor : {1.0, 1.0 / 3.0, 0.1}) {
        recon::CategoricalOptions o = categorical_options(config);
        o.simplex = simplex;
        o.optimizer = optimizer;
        o.iterations = plan.fig5_iterations;
        o.learning_rate = configured * factor;
        Trace t{{name, {}, {}}, {name, {}, {}}, {}, 0.0, 0.0, o.learning_rate};
        // The seconds are the solver's (its start and steps), not the scoring's.
        double seconds = 0;
        auto t0 = Clock::now();
        recon::CategoricalSolver solver(built.problem, o);
        double total = 0;
        for (int it = 1; it <= plan.fig5_iterations; ++it) {
          total = solver.objective(solver.step());
          if (it == 1) t.first_loss = total;
          if (it % plan.fig5_every != 0 && it != 1) continue;
          seconds += std::chrono::duration<double>(Clock::now() - t0).count();
          const auto score = recon::score_segmentation(labels_vector(solver.labels()), built.truth, s.materials);
          t.csv << recon::to_string(simplex) << ',' << recon::to_string(optimizer) << ',' << it << ',' << total
                << ',' << score.accuracy << ',' << seconds << ',' << o.learning_rate << '\n';
          t.loss.x.push_back(it);
          t.loss.y.push_back(std::log10(std::max(total, 1e-12)));
          t.acc.x.push_back(it);
          t.acc.y.push_back(100 * score.accuracy);
          t0 = Clock::now();
        }
        t.final_loss = std::isfinite(total) ? total : std::numeric_limits<double>::infinity();
        const bool descended = t.final_loss < t.first_loss;
        if (descended || !best || t.final_loss < best->final_loss) best.emplace(std::move(t));
        if (descended) break;
      }
      spdlog::info("fig5 {}: learning rate {:.4g}, loss {:.4g}, accuracy {:.2f}%", name, best->learning_rate,
                   std::pow(10.0, best->loss.y.back()), best->acc.y.back());
      csv << best->csv.str();
      loss_series.push_back(best->loss);
      accuracy_series.push_back(best->acc);
    }
  }
  storage::write_text_atomic(c.out / "convergence.csv", csv.str());
  PlotOptions o;
  o.x_label = "iteration";
  o.title = "Fig. 5: loss against iteration (" + std::to_string(s.n_proj) + " views)";
  o.y_label = "log10 loss";
  write_line_plot(c.out / "fig5_loss.png", loss_series, o);
  o.title = "Fig. 5: accuracy against iteration (" + std::to_string(s.n_proj) + " views)";
  o.y_label = "accuracy (%)";
  write_line_plot(c.out / "fig5_accuracy.png", accuracy_series, o);
}

std::string fmt_pct(double v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%.2f", 100 * v);
  return buf;
}

// The categorical method's accuracy minus the best other method's among one
// seed's runs of a figure, scenario and projection count; nullopt without
// both.
std::optional<double> categorical_margin(const std::vector<Row>& runs, const std::string& figure,
                                         const std::string& scenario, int n_proj, uint64_t seed) {
  std::optional<double> categorical, best;
  for (const auto& r : runs) {
    if (r.figure != figure || r.scenario != scenario || r.n_proj != n_proj || r.seed != seed) continue;
    if (r.method == "categorical") {
      categorical = r.accuracy;
    } else if (!best || r.accuracy > *best) {
      best = r.accuracy;
    }
  }
  if (!categorical || !best) return std::nullopt;
  return *categorical - *best;
}

// results.md: one table per figure and scenario (accuracy %, methods as
// columns, projections as rows), then the times. Runs on several phantom
// seeds (Fig. 7, --seeds) show their mean, and a last column the seed where
// the categorical method does worst against the best other method.
void write_markdown(const fs::path& path, const std::vector<Row>& runs, const std::string& command_line) {
  const std::vector<Row> rows = seed_means(runs);
  std::ostringstream md;
  md << "# dxct bench results\n\nMade by `" << command_line << "`. Accuracy in % of voxels; seconds are wall time"
     << " on this machine.\n";
  std::vector<std::pair<std::string, std::string>> groups;
  for (const auto& r : rows) {
    const auto key = std::make_pair(r.figure, r.scenario);
    if (std::find(groups.begin(), groups.end(), key) == groups.end()) groups.push_back(key);
  }
  for (const auto& [figure, scenario] : groups) {
    std::vector<std::string> methods;
    std::vector<int> xs;
    std::map<std::pair<int, std::string>, const Row*> cell;
    const bool by_iterations = figure == "fig11";
    for (const auto& r : rows) {
      if (r.figure != figure || r.scenario != scenario) continue;
      if (std::find(methods.begin(), methods.end(), r.method) == methods.end()) methods.push_back(r.method);
      const int x = by_iterations ? r.budget : r.n_proj;
      if (std::find(xs.begin(), xs.end(), x) == xs.end()) xs.push_back(x);
      cell[{x, r.method}] = &r;
    }
    std::sort(xs.begin(), xs.end());
    std::vector<uint64_t> seeds;
    for (const auto& r : runs) {
      if (r.figure == figure && r.scenario == scenario &&
          std::find(seeds.begin(), seeds.end(), r.seed) == seeds.end()) {
        seeds.push_back(r.seed);
      }
    }
    const bool several = seeds.size() > 1;  // Fig. 7 with --seeds (its rows are projection counts)
    md << "\n## " << figure << " " << scenario << "\n\n";
    if (several) {
      md << "Mean of " << seeds.size() << " phantoms (seeds";
      for (uint64_t seed : seeds) md << ' ' << seed;
      md << ").\n\n";
    }
    md << "| " << (by_iterations ? "iteration budget" : "projections");
    for (const auto& m : methods) md << " | " << m;
    if (several) md << " | categorical − best other, worst seed";
    md << " |\n|---";
    for (size_t k = 0; k < methods.size() + (several ? 1 : 0); ++k) md << "|---";
    md << "|\n";
    for (int x : xs) {
      md << "| " << x;
      for (const auto& m : methods) {
        const auto it = cell.find({x, m});
        if (it == cell.end()) {
          md << " | ";
        } else {
          char t[32];
          std::snprintf(t, sizeof t, " (%.1f s)", it->second->seconds);
          md << " | " << fmt_pct(it->second->accuracy) << t;
        }
      }
      if (several) {
        std::optional<std::pair<double, uint64_t>> worst;
        for (uint64_t seed : seeds) {
          const auto margin = categorical_margin(runs, figure, scenario, x, seed);
          if (margin && (!worst || *margin < worst->first)) worst.emplace(*margin, seed);
        }
        char t[48] = "";
        if (worst) std::snprintf(t, sizeof t, "%+.2f (seed %llu)", 100 * worst->first,
                                 static_cast<unsigned long long>(worst->second));
        md << " | " << t;
      }
      md << " |\n";
    }
  }
  storage::write_text_atomic(path, md.str());
}

}  // namespace

void run_bench(const BenchCommand& c) {
  if (c.out.empty()) throw std::invalid_argument("--out is required");
  const std::set<std::string> known{"4", "5", "7", "11"};
  for (const auto& f : c.figures) {
    if (!known.count(f)) throw std::invalid_argument("unknown --figure '" + f + "'; use 4, 5, 7 or 11");
  }
  for (const auto& m : c.methods) check_method_name(m);
  for (int d : c.dims) {
    if (d != 2 && d != 3) throw std::invalid_argument("--dims takes 2 and/or 3");
  }
  refuse_repeats(c.figures, "--figure", "figure");
  refuse_repeats(c.methods, "--methods", "method");
  refuse_repeats(c.dims, "--dims", "dimension");
  refuse_repeats(c.views_2d, "--views", "projection count");
  refuse_repeats(c.views_3d, "--views-3d", "projection count");
  for (const auto& s : c.scenarios) check_bench_scenario(s, "--scenarios");
  refuse_repeats(c.scenarios, "--scenarios", "scenario");
  const ReconConfig config = c.config ? load_recon_config(*c.config) : ReconConfig{};
  require_scan_grid(config, "bench");
  require_no_detector_window(config, "dxct bench simulates its scans on the reconstruction grid");
  BenchCommand with_seeds = c;  // the figures read the phantoms from seeds alone
  if (with_seeds.seeds.empty()) with_seeds.seeds = {c.seed};
  refuse_repeats(with_seeds.seeds, "--seeds", "seed");
  const BenchPlan plan = plan_for(c);
  std::error_code ec;
  fs::create_directories(c.out, ec);
  if (ec) throw std::runtime_error("cannot create --out '" + c.out.string() + "': " + ec.message());
  const auto t0 = Clock::now();
  ResultsTable table(c.out, c.command_line.empty() ? "dxct bench" : c.command_line);
  auto wants = [&](const char* f) { return std::find(c.figures.begin(), c.figures.end(), f) != c.figures.end(); };
  if (wants("7")) figure7(plan, with_seeds, config, table);
  if (wants("11")) figure11(plan, with_seeds, config, table);
  if (wants("4")) figure4(plan, with_seeds, config, table);
  if (wants("5")) figure5(plan, with_seeds, config);
  spdlog::info("bench finished in {:.1f} s; wrote {}", std::chrono::duration<double>(Clock::now() - t0).count(),
               (c.out / "results.csv").string());
}

}  // namespace dxct::apps
