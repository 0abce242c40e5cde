// Optional detector cropping and binning of corrected views, with the
// matching change of the projection geometry. Pure functions, no state.
//
// A window keeps the pixels rows [row0, row0 + rows) x cols [col0, col0 +
// cols) (rows/cols 0: to the detector's edge), then averages bin x bin blocks
// (in 2D: bin pixels along the row). A remainder that does not fill a block
// is dropped at the far edge. Binning happens on optical depths: a binned
// pixel's tau is the weighted mean of its valid pixels (that is the line
// integral the linear model predicts for the bigger pixel) and its weight is
// the mean weight, so a block with invalid pixels counts less and one with
// none valid is left out.
//
// The geometry vector follows: u (v) grows by the bin factor and det moves
// to the centre of the kept window, so a windowed view means the same rays.
// Tests: tests/preprocessing/test_detector_window.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include "recon/geometry/geometry.h"

namespace dxct::preprocessing {

struct DetectorWindow {
  int64_t row0 = 0, col0 = 0;
  int64_t rows = 0, cols = 0;  // 0: up to the detector's edge
  int bin = 1;

  bool is_identity() const { return row0 == 0 && col0 == 0 && rows == 0 && cols == 0 && bin == 1; }
};

struct WindowedDetector {
  int64_t rows = 0, cols = 0;
};

// The size after windowing a rows x cols detector (2D: rows == 1). Throws
// std::invalid_argument naming the field when the window does not fit or
// leaves no pixel (e.g. "preprocessing.crop cols 600 at col0 10 exceeds the
// detector's 560 columns").
WindowedDetector windowed_size(const DetectorWindow& window, int64_t rows, int64_t cols);

// One view: tau and weights [rows x cols] -> [windowed rows x cols].
void apply_window(const DetectorWindow& window, int64_t rows, int64_t cols, const std::vector<float>& tau,
                  const std::vector<float>& weights, std::vector<float>& tau_out,
                  std::vector<float>& weights_out);

recon::ProjectionVector windowed_vector(const DetectorWindow& window, int64_t rows, int64_t cols,
                                        const recon::ProjectionVector& vector);

}  // namespace dxct::preprocessing
