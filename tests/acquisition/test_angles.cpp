// Tests for acquisition/simulation/angles.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "acquisition/simulation/angles.h"

namespace dxct::acquisition {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;

TEST(GoldenRatioAngles, FirstValuesAndRange) {
  const double phi = (std::sqrt(5.0) - 1.0) / 2.0;
  const auto a = golden_ratio_angles(500);
  ASSERT_EQ(a.size(), 500u);
  EXPECT_DOUBLE_EQ(a[0], 0.0);
  EXPECT_NEAR(a[1], phi * kTwoPi, 1e-12);
  EXPECT_NEAR(a[2], (2.0 * phi - 1.0) * kTwoPi, 1e-12);
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_GE(a[k], 0.0);
    EXPECT_LT(a[k], kTwoPi);
    const double t = static_cast<double>(k) * phi;
    EXPECT_NEAR(a[k], (t - std::floor(t)) * kTwoPi, 1e-9) << k;
  }
  EXPECT_EQ(golden_ratio_angles(1), std::vector<double>{0.0});
}

TEST(GoldenRatioAngles, AllDistinct) {
  auto a = golden_ratio_angles(2000);
  std::sort(a.begin(), a.end());
  for (size_t k = 1; k < a.size(); ++k) EXPECT_GT(a[k] - a[k - 1], 1e-6);
}

// Each new angle falls in a largest gap (on the circle) left by the earlier
// ones, and gaps take at most three lengths (three-gap theorem).
TEST(GoldenRatioAngles, EachNewAngleFallsInALargestGap) {
  const auto a = golden_ratio_angles(300);
  for (size_t n = 1; n < a.size(); ++n) {
    std::vector<double> earlier(a.begin(), a.begin() + static_cast<long>(n));
    std::sort(earlier.begin(), earlier.end());
    double largest = 0.0, hit = -1.0;
    std::vector<double> lengths;
    for (size_t k = 0; k < earlier.size(); ++k) {
      const double lo = earlier[k];
      const double hi =
          k + 1 < earlier.size() ? earlier[k + 1] : earlier[0] + kTwoPi;
      const double gap = hi - lo;
      lengths.push_back(gap);
      largest = std::max(largest, gap);
      double x = a[n];
      if (x < lo) x += kTwoPi;
      if (x > lo && x < hi) hit = gap;
    }
    ASSERT_GT(hit, 0.0) << "angle " << n << " repeats an earlier one";
    EXPECT_NEAR(hit, largest, 1e-9 * kTwoPi) << "angle " << n;
    std::sort(lengths.begin(), lengths.end());
    int distinct = 1;
    for (size_t k = 1; k < lengths.size(); ++k) {
      distinct += lengths[k] - lengths[k - 1] > 1e-9;
    }
    EXPECT_LE(distinct, 3) << "after " << n << " angles";
  }
}

TEST(GoldenRatioAngles, RejectsNonPositiveCount) {
  EXPECT_THROW(golden_ratio_angles(0), std::invalid_argument);
  EXPECT_THROW(golden_ratio_angles(-3), std::invalid_argument);
}

TEST(UniformArcAngles, EvenSpacingOverHalfOpenArc) {
  const double start = 0.25;
  const auto a = uniform_arc_angles(8, kPi, start);
  ASSERT_EQ(a.size(), 8u);
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_NEAR(a[k], start + static_cast<double>(k) * kPi / 8.0, 1e-15);
  }
  for (size_t k = 1; k < a.size(); ++k) {
    EXPECT_NEAR(a[k] - a[k - 1], kPi / 8.0, 1e-12);
  }
  EXPECT_LT(a.back(), start + kPi);
  EXPECT_EQ(uniform_arc_angles(1, kTwoPi), std::vector<double>{0.0});
  // Full circle: the wrap-around gap equals the others.
  const auto full = uniform_arc_angles(12, kTwoPi);
  EXPECT_NEAR(kTwoPi - full.back(), full[1] - full[0], 1e-12);
}

TEST(UniformArcAngles, RejectsBadArguments) {
  EXPECT_THROW(uniform_arc_angles(0, kPi), std::invalid_argument);
  EXPECT_THROW(uniform_arc_angles(4, 0.0), std::invalid_argument);
  EXPECT_THROW(uniform_arc_angles(4, -1.0), std::invalid_argument);
  EXPECT_THROW(uniform_arc_angles(4, std::numeric_limits<double>::quiet_NaN()),
               std::invalid_argument);
  EXPECT_THROW(
      uniform_arc_angles(4, kPi, std::numeric_limits<double>::infinity()),
      std::invalid_argument);
}

}  // namespace
}  // namespace dxct::acquisition
