// dxct calibrate-image end to end on small CIL ImageData files written with
// libhdf5: the mixture's means become the materials' mu, and the BIC
// comparison skips the component counts that the disc's pixels cannot
// support instead of failing.
#include <cmath>
#include <fstream>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/real_data_commands.h"
#include "storage/scan_folder.h"
#include "tests/support/nexus_writer.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kN = 40;
constexpr double kVoxelMm = 0.1;
constexpr double kGel = 0.02;

class CalibrateImage : public test_support::TempDirTest {
 protected:
  // Air on the left half, gel on the right, each with noise of sd 0.001 / mm.
  void SetUp() override {
    TempDirTest::SetUp();
    std::mt19937 rng(3);
    std::normal_distribution<float> noise(0.0f, 0.001f);
    std::vector<float> v;
    for (int64_t i = 0; i < kN; ++i)
      for (int64_t j = 0; j < kN; ++j) v.push_back((j >= kN / 2 ? static_cast<float>(kGel) : 0.0f) + noise(rng));
    command_.image = dir_ / "fbp.nxs";
    test_support::write_nexus_image(command_.image, kN, kN, kVoxelMm, v);
    command_.names = {"air", "gel"};
    command_.out = dir_ / "materials.json";
  }

  nlohmann::json bic() const {
    std::ifstream in(command_.out);
    return nlohmann::json::parse(in)["calibration"]["bic_by_components"];
  }

  CalibrateImageCommand command_;
};

TEST_F(CalibrateImage, TheComponentsMeansAreTheMaterials) {
  run_calibrate_image(command_);
  const auto file = storage::read_material_file(command_.out);
  ASSERT_EQ(file.materials.size(), 2u);
  EXPECT_EQ(file.materials[1].name, "gel");
  EXPECT_NEAR(file.materials[0].mu_per_mm, 0.0, 2e-4);
  EXPECT_NEAR(file.materials[1].mu_per_mm, kGel, 2e-4);
  const nlohmann::json b = bic();
  for (int m = 1; m <= 5; ++m) ASSERT_TRUE(b[std::to_string(m)].is_number()) << m;
  EXPECT_LT(b["2"].get<double>(), b["1"].get<double>());
}

// Within 0.27 mm of the centre lie 24 pixels: enough for the two components
// asked for (10 each), too few to compare 3, 4 or 5.
TEST_F(CalibrateImage, ASmallDiscSkipsTheCountsItsPixelsCannotSupport) {
  command_.radius_mm = 0.27;
  run_calibrate_image(command_);
  const nlohmann::json b = bic();
  EXPECT_TRUE(b["1"].is_number());
  EXPECT_TRUE(b["2"].is_number());
  for (const char* m : {"3", "4", "5"}) EXPECT_TRUE(b[m].is_null()) << m << ": " << b.dump();
  EXPECT_EQ(nlohmann::json::parse(std::ifstream(command_.out))["calibration"]["pixels"], 24);
}

TEST_F(CalibrateImage, TooFewPixelsForTheMaterialsIsRefused) {
  command_.radius_mm = 0.27;
  command_.names = {"air", "plastic", "gel"};
  EXPECT_THROW(run_calibrate_image(command_), std::invalid_argument);
  EXPECT_FALSE(fs::exists(command_.out));
}

}  // namespace
}  // namespace dxct::apps
