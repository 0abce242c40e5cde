// dxct tune on a tiny search: the best candidate is written as a config that
// dxct reconstruct/bench read back, and it is the best one evaluated.
#include <fstream>
#include <iterator>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/bench_scenes.h"
#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/recon_config.h"
#include "recon/metrics/metrics.h"
#include "tests/support/expect_throw.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;
using Tune = test_support::TempDirTest;

// A search small enough for a test: 4 candidates on one 24^2 phantom of 3
// materials, from the base config base.json in `dir`.
TuneCommand tiny_search(const fs::path& dir, const std::string& method, const fs::path& out,
                        const fs::path& log) {
  TuneCommand t;
  t.method = method;
  t.out = out;
  t.log = log;
  t.config = dir / "base.json";
  t.size = 24;
  t.views = {30};
  t.materials = 3;
  t.seeds = {1};
  t.candidates = 4;
  return t;
}

TEST_F(Tune, WritesTheBestCandidateAsAConfig) {
  std::ofstream(dir_ / "base.json") << R"({"categorical": {"iterations": 200}})";
  // The config's folder is created.
  TuneCommand t = tiny_search(dir_, "categorical", dir_ / "configs" / "tuned.json", dir_ / "log.json");
  run_tune(t);
  const ReconConfig tuned = load_recon_config(t.out);
  std::ifstream in(dir_ / "log.json");
  const auto log = nlohmann::json::parse(in);
  // 4 candidates, then 2, then 1.
  ASSERT_EQ(log.size(), 7u);
  double best_final = -1;
  for (const auto& e : log) {
    if (e["stage"] == 2) best_final = e["accuracy"];
  }
  EXPECT_GT(best_final, 0.5);
  // The written config is the final stage's candidate, on top of the base.
  EXPECT_EQ(tuned.categorical.iterations, 200);
  bool found = false;
  for (const auto& e : log) {
    if (e["stage"] == 2) found = std::abs(e["values"]["tv_weight"].get<double>() - tuned.categorical.tv_weight) < 1e-12;
  }
  EXPECT_TRUE(found);
}

TEST_F(Tune, RefusesWhatItCannotSearch) {
  TuneCommand t;
  t.out = dir_ / "x.json";
  t.method = "fbp";
  EXPECT_THROW(run_tune(t), std::invalid_argument);
  t.method = "nope";
  EXPECT_THROW(run_tune(t), std::invalid_argument);
  t.method = "sirt";
  t.candidates = 1;
  EXPECT_THROW(run_tune(t), std::invalid_argument);
  EXPECT_FALSE(fs::exists(t.out));
  // Where the result cannot go is refused before the search, not after it.
  t.candidates = 2;
  t.out = dir_;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); },
      "is a folder; give a file name");
  t.out = dir_ / "x.json";
  std::ofstream(dir_ / "file") << "x";
  t.log = dir_ / "file" / "log.json";
  EXPECT_THROW(run_tune(t), std::invalid_argument);
  // The log would overwrite the config.
  t.log = dir_ / "." / "x.json";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--log and --out are the same file");
  t.log.reset();
  t.views = {30, 0};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--views must be >= 1, got 0");
  t.views = {};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--views needs at least one");
  t.views = {20, 45, 20};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--views names projection count 20 twice");
  t.views = {45};
  t.seeds = {1, 1};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--seeds names seed 1 twice");
  t.seeds = {1};
  t.feature_scale = 9.0;  // under the flag's name, not the phantom generator's
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); },
      "--feature-scale must be between 1 (the finest features) and 4, got 9");
  t.feature_scale.reset();
  t.materials = 40;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); },
      "--materials must be between 2 and 16 (air and the phantom's materials), got 40");
  EXPECT_FALSE(fs::exists(t.out));
}

