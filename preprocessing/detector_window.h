// Optional detector cropping and binning of corrected views, with the
// matching change of the projection geometry. Pure functions, no state.
//
// A window keeps the pixels rows [row0, row0 + rows) x cols [col0, col0 +
// cols) (rows/cols 0: to the detector's edge), then averages bin x bin blocks
// (in 2D: bin pixels along the row). A remainder that does not fill a block
// is dropped at the far edge. Binning happens on optical depths: a binned
// pixel's tau is the plain mean of its valid pixels (weight > 0; that is the
// line integral the linear model predicts for the bigger pixel, whatever the
// pixels' weights) and its weight is that mean's inverse variance relative to
// the pixels', n_valid^2 / (n * sum over the valid pixels of 1 / weight): the
// mean weight where the valid pixels weigh alike, so a block with invalid
// pixels counts less and one with none valid is left out.
//
// The geometry vector follows: u (v) grows by the bin factor and det moves
// to the centre of the kept window, so a windowed view means the same rays.
//
// bin "auto" (kAutoBin, resolved_window) picks the largest factor at which a
// binned pixel, seen at the rotation axis, is still no wider than the
// smallest voxel side: pixels finer than that only add rays through the same
// voxels (a 64^3 live grid behind 1024^2 frames at 0.125 mm: 8 x 8, a
// 64th of the rays). It is 1 when the pixels are already as wide as a voxel.
// subrays: how the reconstruction models each windowed pixel
// (recon::ProjectionGeometry::subrays): as that many rays per pixel side, so
// that a binned pixel averages what its width covers as the binned data do;
// kSubraysPerBin (the default): as many as the bin factor, at most
// kBinSubraysCap (the binned pixels' own rays, merged into one row per pixel;
// the cap keeps an 8 x 8 bin at 16 rays a pixel instead of 64). It changes no
// data, only the rays.
// Tests: tests/preprocessing/test_detector_window.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include "recon/geometry/geometry.h"

namespace dxct::preprocessing {

// preprocessing.bin "auto" in the config.
constexpr int kAutoBin = 0;
constexpr int kSubraysPerBin = 0;
constexpr int kBinSubraysCap = 4;

struct DetectorWindow {
  int64_t row0 = 0, col0 = 0;
  int64_t rows = 0, cols = 0;  // 0: up to the detector's edge
  int bin = 1;  // kAutoBin: from the geometry, see resolved_window
  // kSubraysPerBin (the default): the bin factor, at most kBinSubraysCap.
  int subrays = kSubraysPerBin;

  bool is_identity() const { return row0 == 0 && col0 == 0 && rows == 0 && cols == 0 && bin == 1; }
  bool is_auto() const { return bin == kAutoBin; }
};

// The whole detector, binned "auto" (the config's default).
inline DetectorWindow auto_binned_window() {
  DetectorWindow w;
  w.bin = kAutoBin;
  return w;
}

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

// A pixel's width at the rotation axis (the origin) in one view, the larger
// of its two sides in 3D: |u| (|v|) for a parallel beam; for fan and cone
// beams divided by the magnification |det - src| / |src|.
double pixel_width_at_axis_mm(recon::GeometryType type, int64_t rows, const recon::ProjectionVector& view);

// The window with an auto bin replaced by the largest factor (at most 64 and
// at most the kept rows / cols) whose binned pixels are no wider than the
// smallest voxel side in every one of `views` (1 when `views` is empty);
// any other window is returned as it is.
DetectorWindow resolved_window(DetectorWindow window, recon::GeometryType type, int64_t rows, int64_t cols,
                               const std::vector<recon::ProjectionVector>& views,
                               const recon::VolumeGeometry& volume);

// The rays per pixel side that `window` (its bin resolved) asks for.
int resolved_subrays(const DetectorWindow& window);

recon::ProjectionVector windowed_vector(const DetectorWindow& window, int64_t rows, int64_t cols,
                                        const recon::ProjectionVector& vector);

}  // namespace dxct::preprocessing
