// What the storage stage hands on once a frame is on disk: the pixels as
// received, the projection's geometry vector, its file and when it was
// received and stored (for the stage latencies the monitor shows).
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>

#include <opencv2/core.hpp>

#include "recon/geometry/geometry.h"

namespace dxct::pipeline {

using Clock = std::chrono::steady_clock;

enum class StoredKind { dark, flat, projection };

struct StoredFrame {
  StoredKind kind = StoredKind::projection;
  int64_t index = 0;
  recon::ProjectionVector vector{};  // projections only
  cv::Mat pixels;                    // [rows x cols] CV_16U or CV_32F, as received
  std::filesystem::path file;        // projections: the stored file (to read back)
  Clock::time_point received{}, stored{};
};

}  // namespace dxct::pipeline
