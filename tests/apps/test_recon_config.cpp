#include "apps/dxct/recon_config.h"
#include "apps/dxct/commands.h"

#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace dxct::apps {
namespace {

std::filesystem::path source_dir() {
  const char* s = std::getenv("DXCT_SOURCE_DIR");
  return s ? s : ".";
}

TEST(ReconConfig, ShippedDefaultEqualsBuiltInDefaults) {
  const ReconConfig shipped = load_recon_config(source_dir() / "configs/default.json");
  EXPECT_EQ(to_json(shipped), to_json(ReconConfig{}));
}

TEST(ReconConfig, ShippedTunedConfigIsReadable) {
  // configs/tuned.json: what dxct tune wrote for each method (docs/bench.md).
  const ReconConfig tuned = load_recon_config(source_dir() / "configs/tuned.json");
  EXPECT_NE(tuned.categorical.tv_weight, ReconConfig{}.categorical.tv_weight);
  EXPECT_NE(tuned.sirt.iterations, ReconConfig{}.sirt.iterations);
  EXPECT_NE(tuned.dart.free_probability, ReconConfig{}.dart.free_probability);
}

// configs/tuned_256*.json, the tunings at 256^2 (their comments): each moved
// only settings that dxct tune searches. tuned_256.json, the same tuning as
// tuned.json at another size, moved the categorical and TVR-DART ones, and
// turns the categorical tv_backoffs on (session 30).
TEST(ReconConfig, TheShipped256ConfigsDifferFromTunedOnlyInWhatTheTuningMoved) {
  const ReconConfig tuned = load_recon_config(source_dir() / "configs/tuned.json");
  const ReconConfig at_256_45 = load_recon_config(source_dir() / "configs/tuned_256.json");
  ReconConfig at_256 = at_256_45;
  EXPECT_GT(at_256.tvr_dart.tv_weight, 5 * tuned.tvr_dart.tv_weight);
  EXPECT_GT(at_256.categorical.tv_weight, 2 * tuned.categorical.tv_weight);
  at_256.categorical.tv_weight = tuned.categorical.tv_weight;
  at_256.categorical.learning_rate = tuned.categorical.learning_rate;
  at_256.tvr_dart.tv_weight = tuned.tvr_dart.tv_weight;
  at_256.tvr_dart.sharpness = tuned.tvr_dart.sharpness;
  // Session 30: its categorical runs back off once where they end unconverged.
  EXPECT_EQ(at_256.categorical.tv_backoffs, 1);
  at_256.categorical.tv_backoffs = tuned.categorical.tv_backoffs;
  EXPECT_EQ(to_json(at_256), to_json(tuned));
  // configs/tuned_256_fewviews.json: tuned on 20 and 45 views, where only
  // the categorical setting moved.
  ReconConfig few = load_recon_config(source_dir() / "configs/tuned_256_fewviews.json");
  EXPECT_NE(few.categorical.tv_weight, at_256_45.categorical.tv_weight);
  few.categorical.tv_weight = at_256_45.categorical.tv_weight;
  few.categorical.learning_rate = at_256_45.categorical.learning_rate;
  few.categorical.tv_backoffs = at_256_45.categorical.tv_backoffs;
  EXPECT_EQ(to_json(few), to_json(at_256_45));
  // configs/tuned_256_noisy.json: poisson in the tuning set moved the
  // categorical, DART and SIRT settings, not TVR-DART's.
  ReconConfig noisy = load_recon_config(source_dir() / "configs/tuned_256_noisy.json");
  EXPECT_LT(noisy.categorical.tv_weight, at_256_45.categorical.tv_weight);
  noisy.categorical.tv_weight = at_256_45.categorical.tv_weight;
  noisy.categorical.learning_rate = at_256_45.categorical.learning_rate;
  noisy.dart.free_probability = at_256_45.dart.free_probability;
  noisy.dart.sirt_iterations = at_256_45.dart.sirt_iterations;
  noisy.dart.smoothing = at_256_45.dart.smoothing;
  noisy.sirt.iterations = at_256_45.sirt.iterations;
  noisy.categorical.tv_backoffs = at_256_45.categorical.tv_backoffs;
  EXPECT_EQ(to_json(noisy), to_json(at_256_45));
}

// configs/tuned_3d.json, every method tuned on the 3D bench's volumes
// (dxct tune --dims 3, session 30): TVR-DART and SIRT moved; DART and the
// categorical method chose configs/tuned.json's settings again.
TEST(ReconConfig, TheShipped3dConfigDiffersFromTunedOnlyInWhatTheTuningMoved) {
  const ReconConfig tuned = load_recon_config(source_dir() / "configs/tuned.json");
  ReconConfig in_3d = load_recon_config(source_dir() / "configs/tuned_3d.json");
  EXPECT_GT(in_3d.tvr_dart.tv_weight, 5 * tuned.tvr_dart.tv_weight);
  EXPECT_NE(in_3d.sirt.iterations, tuned.sirt.iterations);
  in_3d.tvr_dart.tv_weight = tuned.tvr_dart.tv_weight;
  in_3d.tvr_dart.sharpness = tuned.tvr_dart.sharpness;
  in_3d.sirt.iterations = tuned.sirt.iterations;
  EXPECT_EQ(to_json(in_3d), to_json(tuned));
}

// The categorical method's TVR-DART start is the configured tvr-dart
// baseline, only with init_tvr_dart_iterations.
TEST(ReconConfig, TheCategoricalTvrDartStartTakesTheTvrDartSection) {
  const ReconConfig c = parse_recon_config(nlohmann::json::parse(
      R"({"tvr_dart": {"sharpness": 8.0, "tv_weight": 0.3}, "categorical": {"init_tvr_dart_iterations": 7}})"));
  EXPECT_EQ(categorical_options(c).init_tvr_dart.sharpness, 8.0);
  EXPECT_EQ(categorical_options(c).init_tvr_dart.tv_weight, 0.3);
  EXPECT_EQ(categorical_options(c).init_tvr_dart_iterations, 7);
  EXPECT_EQ(categorical_options(ReconConfig{}).init_tvr_dart.sharpness, ReconConfig{}.tvr_dart.sharpness);
}

TEST(ReconConfig, GridRefinementIsReadAndBounded) {
  // "auto" by default (dxct reconstruct's categorical method tries 2).
  EXPECT_EQ(ReconConfig{}.grid_refinement, kAutoGridRefinement);
  EXPECT_EQ(parse_recon_config(nlohmann::json::object()).grid_refinement, kAutoGridRefinement);
  EXPECT_EQ(parse_recon_config(nlohmann::json{{"grid_refinement", 1}}).grid_refinement, 1);
  EXPECT_EQ(parse_recon_config(nlohmann::json{{"grid_refinement", 2}}).grid_refinement, 2);
  for (int bad : {0, -1, kMaxGridRefinement + 1}) {
    try {
      parse_recon_config(nlohmann::json{{"grid_refinement", bad}});
      FAIL() << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("grid_refinement"), std::string::npos) << e.what();
    }
  }
  // "auto": the automatic test (recon/solvers/grid_refinement.h).
  const ReconConfig a = parse_recon_config(nlohmann::json{{"grid_refinement", "auto"}});
  EXPECT_EQ(a.grid_refinement, kAutoGridRefinement);
  EXPECT_EQ(to_json(a)["grid_refinement"], "auto");
  EXPECT_EQ(parse_recon_config(to_json(a)).grid_refinement, kAutoGridRefinement);
  EXPECT_THROW(parse_recon_config(nlohmann::json{{"grid_refinement", "fine"}}), std::invalid_argument);
  // auto continues the scan grid's run: a fresh start is refused once the
  // command has applied --refine (a factor there may replace the file's or
  // the default "auto").
  for (const nlohmann::json& file : {nlohmann::json{{"grid_refinement", "auto"}, {"refinement", {{"start", "fresh"}}}},
                                     nlohmann::json{{"refinement", {{"start", "fresh"}}}}}) {
    ReconConfig fresh = parse_recon_config(file);
    try {
      check_refinement(fresh);
      FAIL() << file.dump();
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("refinement.start"), std::string::npos) << e.what();
    }
    fresh.grid_refinement = 2;
    EXPECT_NO_THROW(check_refinement(fresh));
  }
  // --refine.
  EXPECT_EQ(parse_grid_refinement("auto", "--refine"), kAutoGridRefinement);
  EXPECT_EQ(parse_grid_refinement("3", "--refine"), 3);
  for (const char* bad : {"0", "5", "-1", "+2", " 2", "two", "2x", "", "99999999999"}) {
    try {
      parse_grid_refinement(bad, "--refine");
      FAIL() << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("--refine must be a factor in [1, 4] or \"auto\""), std::string::npos)
          << e.what();
    }
  }
}

