// Tests for recon/metrics/metrics.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "recon/metrics/metrics.h"

namespace dxct::recon {
namespace {

// truth : 0 0 1 1 2 2 0 1
// pred  : 0 1 1 1 2 0 0 2
// correct at 0, 2, 3, 4, 6 -> accuracy 5/8.
// class 0: pred {0,5,6}, truth {0,1,6}: 2 / 4.  class 1: pred {1,2,3},
// truth {2,3,7}: 2 / 4.  class 2: pred {4,7}, truth {4,5}: 1 / 3.
// mean IoU (1/2 + 1/2 + 1/3) / 3 = 4/9.  object (truth != 0) = 5 voxels,
// 3 wrong -> rNMP 3/5.
const std::vector<uint8_t> kTruth = {0, 0, 1, 1, 2, 2, 0, 1};
const std::vector<uint8_t> kPred = {0, 1, 1, 1, 2, 0, 0, 2};

TEST(ScoreSegmentation, HandComputedExample) {
  const auto s = score_segmentation(kPred, kTruth, 3);
  EXPECT_DOUBLE_EQ(s.accuracy, 5.0 / 8.0);
  ASSERT_EQ(s.iou_per_class.size(), 3u);
  EXPECT_DOUBLE_EQ(s.iou_per_class[0], 0.5);
  EXPECT_DOUBLE_EQ(s.iou_per_class[1], 0.5);
  EXPECT_DOUBLE_EQ(s.iou_per_class[2], 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.mean_iou, 4.0 / 9.0);
  EXPECT_DOUBLE_EQ(s.rnmp, 3.0 / 5.0);
}

TEST(ScoreSegmentation, AbsentClassIsNaNAndLeftOutOfTheMean) {
  const auto s = score_segmentation(kPred, kTruth, 5);
  ASSERT_EQ(s.iou_per_class.size(), 5u);
  EXPECT_TRUE(std::isnan(s.iou_per_class[3]));
  EXPECT_TRUE(std::isnan(s.iou_per_class[4]));
  EXPECT_DOUBLE_EQ(s.mean_iou, 4.0 / 9.0);
}

TEST(ScoreSegmentation, ClassOnlyPredictedCountsAsZero) {
  // truth 0 0 1 1, pred 0 0 1 2: class 2 only predicted -> IoU 0.
  // class 0: 1, class 1: 1/2, class 2: 0 -> mean 1/2. rNMP 1/2.
  const auto s = score_segmentation({0, 0, 1, 2}, {0, 0, 1, 1}, 3);
  EXPECT_DOUBLE_EQ(s.iou_per_class[2], 0.0);
  EXPECT_DOUBLE_EQ(s.mean_iou, 0.5);
  EXPECT_DOUBLE_EQ(s.accuracy, 0.75);
  EXPECT_DOUBLE_EQ(s.rnmp, 0.5);
}

TEST(ScoreSegmentation, PerfectPrediction) {
  const auto s = score_segmentation(kTruth, kTruth, 3);
  EXPECT_DOUBLE_EQ(s.accuracy, 1.0);
  EXPECT_DOUBLE_EQ(s.mean_iou, 1.0);
  EXPECT_DOUBLE_EQ(s.rnmp, 0.0);
}

TEST(ScoreSegmentation, NoObjectDividesByAllVoxels) {
  // truth all air; 1 of 4 wrong -> rNMP 1/4.
  const auto s = score_segmentation({0, 0, 3, 0}, {0, 0, 0, 0}, 4);
  EXPECT_DOUBLE_EQ(s.rnmp, 0.25);
  EXPECT_DOUBLE_EQ(s.accuracy, 0.75);
  EXPECT_DOUBLE_EQ(s.iou_per_class[0], 0.75);
  EXPECT_DOUBLE_EQ(s.iou_per_class[3], 0.0);
  EXPECT_DOUBLE_EQ(s.mean_iou, 0.375);
}

TEST(ScoreSegmentation, RejectsMismatchedOrEmptyInputs) {
  EXPECT_THROW(score_segmentation({0, 1}, {0, 1, 1}, 2), std::invalid_argument);
  EXPECT_THROW(score_segmentation({}, {}, 2), std::invalid_argument);
  try {
    score_segmentation({0, 1}, {0, 1, 1}, 2);
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("2"), std::string::npos) << what;
    EXPECT_NE(what.find("3"), std::string::npos) << what;
  }
}

TEST(ScoreSegmentation, RejectsLabelsOutsideMaterialCount) {
  EXPECT_THROW(score_segmentation({0, 3}, {0, 1}, 3), std::invalid_argument);
  EXPECT_THROW(score_segmentation({0, 1}, {0, 5}, 3), std::invalid_argument);
  EXPECT_THROW(score_segmentation({0, 0}, {0, 0}, 0), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
