// MCC: hand-computed cases, perfect, inverted and constant segmentations.
#include "recon/metrics/mcc.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

namespace dxct::recon {
namespace {

TEST(Mcc, HandComputedCounts) {
  // truth:     1 1 1 0 0 0 0 0
  // predicted: 1 1 0 1 0 0 0 0  -> TP 2, FN 1, FP 1, TN 4
  const std::vector<uint8_t> t{1, 1, 1, 0, 0, 0, 0, 0}, p{1, 1, 0, 1, 0, 0, 0, 0};
  const auto c = binary_counts(p, t);
  EXPECT_EQ(c.tp, 2);
  EXPECT_EQ(c.fn, 1);
  EXPECT_EQ(c.fp, 1);
  EXPECT_EQ(c.tn, 4);
  EXPECT_NEAR(matthews_correlation(p, t), (2.0 * 4 - 1.0 * 1) / std::sqrt(3.0 * 3 * 5 * 5), 1e-12);
}

TEST(Mcc, PerfectInvertedAndConstant) {
  const std::vector<uint8_t> t{1, 0, 1, 0, 0, 1};
  EXPECT_DOUBLE_EQ(matthews_correlation(t, t), 1.0);
  std::vector<uint8_t> inv(t.size());
  for (size_t i = 0; i < t.size(); ++i) inv[i] = t[i] ? 0 : 1;
  EXPECT_DOUBLE_EQ(matthews_correlation(inv, t), -1.0);
  EXPECT_DOUBLE_EQ(matthews_correlation(std::vector<uint8_t>(6, 0), t), 0.0);
  // Any non-zero label is the object.
  const std::vector<uint8_t> two{2, 0, 7, 0, 0, 1};
  EXPECT_DOUBLE_EQ(matthews_correlation(two, t), 1.0);
}

TEST(Mcc, RefusesSizeMismatch) {
  EXPECT_THROW(binary_counts({1, 0}, {1}), std::invalid_argument);
  EXPECT_THROW(binary_counts({}, {}), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
