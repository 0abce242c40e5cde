#include "apps/dxct/plots.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "storage/atomic_file.h"

namespace dxct::apps {

namespace {

const cv::Scalar kColours[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140}, {194, 119, 227}, {127, 127, 127},
                               {34, 189, 188},  {207, 190, 23}, {0, 0, 0},     {120, 200, 255}};

std::string tick_text(double v) {
  char buf[32];
  if (std::abs(v) >= 1000 || (std::abs(v) < 0.01 && v != 0)) {
    std::snprintf(buf, sizeof buf, "%.2g", v);
  } else {
    std::snprintf(buf, sizeof buf, "%.4g", v);
  }
  return buf;
}

}  // namespace

void write_line_plot(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                     const PlotOptions& o) {
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series) {
    if (s.x.size() != s.y.size()) throw std::invalid_argument("plot series '" + s.name + "' has x and y of different lengths");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (o.log_x && !(s.x[i] > 0)) throw std::invalid_argument("a log-x plot needs x > 0");
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const double x = o.log_x ? std::log10(s.x[i]) : s.x[i];
      x0 = std::min(x0, x);
      x1 = std::max(x1, x);
      y0 = std::min(y0, s.y[i]);
      y1 = std::max(y1, s.y[i]);
    }
  }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (o.y_min) y0 = *o.y_min;
  if (o.y_max) y1 = *o.y_max;
  if (x1 - x0 < 1e-12) x0 -= 0.5, x1 += 0.5;
  if (y1 - y0 < 1e-12) y0 -= 0.5, y1 += 0.5;

  const int width = 1000, height = 560, left = 80, right = 300, top = 50, bottom = 70;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int pw = width - left - right, ph = height - top - bottom;
  auto px = [&](double x) { return left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * pw)); };
  auto py = [&](double y) { return top + ph - static_cast<int>(std::lround((y - y0) / (y1 - y0) * ph)); };
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  for (int t = 0; t <= 5; ++t) {
    const double yv = y0 + (y1 - y0) * t / 5.0;
    cv::line(img, {left, py(yv)}, {left + pw, py(yv)}, grid, 1);
    cv::putText(img, tick_text(yv), {8, py(yv) + 5}, font, 0.45, black, 1, cv::LINE_AA);
    const double xv = x0 + (x1 - x0) * t / 5.0;
    cv::line(img, {px(xv), top}, {px(xv), top + ph}, grid, 1);
    cv::putText(img, tick_text(o.log_x ? std::pow(10.0, xv) : xv), {px(xv) - 18, top + ph + 20}, font, 0.45,
                black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + pw, top + ph}, black, 1);
  cv::putText(img, o.title, {left + 120, 28}, font, 0.6, black, 1, cv::LINE_AA);
  cv::putText(img, o.x_label + (o.log_x ? " (log)" : ""), {left + pw / 2 - 60, height - 20}, font, 0.5, black, 1,
              cv::LINE_AA);
  cv::putText(img, o.y_label, {8, top - 12}, font, 0.5, black, 1, cv::LINE_AA);
  for (size_t k = 0; k < series.size(); ++k) {
    const auto& s = series[k];
    const cv::Scalar colour = kColours[k % (sizeof kColours / sizeof kColours[0])];
    std::vector<size_t> order(s.x.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return s.x[a] < s.x[b]; });
    std::vector<cv::Point> pts;
    for (size_t i : order) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const double y = std::clamp(s.y[i], y0, y1);
      pts.push_back({px(o.log_x ? std::log10(s.x[i]) : s.x[i]), py(y)});
    }
    if (pts.size() > 1) cv::polylines(img, pts, false, colour, 2, cv::LINE_AA);
    for (const auto& p : pts) cv::circle(img, p, 4, colour, cv::FILLED, cv::LINE_AA);
    const int ly = top + 20 + 24 * static_cast<int>(k);
    cv::line(img, {left + pw + 15, ly - 5}, {left + pw + 40, ly - 5}, colour, 3);
    cv::putText(img, s.name, {left + pw + 48, ly}, font, 0.45, black, 1, cv::LINE_AA);
  }
  storage::write_atomic(path, [&](const std::filesystem::path& tmp) {
    std::vector<uchar> png;
    if (!cv::imencode(".png", img, png)) throw std::runtime_error("PNG encoder failed");
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (f == nullptr) throw std::runtime_error("cannot write " + tmp.string());
    const bool ok = std::fwrite(png.data(), 1, png.size(), f) == png.size();
    std::fclose(f);
    if (!ok) throw std::runtime_error("cannot write " + tmp.string());
  });
}

}  // namespace dxct::apps
