// The preprocessing stage's per-frame work: dark/flat averaging, correction,
// -log and invalid-pixel masking (preprocessing/flat_field.h), then the
// optional crop and binning (preprocessing/detector_window.h), turning each
// stored projection into one view of optical depths and weights.
//
// Intensity projections that arrive before any dark and flat frame wait in
// the preprocessor until both exist. Dark and flat frames are averaged over
// every frame received so far; a projection is corrected with the averages
// of the moment it is taken in (scanners send calibration frames first).
// Single-threaded: owned by the preprocessing thread.
// Tests: tests/pipeline/test_view_preprocessor.cpp.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "pipeline/stored_frame.h"
#include "preprocessing/detector_window.h"
#include "preprocessing/flat_field.h"

namespace dxct::pipeline {

struct PreparedView {
  int64_t index = 0;
  recon::ProjectionVector vector{};
  std::vector<float> tau;      // rows * cols optical depths (after the window)
  std::vector<float> weights;  // 0 marks an invalid pixel
  preprocessing::InvalidPixelCounts invalid;
  Clock::time_point stored{};
};

class ViewPreprocessor {
 public:
  // data_kind "log" or "intensity"; saturation as in the scan header, and
  // the rays' weights (options.ray_weights, for both kinds).
  // rows x cols: the detector as received; the views have the window's size.
  ViewPreprocessor(std::string data_kind, int64_t rows, int64_t cols,
                   preprocessing::CorrectionOptions options = {},
                   preprocessing::DetectorWindow window = {});

  // Takes a frame in; returns the views that became ready (the projection
  // itself, or projections that waited for calibration frames).
  std::vector<PreparedView> take(const StoredFrame& frame);
  size_t waiting() const { return waiting_.size(); }
  // Replaces the window while no projection has been prepared yet (an auto
  // bin resolved from the first projection's geometry); throws
  // std::logic_error after that (every view of a scan has one window) and
  // std::invalid_argument when it does not fit the detector.
  void set_window(preprocessing::DetectorWindow window);

 private:
  PreparedView prepare(const StoredFrame& frame);
  bool calibrated() const;
  static void add_to(std::map<int64_t, cv::Mat>& frames, const StoredFrame& frame);
  std::vector<float> average(const std::map<int64_t, cv::Mat>& frames) const;

  std::string data_kind_;
  int64_t rows_, cols_;
  preprocessing::CorrectionOptions options_;
  preprocessing::DetectorWindow window_;
  std::map<int64_t, cv::Mat> darks_, flats_;
  std::vector<float> dark_mean_, flat_mean_;
  std::vector<StoredFrame> waiting_;
  // Reused from frame to frame (a 1024^2 view is 4 MB each): the counts as
  // float and, when a window applies, the full-size tau and weights before
  // it. With fresh buffers per frame (page faults and zero fills) the stage
  // prepared 18-23 of 200 views in `dxct_ingest_bench 200 DIR --pipeline
  // --bin 8`, with these 52-58 (docs/live.md, "Measurements").
  cv::Mat counts_;
  std::vector<float> full_tau_, full_weights_;
  bool prepared_any_ = false;
};

}  // namespace dxct::pipeline
