// recon/geometry/label_grid.h: refined grids and block-majority downsampling.
#include <gtest/gtest.h>

#include <cstdint>
#include <stdexcept>
#include <vector>

#include "recon/geometry/label_grid.h"

namespace dxct::recon {
namespace {

TEST(RefinedVolume, SplitsEveryVoxelAndKeepsTheExtent) {
  VolumeGeometry v;
  v.ny = 3;
  v.nx = 5;
  v.vy_mm = 0.5;
  v.vx_mm = 2.0;
  const VolumeGeometry f = refined_volume(v, 2);
  EXPECT_EQ(f.nz, 1);  // 2D stays 2D
  EXPECT_EQ(f.ny, 6);
  EXPECT_EQ(f.nx, 10);
  EXPECT_DOUBLE_EQ(f.ny * f.vy_mm, v.ny * v.vy_mm);
  EXPECT_DOUBLE_EQ(f.nx * f.vx_mm, v.nx * v.vx_mm);
  v.nz = 4;
  v.vz_mm = 1.5;
  const VolumeGeometry g = refined_volume(v, 3);
  EXPECT_EQ(g.nz, 12);
  EXPECT_DOUBLE_EQ(g.vz_mm, 0.5);
  EXPECT_EQ(refined_volume(v, 1).nx, v.nx);
  EXPECT_THROW(refined_volume(v, 0), std::invalid_argument);
}

TEST(DownsampleLabels, MajorityWithTiesToLowestLabel) {
  // 4 x 4 image, factor 2. Blocks (top-left, top-right, bottom-left,
  // bottom-right): {1,1,1,2} -> 1, {3,3,0,0} tie -> 0, {5,4,4,5} tie -> 4,
  // {2,7,7,7} -> 7.
  const std::vector<uint8_t> image = {
      1, 1, 3, 3,  //
      1, 2, 0, 0,  //
      5, 4, 2, 7,  //
      4, 5, 7, 7,  //
  };
  const auto out = downsample_labels(image, 1, 4, 4, 2);
  EXPECT_EQ(out, (std::vector<uint8_t>{1, 0, 4, 7}));
}

TEST(DownsampleLabels, ThreeDimensionalBlocks) {
  // 2 x 2 x 4 volume, factor 2: two 2x2x2 blocks.
  // Block 0 (columns 0-1): labels 6 x5, 2 x3 -> 6.
  // Block 1 (columns 2-3): labels 1 x4, 3 x4 -> tie -> 1.
  const std::vector<uint8_t> vol = {
      6, 6, 1, 3,  // k0 i0
      6, 2, 3, 1,  // k0 i1
      2, 6, 1, 3,  // k1 i0
      6, 2, 3, 1,  // k1 i1
  };
  EXPECT_EQ(downsample_labels(vol, 2, 2, 4, 2), (std::vector<uint8_t>{6, 1}));
}

TEST(DownsampleLabels, FactorOneIsIdentityAndUniformStaysUniform) {
  const std::vector<uint8_t> image = {0, 1, 2, 3, 4, 5};
  EXPECT_EQ(downsample_labels(image, 1, 2, 3, 1), image);
  const std::vector<uint8_t> uniform(3 * 6 * 9, 4);
  EXPECT_EQ(downsample_labels(uniform, 3, 6, 9, 3),
            std::vector<uint8_t>(1 * 2 * 3, 4));
}

TEST(DownsampleLabels, RejectsBadShapes) {
  const std::vector<uint8_t> image(16, 0);
  EXPECT_THROW(downsample_labels(image, 1, 4, 5, 2), std::invalid_argument);
  EXPECT_THROW(downsample_labels(image, 1, 4, 4, 0), std::invalid_argument);
  EXPECT_THROW(downsample_labels(image, 1, 4, 4, 3), std::invalid_argument);
  EXPECT_THROW(downsample_labels(image, 0, 4, 4, 2), std::invalid_argument);
  EXPECT_THROW(
      downsample_labels(std::vector<uint8_t>(3 * 4 * 4, 0), 3, 4, 4, 2),
      std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
