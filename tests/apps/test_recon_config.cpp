#include "apps/dxct/recon_config.h"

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

}  // namespace
}  // namespace dxct::apps