// An interrupted search goes on from its log: the evaluations found there
// are taken, not run again, and the rest runs as it would have, so the
// result and the whole log are the uninterrupted run's.
TEST_F(Tune, ResumesFromTheLogOfAnInterruptedSearch) {
  std::ofstream(dir_ / "base.json") << R"({"categorical": {"iterations": 200}})";
  TuneCommand t = tiny_search(dir_, "categorical", dir_ / "whole.json", dir_ / "whole_log.json");
  run_tune(t);
  const auto whole_log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(whole_log.size(), 7u);
  // The log as a search stopped after three evaluations would have left
  // it, with a mark that only a taken evaluation can pass on (a per-scene
  // accuracy, which the search does not rank by).
  nlohmann::json partial = nlohmann::json::array();
  for (int k = 0; k < 3; ++k) partial.push_back(whole_log[k]);
  partial[1]["scenes"][0]["accuracy"] = -1.0;
  std::ofstream(dir_ / "resumed_log.json") << partial.dump(2);
  t.out = dir_ / "resumed.json";
  t.resume = t.log = dir_ / "resumed_log.json";  // goes on in the same file
  run_tune(t);
  auto resumed_log = nlohmann::json::parse(std::ifstream(*t.log));
  EXPECT_EQ(resumed_log[1]["scenes"][0]["accuracy"], -1.0);
  resumed_log[1]["scenes"][0]["accuracy"] = whole_log[1]["scenes"][0]["accuracy"];
  EXPECT_EQ(resumed_log, whole_log);
  auto text = [](const fs::path& f) {
    std::ifstream in(f);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  EXPECT_EQ(text(dir_ / "resumed.json"), text(dir_ / "whole.json"));

  // Another search's log, or no log at all, is refused before any run.
  t.out = dir_ / "other.json";
  t.log.reset();
  t.search_seed = 7;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "is not the log of this search");
  t.search_seed = 0;
  std::ofstream(dir_ / "object.json") << R"({"stage": 0})";
  t.resume = dir_ / "object.json";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "is not a dxct tune log");
  std::ofstream(dir_ / "text.json") << "not json";
  t.resume = dir_ / "text.json";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "is not JSON");
  t.resume = dir_ / "missing.json";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--resume: cannot read");
  EXPECT_FALSE(fs::exists(t.out));
}

// TVR-DART is searched like the others (its TV weight and sharpness, halved
// over its L-BFGS iterations); SIRT, whose searched value is its iteration
// count, runs each candidate once.
TEST_F(Tune, SearchesTvrDartAndRunsSirtsCandidatesOnce) {
  std::ofstream(dir_ / "base.json") << R"({"tvr_dart": {"iterations": 40}, "sirt": {"iterations": 30}})";
  TuneCommand t = tiny_search(dir_, "tvr-dart", dir_ / "tvr.json", dir_ / "tvr_log.json");
  run_tune(t);
  auto log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(log.size(), 7u);
  const ReconConfig tuned = load_recon_config(t.out);
  EXPECT_EQ(tuned.tvr_dart.iterations, 40);
  const auto& best = log.back()["values"];
  EXPECT_DOUBLE_EQ(best["tv_weight"].get<double>(), tuned.tvr_dart.tv_weight);
  EXPECT_DOUBLE_EQ(best["sharpness"].get<double>(), tuned.tvr_dart.sharpness);
  EXPECT_GE(tuned.tvr_dart.sharpness, 1.0);
  EXPECT_LE(tuned.tvr_dart.sharpness, 16.0);

  t.method = "sirt";
  t.out = dir_ / "sirt.json";
  t.log = dir_ / "sirt_log.json";
  run_tune(t);
  log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(log.size(), 4u);
  for (const auto& e : log) EXPECT_EQ(e["stage"], 0);
}

// Several projection counts: every count on every seed, each scene's
// accuracy in the log, the candidate's score their mean.
TEST_F(Tune, ScoresEveryProjectionCountOnEverySeed) {
  std::ofstream(dir_ / "base.json") << R"({"dart": {"dart_iterations": 8}})";
  TuneCommand t = tiny_search(dir_, "dart", dir_ / "dart.json", dir_ / "dart_log.json");
  t.views = {12, 30};
  t.seeds = {1, 2};
  t.candidates = 2;
  run_tune(t);
  const auto log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(log.size(), 4u);  // 2 candidates, 1, 1
  for (const auto& e : log) {
    ASSERT_EQ(e["scenes"].size(), 4u);
    double sum = 0;
    std::vector<std::pair<int, int>> seen;
    for (const auto& s : e["scenes"]) {
      sum += s["accuracy"].get<double>();
      seen.emplace_back(s["views"].get<int>(), s["seed"].get<int>());
    }
    EXPECT_EQ(seen, (std::vector<std::pair<int, int>>{{12, 1}, {12, 2}, {30, 1}, {30, 2}}));
    EXPECT_NEAR(e["accuracy"].get<double>(), sum / 4, 1e-12);
  }
  // Each scene is its own scan: a seed's two projection counts score differently.
  const auto& first = log.front()["scenes"];
  EXPECT_NE(first[0]["accuracy"].get<double>(), first[2]["accuracy"].get<double>());
  EXPECT_NE(first[1]["accuracy"].get<double>(), first[3]["accuracy"].get<double>());
  const auto written = nlohmann::json::parse(std::ifstream(t.out));
  EXPECT_NE(written["comment"].get<std::string>().find("12 30 views"), std::string::npos) << written["comment"];
}

