// The beam-hardening polynomial: exact recovery of a known polynomial,
// weights, non-finite values and refusals.
#include "preprocessing/beam_hardening.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

namespace dxct::preprocessing {
namespace {

TEST(BeamHardening, LinearizeEvaluatesThePolynomialWithoutConstant) {
  std::vector<float> tau{0.0f, 1.0f, 2.0f, -0.01f, std::numeric_limits<float>::quiet_NaN()};
  linearize_beam_hardening(tau.data(), tau.size(), {1.0, 0.5, 0.25});
  EXPECT_FLOAT_EQ(tau[0], 0.0f);
  EXPECT_FLOAT_EQ(tau[1], 1.75f);
  EXPECT_FLOAT_EQ(tau[2], 2.0f + 2.0f + 2.0f);
  EXPECT_NEAR(tau[3], -0.01 + 0.5e-4 - 0.25e-6, 1e-8);  // negative depths pass through
  EXPECT_TRUE(std::isnan(tau[4]));
  std::vector<float> same{1.5f};
  linearize_beam_hardening(same.data(), 1, {});
  EXPECT_FLOAT_EQ(same[0], 1.5f);
}

// Beyond the depths it was fitted on the linearization is the polynomial's
// tangent there: f(1) = 1.75, f'(1) = 1 + 2 * 0.5 + 3 * 0.25 = 2.75.
TEST(BeamHardening, BeyondTauMaxItGoesOnAsTheTangent) {
  std::vector<float> tau{0.5f, 1.0f, 3.0f};
  linearize_beam_hardening(tau.data(), tau.size(), {1.0, 0.5, 0.25}, 1.0);
  EXPECT_FLOAT_EQ(tau[0], 0.5f + 0.125f + 0.03125f);  // inside: the polynomial
  EXPECT_FLOAT_EQ(tau[1], 1.75f);
  EXPECT_FLOAT_EQ(tau[2], 1.75f + 2.75f * 2.0f);  // not 3 + 4.5 + 6.75
  EXPECT_DOUBLE_EQ(beam_hardening_slope({1.0, 0.5, 0.25}, 1.0), 2.75);
  EXPECT_DOUBLE_EQ(beam_hardening_slope({1.0, 0.5, 0.25}, 0.0), 1.0);
}

TEST(BeamHardening, FitRecoversAKnownPolynomial) {
  // Measured depths saturate like a polychromatic beam; the target is the
  // linear model. target = 1.1 t + 0.3 t^2 - 0.02 t^3 exactly.
  std::vector<float> measured, target, weights;
  for (int i = 0; i <= 200; ++i) {
    const double t = -0.01 + 2.3 * i / 200.0;
    measured.push_back(static_cast<float>(t));
    target.push_back(static_cast<float>(1.1 * t + 0.3 * t * t - 0.02 * t * t * t));
    weights.push_back(1.0f);
  }
  // An outlier with weight 0 and a NaN must not matter.
  measured.push_back(1.0f);
  target.push_back(100.0f);
  weights.push_back(0.0f);
  measured.push_back(std::numeric_limits<float>::quiet_NaN());
  target.push_back(1.0f);
  weights.push_back(1.0f);
  const auto c = fit_beam_hardening(measured.data(), target.data(), weights.data(), measured.size(), 3);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_NEAR(c[0], 1.1, 1e-4);
  EXPECT_NEAR(c[1], 0.3, 1e-4);
  EXPECT_NEAR(c[2], -0.02, 1e-4);
  const auto lin = fit_beam_hardening(measured.data(), measured.data(), nullptr, 201, 1);
  EXPECT_NEAR(lin[0], 1.0, 1e-9);
}

TEST(BeamHardening, FitRefusesBadInput) {
  std::vector<float> t{1.0f, 2.0f, 3.0f};
  EXPECT_THROW(fit_beam_hardening(t.data(), t.data(), nullptr, 3, 0), std::invalid_argument);
  EXPECT_THROW(fit_beam_hardening(t.data(), t.data(), nullptr, 3, 9), std::invalid_argument);
  EXPECT_THROW(fit_beam_hardening(t.data(), t.data(), nullptr, 3, 2), std::invalid_argument);
  std::vector<float> zeros(10, 0.0f);
  EXPECT_THROW(fit_beam_hardening(zeros.data(), zeros.data(), nullptr, 10, 1), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::preprocessing
