// The 1D Gaussian mixture of calibrate-image: known components are
// recovered from samples; BIC prefers the true number of components.
#include "apps/dxct/value_mixture.h"

#include <random>
#include <stdexcept>

#include <gtest/gtest.h>

namespace dxct::apps {
namespace {

std::vector<float> three_classes(int n) {
  std::mt19937 rng(7);
  std::normal_distribution<float> air(0.0f, 0.001f), plastic(0.028f, 0.001f), gel(0.040f, 0.0012f);
  std::vector<float> v;
  for (int i = 0; i < n; ++i) {
    v.push_back(air(rng));
    if (i % 4 == 0) v.push_back(plastic(rng));
    v.push_back(gel(rng));
  }
  return v;
}

TEST(ValueMixture, RecoversMeansWeightsAndSpreads) {
  const auto fit = fit_value_mixture(three_classes(4000), 3);
  ASSERT_EQ(fit.components.size(), 3u);
  EXPECT_NEAR(fit.components[0].mean, 0.0, 1e-4);
  EXPECT_NEAR(fit.components[1].mean, 0.028, 1e-4);
  EXPECT_NEAR(fit.components[2].mean, 0.040, 1e-4);
  EXPECT_NEAR(fit.components[1].weight, 1.0 / 9, 0.01);
  EXPECT_NEAR(fit.components[2].sd, 0.0012, 1e-4);
}

TEST(ValueMixture, BicPrefersTheTrueCount) {
  const auto v = three_classes(2000);
  const double b2 = fit_value_mixture(v, 2).bic, b3 = fit_value_mixture(v, 3).bic;
  EXPECT_LT(b3, b2);
  EXPECT_LT(b3, fit_value_mixture(v, 5).bic + 50.0);  // more components gain almost nothing
}

TEST(ValueMixture, RefusesBadArguments) {
  EXPECT_THROW(fit_value_mixture({1.0f, 2.0f}, 0), std::invalid_argument);
  EXPECT_THROW(fit_value_mixture({1.0f, 2.0f}, 1), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::apps