// Several scenarios (a noisy one beside the limited-angle one): each with
// every count and seed; unknown or repeated names refused before the search.
TEST_F(Tune, ScoresEveryScenario) {
  std::ofstream(dir_ / "base.json") << R"({"dart": {"dart_iterations": 8}})";
  TuneCommand t = tiny_search(dir_, "dart", dir_ / "dart.json", dir_ / "dart_log.json");
  t.scenarios = {"limited120", "limited120"};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); },
                                                         "--scenario names scenario limited120 twice");
  t.scenarios = {"limited120", "nonsense"};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "unknown --scenario 'nonsense'");
  EXPECT_FALSE(fs::exists(t.out));
  t.scenarios = {"limited120", "poisson"};
  t.candidates = 2;
  run_tune(t);
  const auto log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(log.size(), 4u);
  for (const auto& e : log) {
    ASSERT_EQ(e["scenes"].size(), 2u);
    EXPECT_EQ(e["scenes"][0]["scenario"], "limited120");
    EXPECT_EQ(e["scenes"][1]["scenario"], "poisson");
    EXPECT_NE(e["scenes"][0]["accuracy"].get<double>(), e["scenes"][1]["accuracy"].get<double>());
  }
  const auto written = nlohmann::json::parse(std::ifstream(t.out));
  EXPECT_NE(written["comment"].get<std::string>().find("(limited120 poisson, 24^2"), std::string::npos)
      << written["comment"];
}

// --dims 3 tunes on the bench's cone-beam volumes: the score of the written
// config is its accuracy on that volume (a 2D slice of the same seed scores
// otherwise), the comment names the grid as N^3, and other dims are refused.
TEST_F(Tune, TunesOnConeBeamVolumes) {
  std::ofstream(dir_ / "base.json") << "{}";
  TuneCommand t = tiny_search(dir_, "sirt", dir_ / "sirt3d.json", dir_ / "sirt3d_log.json");
  t.size = 16;
  t.views = {8};
  t.candidates = 2;
  t.dims = 4;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_tune(t); }, "--dims must be 2");
  EXPECT_FALSE(fs::exists(t.out));
  t.dims = 3;
  run_tune(t);
  const auto log = nlohmann::json::parse(std::ifstream(*t.log));
  ASSERT_EQ(log.size(), 2u);
  const ReconConfig tuned = load_recon_config(t.out);
  double best = -1;
  for (const auto& e : log) {
    if (e["values"]["iterations"].get<int>() == tuned.sirt.iterations) best = e["accuracy"];
  }
  ASSERT_GE(best, 0.0) << "the written config is not one of the log's candidates";

  BenchScene volume;
  volume.scenario = "limited120";
  volume.dims = 3;
  volume.size = 16;
  volume.materials = 3;
  volume.feature_scale = kBenchFeatureScale3d;
  volume.n_proj = 8;
  volume.seed = 1;
  BenchScene slice = volume;
  slice.dims = 2;
  slice.feature_scale = 1.0;
  const auto accuracy = [&](const BenchScene& spec) {
    const BuiltScene scene = build_bench_scene(spec);
    const MethodRun run = run_method("sirt", scene.problem, tuned);
    return recon::score_segmentation(labels_vector(run.labels), scene.truth, spec.materials).accuracy;
  };
  EXPECT_NEAR(best, accuracy(volume), 1e-4);
  EXPECT_GT(std::abs(best - accuracy(slice)), 1e-3);
  const auto written = nlohmann::json::parse(std::ifstream(t.out));
  EXPECT_NE(written["comment"].get<std::string>().find("(limited120, 16^3, 8 views"), std::string::npos)
      << written["comment"];
}

}  // namespace
}  // namespace dxct::apps