TEST(ReconConfig, RefinementSectionIsReadAndChecked) {
  const ReconConfig c = parse_recon_config(nlohmann::json{
      {"grid_refinement", 2},
      {"refinement",
       {{"iterations", 7}, {"tv_factor", 3.0}, {"start", "fresh"}, {"probe_iterations", 50}, {"probe_ratio", 0.5},
        {"check_iterations", 40}, {"min_decline", 0.1}, {"keep_ratio", 0.2}}}});
  EXPECT_EQ(c.refinement.iterations, 7);
  EXPECT_EQ(c.refinement.tv_factor, 3.0);
  EXPECT_EQ(c.refinement.start, "fresh");
  EXPECT_EQ(parse_recon_config(to_json(c)).refinement.iterations, 7);
  EXPECT_EQ(c.refinement.probe_iterations, 50);
  EXPECT_EQ(c.refinement.probe_ratio, 0.5);
  EXPECT_EQ(parse_recon_config(to_json(c)).refinement.keep_ratio, 0.2);
  EXPECT_EQ(parse_recon_config(to_json(c)).refinement.check_iterations, 40);
  EXPECT_EQ(parse_recon_config(to_json(c)).refinement.min_decline, 0.1);
  for (const auto& [key, value] : {std::pair<std::string, nlohmann::json>{"iterations", -1},
                                   {"tv_factor", -1.0}, {"start", "scratch"}, {"probe_iterations", -1},
                                   {"probe_ratio", 0.0}, {"keep_ratio", -0.1}, {"check_iterations", -1},
                                   {"min_decline", 1.0}}) {
    try {
      parse_recon_config(nlohmann::json{{"refinement", {{key, value}}}});
      FAIL() << key;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("refinement.") + key), std::string::npos) << e.what();
    }
  }
}

