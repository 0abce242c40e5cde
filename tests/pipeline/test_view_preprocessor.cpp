#include "pipeline/view_preprocessor.h"

#include <cmath>

#include <gtest/gtest.h>

namespace dxct::pipeline {
namespace {

StoredFrame frame(StoredKind kind, int64_t index, float value, int type = CV_16U) {
  StoredFrame f;
  f.kind = kind;
  f.index = index;
  cv::Mat(2, 3, CV_32F, cv::Scalar(value)).convertTo(f.pixels, type);
  return f;
}

TEST(ViewPreprocessor, ProjectionsWaitForDarkAndFlat) {
  ViewPreprocessor p("intensity", 2, 3);
  EXPECT_TRUE(p.take(frame(StoredKind::projection, 0, 50)).empty());
  EXPECT_TRUE(p.take(frame(StoredKind::projection, 1, 30)).empty());
  EXPECT_TRUE(p.take(frame(StoredKind::dark, 0, 10)).empty());
  EXPECT_EQ(p.waiting(), 2u);
  const auto views = p.take(frame(StoredKind::flat, 0, 90));
  ASSERT_EQ(views.size(), 2u);
  EXPECT_EQ(p.waiting(), 0u);
  EXPECT_EQ(views[0].index, 0);
  EXPECT_NEAR(views[0].tau[4], -std::log(40.0 / 80.0), 1e-6);
  EXPECT_NEAR(views[1].tau[0], -std::log(20.0 / 80.0), 1e-6);
  EXPECT_FLOAT_EQ(views[1].weights[5], 1.0f);
}

TEST(ViewPreprocessor, AveragesCalibrationFrames) {
  ViewPreprocessor p("intensity", 2, 3);
  p.take(frame(StoredKind::dark, 0, 8));
  p.take(frame(StoredKind::dark, 1, 12));
  p.take(frame(StoredKind::flat, 0, 80));
  p.take(frame(StoredKind::flat, 1, 100));
  const auto views = p.take(frame(StoredKind::projection, 7, 50));
  ASSERT_EQ(views.size(), 1u);
  EXPECT_EQ(views[0].index, 7);
  EXPECT_NEAR(views[0].tau[2], -std::log(40.0 / 80.0), 1e-6);
}

TEST(ViewPreprocessor, MasksInvalidPixels) {
  ViewPreprocessor p("intensity", 2, 3);
  p.take(frame(StoredKind::dark, 0, 10));
  p.take(frame(StoredKind::flat, 0, 90));
  StoredFrame f = frame(StoredKind::projection, 0, 50);
  f.pixels.at<uint16_t>(0, 1) = 5;  // below the dark: no counts
  const auto views = p.take(f);
  ASSERT_EQ(views.size(), 1u);
  EXPECT_EQ(views[0].invalid.non_positive, 1);
  EXPECT_FLOAT_EQ(views[0].weights[1], 0.0f);
  EXPECT_FLOAT_EQ(views[0].tau[1], 0.0f);
}

TEST(ViewPreprocessor, AFlatSaturatedInOneFrameMasksItsPixel) {
  preprocessing::CorrectionOptions options;
  options.saturation_counts = 4000;
  ViewPreprocessor p("intensity", 2, 3, options);
  p.take(frame(StoredKind::dark, 0, 10));
  p.take(frame(StoredKind::flat, 0, 3000));
  StoredFrame clipped = frame(StoredKind::flat, 1, 3000);
  clipped.pixels.at<uint16_t>(1, 2) = 4000;
  p.take(clipped);
  const auto views = p.take(frame(StoredKind::projection, 0, 500));
  ASSERT_EQ(views.size(), 1u);
  EXPECT_EQ(views[0].invalid.saturated, 1);
  EXPECT_FLOAT_EQ(views[0].weights[5], 0.0f);
  EXPECT_FLOAT_EQ(views[0].weights[4], 1.0f);
  EXPECT_NEAR(views[0].tau[4], -std::log(490.0 / 2990.0), 1e-6);
}

TEST(ViewPreprocessor, ANearlyDeadFlatPixelIsMasked) {
  ViewPreprocessor p("intensity", 2, 3);
  p.take(frame(StoredKind::dark, 0, 10));
  StoredFrame flat = frame(StoredKind::flat, 0, 1010);
  flat.pixels.at<uint16_t>(0, 2) = 12;  // 2 counts of open beam: dead
  p.take(flat);
  const auto views = p.take(frame(StoredKind::projection, 0, 510));
  ASSERT_EQ(views.size(), 1u);
  EXPECT_EQ(views[0].invalid.non_positive, 1);
  EXPECT_FLOAT_EQ(views[0].weights[2], 0.0f);
  EXPECT_NEAR(views[0].tau[0], std::log(2.0), 1e-6);
}

TEST(ViewPreprocessor, LogDataNeedsNoCalibration) {
  ViewPreprocessor p("log", 2, 3);
  StoredFrame f = frame(StoredKind::projection, 3, 0.5f, CV_32F);
  f.pixels.at<float>(1, 2) = std::nanf("");
  const auto views = p.take(f);
  ASSERT_EQ(views.size(), 1u);
  EXPECT_FLOAT_EQ(views[0].tau[0], 0.5f);
  EXPECT_EQ(views[0].invalid.non_finite, 1);
  EXPECT_FLOAT_EQ(views[0].weights[5], 0.0f);
}

TEST(ViewPreprocessor, WeightsRaysByTransmissionBeforeTheWindow) {
  preprocessing::CorrectionOptions options;
  options.ray_weights = preprocessing::RayWeights::transmission;
  preprocessing::DetectorWindow window;
  window.bin = 3;  // 3 x 3 pixels to one
  ViewPreprocessor p("intensity", 3, 3, options, window);
  auto square = [](StoredKind kind, float value) {
    StoredFrame f;
    f.kind = kind;
    cv::Mat(3, 3, CV_32F, cv::Scalar(value)).convertTo(f.pixels, CV_16U);
    return f;
  };
  p.take(square(StoredKind::dark, 10));
  p.take(square(StoredKind::flat, 90));
  StoredFrame f = square(StoredKind::projection, 50);  // half the open beam
  f.pixels.at<uint16_t>(2, 2) = 30;                    // a quarter
  const auto views = p.take(f);
  ASSERT_EQ(views.size(), 1u);
  ASSERT_EQ(views[0].weights.size(), 1u);
  // The binned pixel's depth is the mean of its pixels' depths, and its
  // weight that mean's inverse variance from its pixels' transmissions,
  // 9 / (8 / 0.5 + 1 / 0.25) = 0.45 (not the transmission of its mean
  // depth, 0.463).
  EXPECT_NEAR(views[0].tau[0], 10.0 * std::log(2.0) / 9.0, 1e-6);
  EXPECT_NEAR(views[0].weights[0], 0.45, 1e-6);

  ViewPreprocessor log("log", 2, 3, options);
  const auto log_views = log.take(frame(StoredKind::projection, 1, 2.0f, CV_32F));
  ASSERT_EQ(log_views.size(), 1u);
  EXPECT_NEAR(log_views[0].weights[4], std::exp(-2.0), 1e-7);
}

TEST(ViewPreprocessor, RefusesWrongSizesAndKinds) {
  EXPECT_THROW(ViewPreprocessor("counts", 2, 3), std::invalid_argument);
  ViewPreprocessor p("log", 3, 3);
  EXPECT_THROW(p.take(frame(StoredKind::projection, 0, 1.0f, CV_32F)), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::pipeline
