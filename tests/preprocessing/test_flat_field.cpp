#include "preprocessing/flat_field.h"

#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

namespace dxct::preprocessing {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

TEST(CorrectIntensity, MatchesMinusLogFormula) {
  const std::vector<float> counts{600, 350, 110, 1000};
  const std::vector<float> dark{100, 100, 100, 100};
  const std::vector<float> flat{1100, 1100, 1100, 1100};
  std::vector<float> tau(4), weight(4);
  InvalidPixelCounts invalid = correct_intensity(
      counts.data(), dark.data(), flat.data(), 4, tau.data(), weight.data());
  EXPECT_EQ(invalid.total(), 0);
  for (size_t p = 0; p < 4; ++p) {
    const double expected =
        -std::log((counts[p] - dark[p]) / double(flat[p] - dark[p]));
    EXPECT_NEAR(tau[p], expected, 1e-6) << "pixel " << p;
    EXPECT_EQ(weight[p], 1.0f);
  }
  EXPECT_NEAR(tau[0], std::log(2.0), 1e-6);  // half the open beam
}

TEST(CorrectIntensity, OpenBeamIsZeroDepthAndExtraCountsNegative) {
  const float counts[2] = {500, 900}, dark[2] = {0, 0}, flat[2] = {500, 450};
  float tau[2], weight[2];
  correct_intensity(counts, dark, flat, 2, tau, weight);
  EXPECT_FLOAT_EQ(tau[0], 0.0f);
  EXPECT_NEAR(tau[1], -std::log(2.0), 1e-6);  // noise above flat stays valid
  EXPECT_EQ(weight[1], 1.0f);
}

TEST(CorrectIntensity, InvalidPixelsGetZeroWeightAndAreCounted) {
  // 0: NaN count, 1: inf flat, 2: zero counts after dark, 3: negative,
  // 4: dead flat (F == D), 5: saturated, 6: valid.
  const std::vector<float> counts{kNaN, 500, 100, 50, 500, 4000, 500};
  const std::vector<float> dark{100, 100, 100, 100, 100, 100, 100};
  const std::vector<float> flat{1000, kInf, 1000, 1000, 100, 1000, 1000};
  std::vector<float> tau(7, -1), weight(7, -1);
  CorrectionOptions options;
  options.saturation_counts = 4000;
  InvalidPixelCounts invalid =
      correct_intensity(counts.data(), dark.data(), flat.data(), 7,
                        tau.data(), weight.data(), options);
  EXPECT_EQ(invalid.non_finite, 2);
  EXPECT_EQ(invalid.non_positive, 3);
  EXPECT_EQ(invalid.saturated, 1);
  EXPECT_EQ(invalid.total(), 6);
  for (size_t p = 0; p < 6; ++p) {
    EXPECT_EQ(weight[p], 0.0f) << "pixel " << p;
    EXPECT_EQ(tau[p], 0.0f) << "pixel " << p;
  }
  EXPECT_EQ(weight[6], 1.0f);
  EXPECT_NEAR(tau[6], -std::log(400.0 / 900.0), 1e-6);
}

TEST(CorrectIntensity, SaturationDisabledByDefault) {
  const float counts[1] = {65535}, dark[1] = {0}, flat[1] = {65535};
  float tau[1], weight[1];
  EXPECT_EQ(correct_intensity(counts, dark, flat, 1, tau, weight).total(), 0);
  EXPECT_EQ(weight[0], 1.0f);
}

TEST(MaskLog, CopiesFiniteAndMasksNonFinite) {
  const std::vector<float> in{0.5f, kNaN, -0.25f, kInf, -kInf, 3.0f};
  std::vector<float> tau(6, -1), weight(6, -1);
  InvalidPixelCounts invalid =
      mask_log(in.data(), in.size(), tau.data(), weight.data());
  EXPECT_EQ(invalid.non_finite, 3);
  EXPECT_EQ(invalid.non_positive, 0);
  EXPECT_EQ(invalid.total(), 3);
  const std::vector<float> expected_tau{0.5f, 0, -0.25f, 0, 0, 3.0f};
  const std::vector<float> expected_weight{1, 0, 1, 0, 0, 1};
  EXPECT_EQ(tau, expected_tau);
  EXPECT_EQ(weight, expected_weight);
}

TEST(MaskLog, InPlaceIsAllowed) {
  std::vector<float> data{1.0f, kNaN};
  std::vector<float> weight(2);
  mask_log(data.data(), 2, data.data(), weight.data());
  EXPECT_EQ(data[0], 1.0f);
  EXPECT_EQ(data[1], 0.0f);
}

TEST(InvalidPixelCounts, Accumulates) {
  InvalidPixelCounts a{1, 2, 3}, b{10, 20, 30};
  a += b;
  EXPECT_EQ(a.non_finite, 11);
  EXPECT_EQ(a.non_positive, 22);
  EXPECT_EQ(a.saturated, 33);
  EXPECT_EQ(a.total(), 66);
}

}  // namespace
}  // namespace dxct::preprocessing
