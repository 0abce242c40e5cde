// dxct tune: random search with successive halving over one method's
// hyperparameters on limited-angle phantoms (docs/bench.md, "Fair tuning").
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <utility>

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include "apps/dxct/bench_scenes.h"
#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/option_checks.h"
#include "apps/dxct/outputs.h"
#include "apps/dxct/recon_config.h"
#include "recon/metrics/metrics.h"

namespace dxct::apps {

namespace {

using Clock = std::chrono::steady_clock;

// One point of the search space, applied to a config.
struct Candidate {
  ReconConfig config;
  nlohmann::json values;  // what was sampled, for the log and the output
  double score = 0.0;
};

double log_uniform(std::mt19937_64& rng, double lo, double hi) {
  std::uniform_real_distribution<double> u(std::log(lo), std::log(hi));
  return std::exp(u(rng));
}

Candidate sample(const std::string& method, const ReconConfig& base, std::mt19937_64& rng) {
  Candidate c;
  c.config = base;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  if (method == "categorical") {
    auto& o = c.config.categorical;
    o.tv_weight = log_uniform(rng, 0.002, 2.0);
    o.learning_rate = log_uniform(rng, 0.005, 0.08);
    c.values = {{"tv_weight", o.tv_weight}, {"learning_rate", o.learning_rate}};
  } else if (method == "dart") {
    auto& d = c.config.dart;
    d.free_probability = 0.02 + 0.48 * u(rng);
    d.smoothing = 0.5 * u(rng);
    d.sirt_iterations = std::uniform_int_distribution<int>(2, 12)(rng);
    c.values = {{"free_probability", d.free_probability}, {"smoothing", d.smoothing},
                {"sirt_iterations", d.sirt_iterations}};
  } else if (method == "tvr-dart") {
    auto& t = c.config.tvr_dart;
    t.tv_weight = log_uniform(rng, 1e-4, 0.3);
    t.sharpness = log_uniform(rng, 1.0, 16.0);
    c.values = {{"tv_weight", t.tv_weight}, {"sharpness", t.sharpness}};
  } else if (method == "sirt") {
    c.config.sirt.iterations = static_cast<int>(std::lround(log_uniform(rng, 20, 3000)));
    c.values = {{"iterations", c.config.sirt.iterations}};
  } else {
    throw std::invalid_argument("dxct tune has no search space for '" + method +
                                "'; use categorical, dart, tvr-dart or sirt");
  }
  return c;
}

// --size, or the grid of the shipped tunings: 96^2 (configs/tuned.json) or
// the full 3D bench's 48^3.
int64_t tuning_size(const TuneCommand& c) { return c.size.value_or(c.dims == 3 ? 48 : 96); }

// The tuning scenes: limited-angle phantoms by default, as the paper tuned
// every method; seeds other than the bench's (101); every scenario with
// every projection count on every seed, in that order; 2D or 3D with the
// bench's grid, materials and feature scale where the command leaves them.
std::vector<BenchScene> tuning_scenes(const TuneCommand& c, const ReconConfig& base) {
  std::vector<BenchScene> specs;
  for (const std::string& scenario : c.scenarios) {
    for (int views : c.views) {
      for (uint64_t seed : c.seeds) {
        BenchScene s;
        s.ray_weights = base.ray_weights;
        s.projector = base.projector;
        s.scenario = scenario;
        s.dims = c.dims;
        s.size = tuning_size(c);
        s.materials = c.materials.value_or(bench_materials(c.dims));
        s.feature_scale = c.feature_scale.value_or(c.dims == 3 ? kBenchFeatureScale3d : 1.0);
        s.n_proj = views;
        s.seed = seed;
        specs.push_back(s);
      }
    }
  }
  return specs;
}

// What makes two runs one search, so that an evaluation of one is an
// evaluation of the other: the method, the phantoms, the candidates drawn
// and the base config (as an FNV-1a hash of its JSON). Each logged
// evaluation carries it, for --resume.
nlohmann::json search_identity(const TuneCommand& c, const ReconConfig& base, const std::vector<BenchScene>& specs) {
  nlohmann::json scenes = nlohmann::json::array();
  for (const BenchScene& s : specs) {
    scenes.push_back({s.scenario, s.dims, s.size, s.materials, s.feature_scale, s.n_proj, s.seed});
  }
  uint64_t hash = 14695981039346656037ull;
  for (const unsigned char ch : to_json(base).dump()) hash = (hash ^ ch) * 1099511628211ull;
  std::ostringstream hex;
  hex << std::hex << hash;
  return {{"method", c.method}, {"candidates", c.candidates}, {"search_seed", c.search_seed},
          {"scenes", scenes}, {"base_config_fnv1a", hex.str()}};
}

// --resume: the evaluations of an earlier run's log, by stage and sampled
// values. Throws std::invalid_argument when the file is not such a log or
// is the log of another search.
using Evaluations = std::map<std::pair<int, std::string>, nlohmann::json>;
Evaluations resumed_evaluations(const std::filesystem::path& path, const nlohmann::json& search) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("--resume: cannot read '" + path.string() + "'");
  nlohmann::json log;
  try {
    log = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument("--resume '" + path.string() + "' is not JSON (" + e.what() +
                                "); give the --log file of an earlier dxct tune");
  }
  if (!log.is_array()) {
    throw std::invalid_argument("--resume '" + path.string() +
                                "' is not a dxct tune log (a JSON array of evaluations); give the --log file of "
                                "an earlier dxct tune");
  }
  Evaluations done;
  for (const nlohmann::json& e : log) {
    if (!e.is_object() || !e.contains("search") || e["search"] != search || !e.contains("stage") ||
        !e.contains("values") || !e.contains("accuracy") || !e.contains("scenes")) {
      throw std::invalid_argument("--resume '" + path.string() +
                                  "' is not the log of this search (the method, phantoms, base config, "
                                  "--candidates or --search-seed differ); run with the same options, or "
                                  "leave --resume out");
    }
    done[{e["stage"].get<int>(), e["values"].dump()}] = e;
  }
  return done;
}

template <typename T>
std::string space_separated(const std::vector<T>& values) {
  std::ostringstream out;
  for (size_t i = 0; i < values.size(); ++i) out << (i ? " " : "") << values[i];
  return out.str();
}

}  // namespace