// Each value of preprocessing.KEY in `bad` is refused naming the key and `keyword`.
void expect_preprocessing_refused(const std::string& key, std::initializer_list<nlohmann::json> bad,
                                  const std::string& keyword) {
  for (const nlohmann::json& value : bad) {
    try {
      parse_recon_config(nlohmann::json{{"preprocessing", {{key, value}}}});
      ADD_FAILURE() << key << " " << value.dump();
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("preprocessing." + key), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(keyword), std::string::npos) << e.what();
    }
  }
}

TEST(ReconConfig, DetectorBinIsAFactorOrAuto) {
  // "auto" by default: 1 where the pixels are as wide as a voxel.
  EXPECT_TRUE(ReconConfig{}.window.is_auto());
  EXPECT_TRUE(parse_recon_config(nlohmann::json::object()).window.is_auto());
  EXPECT_EQ(parse_recon_config(nlohmann::json{{"preprocessing", {{"bin", 1}}}}).window.bin, 1);
  const ReconConfig a = parse_recon_config(nlohmann::json{{"preprocessing", {{"bin", "auto"}}}});
  EXPECT_TRUE(a.window.is_auto());
  EXPECT_EQ(to_json(a)["preprocessing"]["bin"], "auto");
  EXPECT_TRUE(parse_recon_config(to_json(a)).window.is_auto());
  EXPECT_EQ(parse_recon_config(nlohmann::json{{"preprocessing", {{"bin", 4}}}}).window.bin, 4);
  expect_preprocessing_refused("bin", {"fast", 0, 65, 2.5}, "auto");
}

