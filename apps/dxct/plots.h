// Line plots as PNG (OpenCV drawing), for the figures `dxct bench` writes:
// axes with ticks, one coloured polyline with markers per series, a legend.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace dxct::apps {

struct PlotSeries {
  std::string name;
  std::vector<double> x, y;  // same length; points are drawn in x order
};

struct PlotOptions {
  std::string title, x_label, y_label;
  bool log_x = false;  // x > 0 required
  std::optional<double> y_min, y_max;  // default: the data's range
};

// Writes the plot atomically; throws std::invalid_argument when a series has
// mismatched lengths or (log_x) a non-positive x.
void write_line_plot(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                     const PlotOptions& options);

}  // namespace dxct::apps
