#include "preprocessing/flat_field.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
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

TEST(CorrectIntensity, ASaturatedFlatPixelIsSaturated) {
  // A flat clipped at the limit would make tau too low; a flat pixel that
  // reached it in one of its frames keeps the largest value in the mean.
  const std::vector<float> counts{500, 500}, dark{100, 100};
  const std::vector<float> flat{4000, reference_mean_pixel(3000 + 4000, 4000, 2, 4000)};
  EXPECT_EQ(flat[1], 4000.0f);
  EXPECT_EQ(reference_mean_pixel(3000 + 3900, 3900, 2, 4000), 3450.0f);
  std::vector<float> tau(2, -1), weight(2, -1);
  CorrectionOptions options;
  options.saturation_counts = 4000;
  const InvalidPixelCounts invalid =
      correct_intensity(counts.data(), dark.data(), flat.data(), 2, tau.data(), weight.data(), options);
  EXPECT_EQ(invalid.saturated, 2);
  EXPECT_EQ(weight[0], 0.0f);
  EXPECT_EQ(weight[1], 0.0f);
}

// A pixel whose open beam is a sliver above its dark (a dead pixel reading
// dark plus read noise) gives depths that are noise: below 1% of the
// detector's median open beam it is invalid like F - D <= 0.
TEST(CorrectIntensity, ANearlyDeadFlatPixelIsInvalid) {
  const std::vector<float> dark{100, 100, 100, 100, 100.2f};
  const std::vector<float> flat{1000, 1100, 1200, 90, 100.5f};  // open beams 900, 1000, 1100, <0, 0.3
  EXPECT_DOUBLE_EQ(open_beam_floor(dark.data(), flat.data(), 5), 0.01 * 1000);
  const std::vector<float> counts{500, 500, 500, 500, 101};
  std::vector<float> tau(5), weight(5);
  CorrectionOptions options;
  options.min_open_beam = open_beam_floor(dark.data(), flat.data(), 5);
  const InvalidPixelCounts invalid =
      correct_intensity(counts.data(), dark.data(), flat.data(), 5, tau.data(), weight.data(), options);
  EXPECT_EQ(invalid.non_positive, 2);
  EXPECT_EQ(weight[4], 0.0f);
  EXPECT_EQ(weight[0], 1.0f);
  EXPECT_EQ(open_beam_floor(dark.data(), dark.data(), 5), 0.0);  // no open beam anywhere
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

TEST(RayWeights, TransmissionWeightsAreTheTransmittedFraction) {
  // Half, a quarter and a hundredth of the open beam; the open beam; above
  // it (noise, capped at an open-beam ray's 1); zero counts (invalid).
  const std::vector<float> counts{600, 350, 110, 1100, 1300, 100};
  const std::vector<float> dark(6, 100), flat(6, 1100);
  std::vector<float> tau(6), weight(6);
  CorrectionOptions options;
  options.ray_weights = RayWeights::transmission;
  EXPECT_EQ(correct_intensity(counts.data(), dark.data(), flat.data(), 6, tau.data(), weight.data(), options)
                .non_positive,
            1);
  const std::vector<float> expected{0.5f, 0.25f, 0.01f, 1.0f, 1.0f, 0.0f};
  for (size_t p = 0; p < 6; ++p) EXPECT_NEAR(weight[p], expected[p], 1e-6) << "pixel " << p;
  // The depths do not change with the weights.
  std::vector<float> uniform_tau(6), uniform_weight(6);
  correct_intensity(counts.data(), dark.data(), flat.data(), 6, uniform_tau.data(), uniform_weight.data());
  EXPECT_EQ(tau, uniform_tau);
}

TEST(RayWeights, LogDataIsWeightedByItsDepths) {
  const std::vector<float> in{0.0f, 1.0f, -0.5f, kNaN, 30.0f};
  std::vector<float> tau(5), weight(5);
  CorrectionOptions options;
  options.ray_weights = RayWeights::transmission;
  mask_log(in.data(), in.size(), tau.data(), weight.data(), options);
  EXPECT_FLOAT_EQ(weight[0], 1.0f);
  EXPECT_NEAR(weight[1], std::exp(-1.0), 1e-7);
  EXPECT_FLOAT_EQ(weight[2], 1.0f);  // capped
  EXPECT_EQ(weight[3], 0.0f);        // invalid stays invalid
  EXPECT_GT(weight[4], 0.0f);        // tiny, finite and positive: still in the loss
  EXPECT_TRUE(std::isfinite(weight[4]));
  // Uniform leaves the weights as they are.
  std::vector<float> w{1.0f, 0.0f, 0.5f};
  const std::vector<float> t{2.0f, 2.0f, 2.0f};
  apply_ray_weights(RayWeights::uniform, t.data(), w.data(), 3);
  EXPECT_EQ(w, (std::vector<float>{1.0f, 0.0f, 0.5f}));
}

TEST(RayWeights, NamesRoundTripAndUnknownNamesAreRefused) {
  for (RayWeights w : {RayWeights::uniform, RayWeights::transmission}) {
    EXPECT_EQ(parse_ray_weights(to_string(w)), w);
  }
  try {
    parse_ray_weights("poisson");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'poisson'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("uniform, transmission"), std::string::npos) << e.what();
  }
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