TEST(ReconConfig, SubraysAreACountOrBin) {
  const ReconConfig a = parse_recon_config(nlohmann::json{{"preprocessing", {{"subrays", "bin"}}}});
  EXPECT_EQ(a.window.subrays, preprocessing::kSubraysPerBin);
  EXPECT_EQ(to_json(a)["preprocessing"]["subrays"], "bin");
  EXPECT_EQ(parse_recon_config(to_json(a)).window.subrays, preprocessing::kSubraysPerBin);
  EXPECT_EQ(parse_recon_config(nlohmann::json{{"preprocessing", {{"subrays", 3}}}}).window.subrays, 3);
  EXPECT_EQ(ReconConfig{}.window.subrays, preprocessing::kSubraysPerBin);
  expect_preprocessing_refused("subrays", {"auto", 0, 17, 1.5}, "bin");
}

TEST(ReconConfig, RayWeightsAreUniformOrTransmission) {
  EXPECT_EQ(ReconConfig{}.ray_weights, preprocessing::RayWeights::uniform);
  const ReconConfig a = parse_recon_config(nlohmann::json{{"preprocessing", {{"weights", "transmission"}}}});
  EXPECT_EQ(a.ray_weights, preprocessing::RayWeights::transmission);
  EXPECT_EQ(to_json(a)["preprocessing"]["weights"], "transmission");
  EXPECT_EQ(parse_recon_config(to_json(a)).ray_weights, preprocessing::RayWeights::transmission);
  expect_preprocessing_refused("weights", {"poisson"}, "uniform, transmission");
  expect_preprocessing_refused("weights", {1}, "wrong type");
}

TEST(ReconConfig, CommandsOnTheScanGridRefuseARefinedGrid) {
  ReconConfig c;  // "auto", the default: the scan's grid there
  EXPECT_NO_THROW(require_scan_grid(c, "live"));
  c.grid_refinement = 1;
  EXPECT_NO_THROW(require_scan_grid(c, "live"));
  c.grid_refinement = 2;
  try {
    require_scan_grid(c, "live");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dxct live"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--refine"), std::string::npos) << e.what();
  }
}

TEST(ReconConfig, UnknownKeysAndValuesAreRefusedWithTheAllowedOnes) {
  try {
    parse_recon_config(nlohmann::json{{"categorical", {{"tv_wieght", 1.0}}}});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("tv_wieght"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("tv_weight"), std::string::npos);
  }
  EXPECT_THROW(parse_recon_config(nlohmann::json{{"categorical", {{"surrogate", "medain"}}}}),
               std::invalid_argument);
  EXPECT_THROW(parse_recon_config(nlohmann::json{{"categorical", {{"learning_rate", "fast"}}}}),
               std::invalid_argument);
  EXPECT_THROW(parse_recon_config(nlohmann::json{{"projector", "gpu"}}), std::invalid_argument);
  EXPECT_THROW(load_recon_config("/nonexistent/config.json"), std::invalid_argument);
}

