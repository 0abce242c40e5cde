#include "preprocessing/detector_window.h"

#include <cmath>

#include <gtest/gtest.h>

namespace dxct::preprocessing {
namespace {

using recon::ProjectionVector;

// Centre of detector pixel (i, j) per the scan format's convention.
std::array<double, 3> pixel_centre(const ProjectionVector& v, int64_t rows, int64_t cols, double i, double j) {
  std::array<double, 3> p{};
  for (int d = 0; d < 3; ++d) {
    p[d] = v[3 + d] + (j - 0.5 * (cols - 1)) * v[6 + d] + (i - 0.5 * (rows - 1)) * v[9 + d];
  }
  return p;
}

const ProjectionVector kCone{0, -100, 0, 3, 50, -2, 0.9, 0.1, 0, 0, 0.2, 1.1};

TEST(DetectorWindow, WindowedPixelsSitAtTheCentreOfTheirBlocks) {
  DetectorWindow w;
  w.row0 = 1;
  w.col0 = 3;
  w.rows = 7;   // 3 blocks of 2, one row dropped
  w.cols = 10;  // 5 blocks
  w.bin = 2;
  const auto size = windowed_size(w, 12, 16);
  EXPECT_EQ(size.rows, 3);
  EXPECT_EQ(size.cols, 5);
  const ProjectionVector nv = windowed_vector(w, 12, 16, kCone);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 5; ++j) {
      const auto now = pixel_centre(nv, 3, 5, i, j);
      const auto block = pixel_centre(kCone, 12, 16, 1 + 2 * i + 0.5, 3 + 2 * j + 0.5);
      for (int d = 0; d < 3; ++d) EXPECT_NEAR(now[d], block[d], 1e-12);
    }
}

TEST(DetectorWindow, BinningAveragesValidPixels) {
  DetectorWindow w;
  w.bin = 2;
  const std::vector<float> tau{1, 3, 5, 7, 2, 4};
  const std::vector<float> weights{1, 1, 1, 0, 0, 0};
  std::vector<float> t, wt;
  apply_window(w, 1, 6, tau, weights, t, wt);
  ASSERT_EQ(t.size(), 3u);
  EXPECT_FLOAT_EQ(t[0], 2.0f);
  EXPECT_FLOAT_EQ(wt[0], 1.0f);
  EXPECT_FLOAT_EQ(t[1], 5.0f);  // only the valid pixel counts...
  EXPECT_FLOAT_EQ(wt[1], 0.5f);  // ...with half the weight
  EXPECT_FLOAT_EQ(t[2], 0.0f);  // nothing valid: left out
  EXPECT_FLOAT_EQ(wt[2], 0.0f);
}

TEST(DetectorWindow, BinningAveragesDepthsWhateverTheirWeights) {
  // A block across an edge with transmission weights e^-tau: its tau is the
  // plain mean (the wider pixel's line integral), not pulled towards the
  // brighter pixel, and its weight the mean's inverse variance.
  DetectorWindow w;
  w.bin = 2;
  const std::vector<float> tau{0.1f, 4.02f, 1.0f, 1.0f};
  const std::vector<float> weights{std::exp(-0.1f), std::exp(-4.02f), 0.25f, 0.0f};
  std::vector<float> t, wt;
  apply_window(w, 1, 4, tau, weights, t, wt);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_NEAR(t[0], 2.06f, 1e-5);
  EXPECT_NEAR(wt[0], 4.0 / (2.0 * (std::exp(0.1) + std::exp(4.02))), 1e-6);
  EXPECT_FLOAT_EQ(t[1], 1.0f);
  EXPECT_FLOAT_EQ(wt[1], 0.125f);  // one valid pixel of two, weight 0.25: 1 / (2 * 4)
}

TEST(DetectorWindow, CropKeepsValuesAndRays) {
  DetectorWindow w;
  w.col0 = 2;
  w.cols = 3;
  std::vector<float> tau(8), weights(8, 1.0f), t, wt;
  for (int j = 0; j < 8; ++j) tau[j] = static_cast<float>(j);
  apply_window(w, 1, 8, tau, weights, t, wt);
  EXPECT_EQ(t, (std::vector<float>{2, 3, 4}));
  const ProjectionVector fan{0, -50, 0, 0, 30, 0, 1.5, 0, 0, 0, 0, 1};  // a fan2d vector
  const ProjectionVector nv = windowed_vector(w, 1, 8, fan);
  for (int j = 0; j < 3; ++j) {
    const auto now = pixel_centre(nv, 1, 3, 0, j), old = pixel_centre(fan, 1, 8, 0, 2 + j);
    for (int d = 0; d < 3; ++d) EXPECT_NEAR(now[d], old[d], 1e-12);
  }
  EXPECT_TRUE(DetectorWindow{}.is_identity());
  EXPECT_FALSE(w.is_identity());
}

TEST(DetectorWindow, RefusesWindowsThatDoNotFit) {
  DetectorWindow w;
  w.col0 = 10;
  w.cols = 600;
  EXPECT_THROW(windowed_size(w, 1, 560), std::invalid_argument);
  w = {};
  w.col0 = 560;
  EXPECT_THROW(windowed_size(w, 1, 560), std::invalid_argument);
  w = {};
  w.bin = 8;
  EXPECT_THROW(windowed_size(w, 1, 7), std::invalid_argument);
  w = {};
  w.rows = 2;
  EXPECT_THROW(windowed_size(w, 1, 7), std::invalid_argument);
  w = {};
  w.bin = -1;
  EXPECT_THROW(windowed_size(w, 4, 4), std::invalid_argument);
  w = {};
  w.bin = kAutoBin;  // must be resolved first
  EXPECT_THROW(windowed_size(w, 4, 4), std::logic_error);
  std::vector<float> t, wt;
  EXPECT_THROW(apply_window(DetectorWindow{}, 2, 2, {1, 2, 3}, {1, 1, 1}, t, wt), std::invalid_argument);
}

// The ingest benchmark's detector: 1024^2 pixels of 0.2 mm, source 500 mm
// and detector 300 mm from the axis (magnification 1.6).
const ProjectionVector kBenchCone{0, -500, 0, 0, 300, 0, 0.2, 0, 0, 0, 0, 0.2};

recon::VolumeGeometry cube(int64_t n, double voxel_mm) {
  recon::VolumeGeometry v;
  v.nz = v.ny = v.nx = n;
  v.vz_mm = v.vy_mm = v.vx_mm = voxel_mm;
  return v;
}

TEST(DetectorWindow, PixelWidthAtTheAxisDividesByTheMagnification) {
  using recon::GeometryType;
  EXPECT_NEAR(pixel_width_at_axis_mm(GeometryType::cone3d, 1024, kBenchCone), 0.125, 1e-12);
  EXPECT_NEAR(pixel_width_at_axis_mm(GeometryType::parallel3d, 1024, kBenchCone), 0.2, 1e-12);
  // 3D: the wider side; 2D (one row): v is not a pixel side.
  const ProjectionVector tall{0, -500, 0, 0, 300, 0, 0.2, 0, 0, 0, 0, 0.4};
  EXPECT_NEAR(pixel_width_at_axis_mm(GeometryType::cone3d, 8, tall), 0.25, 1e-12);
  EXPECT_NEAR(pixel_width_at_axis_mm(GeometryType::fan2d, 1, tall), 0.125, 1e-12);
}

TEST(DetectorWindow, SubraysAreTheBinFactorOrAsGiven) {
  DetectorWindow w;  // by default as many as the bin factor
  EXPECT_EQ(resolved_subrays(w), 1);
  w.bin = 4;
  EXPECT_EQ(resolved_subrays(w), 4);
  w.subrays = 1;  // the centre ray
  EXPECT_EQ(resolved_subrays(w), 1);
  w.subrays = kSubraysPerBin;
  w.bin = 8;
  EXPECT_EQ(resolved_subrays(w), kBinSubraysCap);
  w.subrays = 3;
  EXPECT_EQ(resolved_subrays(w), 3);
  w.bin = kAutoBin;
  EXPECT_THROW(resolved_subrays(w), std::logic_error);
}

TEST(DetectorWindow, AutoBinMakesPixelsAsWideAsVoxels) {
  using recon::GeometryType;
  DetectorWindow w;
  w.bin = kAutoBin;
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 1.0)).bin, 8);
  // Not exactly whole: the largest factor that stays within the voxel.
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 0.9)).bin, 7);
  // Pixels already a voxel wide, or wider: no binning.
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 0.125)).bin, 1);
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 0.05)).bin, 1);
  // The smallest voxel side counts, and the widest pixel over the views.
  recon::VolumeGeometry flat = cube(64, 1.0);
  flat.vz_mm = 0.5;
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, flat).bin, 4);
  ProjectionVector wide = kBenchCone;
  wide[6] = 0.4;
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone, wide}, cube(64, 1.0)).bin, 4);
  // At most the kept detector (after the crop) and 64.
  w.cols = 6;
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 1.0)).bin, 6);
  w.cols = 0;
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(8, 100.0)).bin, 64);
  // No geometry known: 1. A given factor is kept as it is.
  EXPECT_EQ(resolved_window(w, GeometryType::cone3d, 1024, 1024, {}, cube(64, 1.0)).bin, 1);
  DetectorWindow given;
  given.bin = 2;
  EXPECT_EQ(resolved_window(given, GeometryType::cone3d, 1024, 1024, {kBenchCone}, cube(64, 1.0)).bin, 2);
}

}  // namespace
}  // namespace dxct::preprocessing