void run_tune(const TuneCommand& c) {
  // Before the search, which takes long: where its result goes.
  check_output_file(c.out, "--out");
  if (c.log) check_output_file(*c.log, "--log");
  if (c.log && std::filesystem::weakly_canonical(*c.log) == std::filesystem::weakly_canonical(c.out)) {
    throw std::invalid_argument("--log and --out are the same file '" + c.out.string() +
                                "'; the log would overwrite the tuned config: give two names");
  }
  check_method_name(c.method);
  if (c.candidates < 2) throw std::invalid_argument("--candidates must be >= 2");
  if (c.seeds.empty()) throw std::invalid_argument("--seeds needs at least one phantom seed");
  if (c.dims != 2 && c.dims != 3) {
    throw std::invalid_argument("--dims must be 2 (parallel-beam slices) or 3 (cone-beam volumes), got " +
                                std::to_string(c.dims));
  }
  if (tuning_size(c) < acquisition::kMinPhantomSize) {
    throw std::invalid_argument("--size must be >= " + std::to_string(acquisition::kMinPhantomSize));
  }
  if (c.feature_scale) check_feature_scale(*c.feature_scale, "--feature-scale");
  if (c.materials) check_phantom_materials(*c.materials, "--materials");
  if (c.views.empty()) throw std::invalid_argument("--views needs at least one projection count");
  for (int v : c.views) {
    if (v < 1) throw std::invalid_argument("--views must be >= 1, got " + std::to_string(v));
  }
  refuse_repeats(c.views, "--views", "projection count");
  if (c.scenarios.empty()) throw std::invalid_argument("--scenario needs at least one scenario");
  refuse_repeats(c.scenarios, "--scenario", "scenario");
  for (const std::string& s : c.scenarios) check_bench_scenario(s, "--scenario");
  refuse_repeats(c.seeds, "--seeds", "seed");
  const ReconConfig base = c.config ? load_recon_config(*c.config) : ReconConfig{};
  require_scan_grid(base, "tune");
  require_no_detector_window(base, "dxct tune simulates its scans on the reconstruction grid");
  const std::vector<BenchScene> specs = tuning_scenes(c, base);
  const nlohmann::json search = search_identity(c, base, specs);
  const Evaluations resumed = c.resume ? resumed_evaluations(*c.resume, search) : Evaluations{};
  std::vector<BuiltScene> scenes;
  for (const BenchScene& s : specs) scenes.push_back(build_bench_scene(s));
  // The categorical candidates share their start (they differ in the TV
  // weight and the learning rate): each scene's is made once, when first
  // needed.
  std::vector<recon::CategoricalStart> starts(c.method == "categorical" ? scenes.size() : 0);
  const recon::CategoricalOptions start_options = categorical_options(base);
  std::mt19937_64 rng(c.search_seed);
  std::vector<Candidate> pool;
  for (int k = 0; k < c.candidates; ++k) pool.push_back(sample(c.method, base, rng));

  // Successive halving: every survivor at a quarter, half, then the full
  // iteration budget; the better half goes on.
  // SIRT's searched value is its iteration count, so it has no budget to
  // halve: every candidate runs once, in full.
  const int full = c.method == "categorical" ? base.categorical.iterations
                   : c.method == "dart"      ? base.dart.dart_iterations
                   : c.method == "tvr-dart"  ? base.tvr_dart.iterations
                                             : 0;
  const std::vector<double> fractions = full > 0 ? std::vector<double>{0.25, 0.5, 1.0} : std::vector<double>{1.0};
  const auto t0 = Clock::now();
  nlohmann::json log = nlohmann::json::array();
  for (size_t stage = 0; stage < fractions.size() && !pool.empty(); ++stage) {
    for (auto& cand : pool) {
      ReconConfig cfg = cand.config;
      if (full > 0) set_method_iterations(cfg, c.method, std::max(1, static_cast<int>(full * fractions[stage])));
      // A shortened run is not expected to converge: no categorical run
      // again with a weaker prior before the full budget.
      if (fractions[stage] < 1.0) cfg.categorical.tv_backoffs = 0;
      const auto earlier = resumed.find({static_cast<int>(stage), cand.values.dump()});
      if (earlier != resumed.end()) {
        cand.score = earlier->second["accuracy"].get<double>();
        log.push_back(earlier->second);
        spdlog::info("tune {} stage {}: {} -> mean accuracy {:.2f}% (from --resume)", c.method, stage,
                     cand.values.dump(), 100 * cand.score);
        continue;
      }
      double sum = 0.0;
      nlohmann::json per_scene = nlohmann::json::array();
      for (size_t k = 0; k < scenes.size(); ++k) {
        if (!starts.empty() && !starts[k].theta.defined()) {
          starts[k] = recon::make_categorical_start(scenes[k].problem, start_options);
        }
        const MethodRun run = starts.empty() ? run_method(c.method, scenes[k].problem, cfg)
                                             : run_categorical_from(scenes[k].problem, cfg, starts[k]);
        const double accuracy =
            recon::score_segmentation(labels_vector(run.labels), scenes[k].truth, specs[k].materials).accuracy;
        sum += accuracy;
        per_scene.push_back({{"scenario", specs[k].scenario},
                             {"views", specs[k].n_proj},
                             {"seed", specs[k].seed},
                             {"accuracy", accuracy}});
      }
      cand.score = sum / static_cast<double>(scenes.size());
      log.push_back({{"stage", stage},
                     {"values", cand.values},
                     {"accuracy", cand.score},
                     {"scenes", per_scene},
                     {"search", search}});
      // After every evaluation run, so that an interrupted search keeps
      // them (--resume takes them up again).
      if (c.log) write_output_file(*c.log, log.dump(2) + "\n");
      spdlog::info("tune {} stage {}: {} -> mean accuracy {:.2f}%", c.method, stage, cand.values.dump(),
                   100 * cand.score);
    }
    std::sort(pool.begin(), pool.end(), [](const Candidate& a, const Candidate& b) { return a.score > b.score; });
    if (stage + 1 < fractions.size()) pool.resize(std::max<size_t>(1, pool.size() / 2));
  }
  const Candidate& best = pool.front();
  nlohmann::json out = to_json(best.config);
  out["comment"] = "written by dxct tune --method " + c.method + " (" + space_separated(c.scenarios) + ", " +
                   std::to_string(tuning_size(c)) + "^" + std::to_string(c.dims) + ", " +
                   space_separated(c.views) + " views, " +
                   std::to_string(c.seeds.size()) + " seed(s)); mean accuracy " +
                   std::to_string(100 * best.score) + "%";
  write_output_file(c.out, out.dump(2) + "\n");
  if (c.log) write_output_file(*c.log, log.dump(2) + "\n");
  spdlog::info("best {}: {} (mean accuracy {:.2f}%) after {:.0f} s; wrote {}", c.method, best.values.dump(),
               100 * best.score, std::chrono::duration<double>(Clock::now() - t0).count(), c.out.string());
}

}  // namespace dxct::apps