// A count is a whole number that fits: 2.7, true and 2^32 are not taken
// as 2, 1 and 0, a negative seed is not 2^64 - 1.
TEST(ReconConfig, WholeNumbersAreRefusedWhenNotWholeOrOutOfRange) {
  auto message = [](const char* text) {
    try {
      parse_recon_config(nlohmann::json::parse(text));
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message(R"({"categorical": {"iterations": 2.7}})").find("must be a whole number, found 2.7"),
            std::string::npos);
  EXPECT_NE(message(R"({"preprocessing": {"crop": [0, 0, 2.5, 4]}})").find("must be a whole number"),
            std::string::npos);
  // A whole value written as a float is one.
  EXPECT_EQ(parse_recon_config(nlohmann::json::parse(R"({"categorical": {"iterations": 3e3}})")).categorical.iterations,
            3000);
  EXPECT_NE(message(R"({"categorical": {"iterations": true}})").find("categorical.iterations"), std::string::npos);
  EXPECT_NE(message(R"({"categorical": {"iterations": 4294967296}})").find("outside [-2147483648, 2147483647]"),
            std::string::npos);
  EXPECT_NE(message(R"({"categorical": {"seed": -1}})").find("categorical.seed' is -1, outside [0,"),
            std::string::npos);
  EXPECT_EQ(parse_recon_config(nlohmann::json::parse(R"({"categorical": {"iterations": 3000}})")).categorical.iterations,
            3000);
  try {
    load_recon_config(std::filesystem::temp_directory_path());
    ADD_FAILURE() << "a folder was read as a config";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("is a folder"), std::string::npos) << e.what();
  }
}

TEST(ReconConfig, ReadsEveryKey) {
  const auto c = parse_recon_config(nlohmann::json::parse(R"({
    "projector": "ray",
    "categorical": {"iterations": 7, "learning_rate": 0.1, "tv_weight": 0.5, "surrogate": "mode",
                    "optimizer": "sgd", "init": "uniform"},
    "sirt": {"iterations": 3}})"));
  EXPECT_EQ(c.projector, "ray");
  EXPECT_EQ(c.categorical.iterations, 7);
  EXPECT_EQ(c.categorical.surrogate, recon::Surrogate::mode);
  EXPECT_EQ(c.categorical.optimizer, recon::OptimizerKind::sgd);
  EXPECT_EQ(c.categorical.init, recon::InitKind::uniform);
  EXPECT_EQ(c.sirt.iterations, 3);
}

TEST(ReconConfig, ReadsOffsetsAndRefusesBadOnes) {
  const auto c = parse_recon_config(nlohmann::json::parse(R"({
    "categorical": {"offsets": {"enabled": true, "weight": 0.5, "sigma_per_mm": [0.001, 0.002],
                                "sigma_fraction": 0.3, "learning_rate": 0.05}}})"));
  const auto& o = c.categorical.offsets;
  EXPECT_TRUE(o.enabled);
  EXPECT_EQ(o.weight, 0.5);
  EXPECT_EQ(o.sigma_per_mm, (std::vector<double>{0.001, 0.002}));
  EXPECT_EQ(o.sigma_fraction, 0.3);
  EXPECT_EQ(o.learning_rate, 0.05);
  EXPECT_EQ(to_json(parse_recon_config(to_json(c))), to_json(c));
  EXPECT_FALSE(ReconConfig{}.categorical.offsets.enabled);
  auto message = [](const char* text) -> std::string {
    try {
      parse_recon_config(nlohmann::json::parse(text));
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(message(R"({"categorical": {"offsets": {"sigma": 1}}})").find("categorical.offsets.sigma'"),
            std::string::npos);
  EXPECT_NE(message(R"({"categorical": {"offsets": {"enabled": true, "weight": -1}}})").find("offsets.weight"),
            std::string::npos);
  EXPECT_NE(message(R"({"categorical": {"gradient": "surrogate", "offsets": {"enabled": true}}})")
                .find("gradient 'ideal'"),
            std::string::npos);
  // Off: bad values are not looked at (the section may be kept for later).
  EXPECT_EQ(message(R"({"categorical": {"offsets": {"enabled": false, "weight": -1}}})"), "");
}

}  // namespace
}  // namespace dxct::apps
