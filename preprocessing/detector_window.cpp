#include "preprocessing/detector_window.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>


namespace dxct::preprocessing {

namespace {

struct Axis {
  int64_t start = 0, kept = 0, binned = 0;
};

Axis axis_of(int64_t start, int64_t length, int bin, int64_t size, const char* name) {
  if (start < 0 || length < 0) {
    throw std::invalid_argument(std::string("preprocessing.crop ") + name + " start and length must be >= 0");
  }
  if (start >= size) {
    throw std::invalid_argument(std::string("preprocessing.crop starts at ") + name + " " + std::to_string(start) +
                                " but the detector has " + std::to_string(size) + " " + name);
  }
  Axis a;
  a.start = start;
  a.kept = length == 0 ? size - start : length;
  if (start + a.kept > size) {
    throw std::invalid_argument(std::string("preprocessing.crop ") + name + " " + std::to_string(a.kept) + " at " +
                                std::to_string(start) + " exceeds the detector's " + std::to_string(size) + " " +
                                name);
  }
  a.binned = a.kept / bin;
  if (a.binned < 1) {
    throw std::invalid_argument(std::string("preprocessing.bin ") + std::to_string(bin) + " is larger than the " +
                                std::to_string(a.kept) + " kept " + name);
  }
  return a;
}

struct Axes {
  Axis row, col;
  int row_bin = 1, col_bin = 1;
};

Axes axes_of(const DetectorWindow& w, int64_t rows, int64_t cols) {
  if (w.is_auto()) throw std::logic_error("preprocessing.bin auto must be resolved (resolved_window) first");
  if (w.bin < 1 || w.bin > 64) throw std::invalid_argument("preprocessing.bin must be in [1, 64] or \"auto\"");
  Axes a;
  a.col_bin = w.bin;
  a.row_bin = rows == 1 ? 1 : w.bin;
  if (rows == 1 && (w.row0 != 0 || (w.rows != 0 && w.rows != 1))) {
    throw std::invalid_argument("a 2D detector has one row: crop only columns (row0 0, rows 0)");
  }
  a.row = axis_of(w.row0, w.rows, a.row_bin, rows, "rows");
  a.col = axis_of(w.col0, w.cols, a.col_bin, cols, "columns");
  return a;
}

}  // namespace

WindowedDetector windowed_size(const DetectorWindow& window, int64_t rows, int64_t cols) {
  const Axes a = axes_of(window, rows, cols);
  return {a.row.binned, a.col.binned};
}

void apply_window(const DetectorWindow& window, int64_t rows, int64_t cols, const std::vector<float>& tau,
                  const std::vector<float>& weights, std::vector<float>& tau_out,
                  std::vector<float>& weights_out) {
  const Axes a = axes_of(window, rows, cols);
  if (static_cast<int64_t>(tau.size()) != rows * cols || weights.size() != tau.size()) {
    throw std::invalid_argument("a view must have rows x cols values and as many weights");
  }
  const int64_t out_cols = a.col.binned, out_rows = a.row.binned;
  tau_out.assign(static_cast<size_t>(out_rows * out_cols), 0.0f);
  weights_out.assign(tau_out.size(), 0.0f);
  const double n = static_cast<double>(a.row_bin) * a.col_bin;
  for (int64_t i = 0; i < out_rows; ++i)
    for (int64_t j = 0; j < out_cols; ++j) {
      double valid = 0, tau_sum = 0, inverse_weight_sum = 0;
      for (int64_t bi = 0; bi < a.row_bin; ++bi)
        for (int64_t bj = 0; bj < a.col_bin; ++bj) {
          const int64_t r = a.row.start + i * a.row_bin + bi, c = a.col.start + j * a.col_bin + bj;
          const float wp = weights[static_cast<size_t>(r * cols + c)];
          if (!(wp > 0)) continue;
          valid += 1;
          tau_sum += tau[static_cast<size_t>(r * cols + c)];
          inverse_weight_sum += 1.0 / wp;
        }
      const size_t k = static_cast<size_t>(i * out_cols + j);
      if (valid > 0 && std::isfinite(inverse_weight_sum)) {
        tau_out[k] = static_cast<float>(tau_sum / valid);
        weights_out[k] = static_cast<float>(valid * valid / (n * inverse_weight_sum));
      }
    }
}

double pixel_width_at_axis_mm(recon::GeometryType type, int64_t rows, const recon::ProjectionVector& view) {
  auto norm = [&](int first) {
    return std::sqrt(view[first] * view[first] + view[first + 1] * view[first + 1] + view[first + 2] * view[first + 2]);
  };
  double width = norm(6);
  if (rows > 1) width = std::max(width, norm(9));
  if (type == recon::GeometryType::parallel2d || type == recon::GeometryType::parallel3d) return width;
  double source_detector = 0;
  for (int d = 0; d < 3; ++d) source_detector += (view[3 + d] - view[d]) * (view[3 + d] - view[d]);
  const double source_axis = norm(0);
  if (!(source_axis > 0) || !(source_detector > 0)) return width;
  return width * source_axis / std::sqrt(source_detector);
}

DetectorWindow resolved_window(DetectorWindow window, recon::GeometryType type, int64_t rows, int64_t cols,
                               const std::vector<recon::ProjectionVector>& views,
                               const recon::VolumeGeometry& volume) {
  if (!window.is_auto()) return window;
  double pixel = 0;
  for (const auto& v : views) pixel = std::max(pixel, pixel_width_at_axis_mm(type, rows, v));
  double voxel = std::min(volume.vx_mm, volume.vy_mm);
  if (!volume.is_2d()) voxel = std::min(voxel, volume.vz_mm);
  DetectorWindow one = window;
  one.bin = 1;
  const WindowedDetector kept = windowed_size(one, rows, cols);
  int64_t largest = std::min<int64_t>(64, kept.cols);
  if (rows > 1) largest = std::min(largest, kept.rows);
  int bin = 1;
  if (pixel > 0 && std::isfinite(pixel)) {
    // The tolerance keeps an exact ratio (1 mm voxels, 0.125 mm pixels) whole.
    const double ratio = std::floor(voxel / pixel * (1 + 1e-9));
    bin = static_cast<int>(std::clamp<double>(ratio, 1.0, static_cast<double>(largest)));
  }
  window.bin = bin;
  return window;
}

recon::ProjectionVector windowed_vector(const DetectorWindow& window, int64_t rows, int64_t cols,
                                        const recon::ProjectionVector& v) {
  const Axes a = axes_of(window, rows, cols);
  // Old pixel index (fractional) of the new grid's centre, relative to the
  // old centre.
  auto shift = [](const Axis& x, int bin, int64_t size) {
    return static_cast<double>(x.start) + 0.5 * static_cast<double>(x.binned * bin - 1) -
           0.5 * static_cast<double>(size - 1);
  };
  const double du = shift(a.col, a.col_bin, cols), dv = shift(a.row, a.row_bin, rows);
  recon::ProjectionVector out = v;
  for (int d = 0; d < 3; ++d) {
    out[3 + d] = v[3 + d] + du * v[6 + d] + dv * v[9 + d];
    out[6 + d] = v[6 + d] * a.col_bin;
    out[9 + d] = v[9 + d] * a.row_bin;
  }
  return out;
}

int resolved_subrays(const DetectorWindow& window) {
  if (window.is_auto()) throw std::logic_error("resolved_subrays: resolve preprocessing.bin auto first");
  if (window.subrays != kSubraysPerBin) return window.subrays;
  return std::min(window.bin, kBinSubraysCap);
}

}  // namespace dxct::preprocessing
