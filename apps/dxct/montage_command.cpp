#include <algorithm>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/outputs.h"
#include "apps/dxct/real_data_commands.h"
#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::apps {

namespace {

// One panel: uint8 TIFF = labels (preview palette), float TIFF = grey
// (window: its 0.5% and 99.5% quantiles), anything else as OpenCV reads it.
cv::Mat panel(const std::filesystem::path& path, int material_count) {
  const std::string ext = path.extension().string();
  if (ext == ".tif" || ext == ".tiff") {
    const auto pages = storage::read_tiff_pages(path);
    const cv::Mat& p = pages.at(0);
    if (p.type() == CV_8U) return colourize_labels(p, material_count);
    cv::Mat f;
    p.convertTo(f, CV_32F);
    std::vector<float> v(f.begin<float>(), f.end<float>());
    std::sort(v.begin(), v.end());
    const double lo = v[v.size() / 200], hi = v[v.size() - 1 - v.size() / 200];
    cv::Mat grey, out;
    f.convertTo(grey, CV_8U, 255.0 / std::max(hi - lo, 1e-12), -lo * 255.0 / std::max(hi - lo, 1e-12));
    cv::cvtColor(grey, out, cv::COLOR_GRAY2BGR);
    return out;
  }
  cv::Mat m = cv::imread(path.string(), cv::IMREAD_COLOR);
  if (m.empty()) throw std::invalid_argument("cannot read image '" + path.string() + "'");
  return m;
}

}  // namespace

void run_montage(const MontageCommand& c) {
  if (c.inputs.empty()) throw std::invalid_argument("give at least one image");
  if (!cv::haveImageWriter(c.out.string())) {
    throw std::invalid_argument("--out '" + c.out.string() +
                                "' must name an image file OpenCV can write, e.g. montage.png");
  }
  if (!c.titles.empty() && c.titles.size() != c.inputs.size()) {
    throw std::invalid_argument("--titles needs one title per image (" + std::to_string(c.inputs.size()) +
                                "), found " + std::to_string(c.titles.size()));
  }
  std::vector<cv::Mat> panels;
  int height = 0;
  for (const auto& p : c.inputs) {
    panels.push_back(panel(p, c.materials));
    height = std::max(height, panels.back().rows);
  }
  const int gap = 8, title_h = c.titles.empty() ? 0 : 28;
  int width = gap;
  for (auto& p : panels) {
    if (p.rows != height) cv::resize(p, p, cv::Size(p.cols * height / p.rows, height), 0, 0, cv::INTER_NEAREST);
    width += p.cols + gap;
  }
  cv::Mat out(height + title_h + 2 * gap, width, CV_8UC3, cv::Scalar(255, 255, 255));
  int x = gap;
  for (size_t i = 0; i < panels.size(); ++i) {
    panels[i].copyTo(out(cv::Rect(x, gap + title_h, panels[i].cols, height)));
    if (!c.titles.empty()) {
      cv::putText(out, c.titles[i], {x + 2, gap + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1,
                  cv::LINE_AA);
    }
    x += panels[i].cols + gap;
  }
  storage::write_atomic(c.out, [&](const std::filesystem::path& tmp) {
    if (!cv::imwrite(tmp.string(), out)) throw std::runtime_error("PNG encoder failed");
  });
  spdlog::info("wrote {}", c.out.string());
}

}  // namespace dxct::apps
