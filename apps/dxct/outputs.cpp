#include "apps/dxct/outputs.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::apps {

cv::Mat colourize_labels(const cv::Mat& labels, int material_count) {
  // A qualitative palette (BGR); label 0 (background) is black.
  static const cv::Vec3b kPalette[] = {
      {0, 0, 0},       {180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},
      {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188},
      {207, 190, 23}};
  cv::Mat out(labels.rows, labels.cols, CV_8UC3);
  for (int i = 0; i < labels.rows; ++i)
    for (int j = 0; j < labels.cols; ++j) {
      const int l = labels.at<uint8_t>(i, j);
      out.at<cv::Vec3b>(i, j) =
          l < 11 ? kPalette[l] : cv::Vec3b(static_cast<uint8_t>(255 * l / std::max(1, material_count)), 255, 255);
    }
  const int scale = std::max(1, 256 / std::max(labels.rows, labels.cols));
  if (scale > 1) cv::resize(out, out, cv::Size(), scale, scale, cv::INTER_NEAREST);
  return out;
}

namespace {

void write_png(const std::filesystem::path& path, const cv::Mat& image) {
  storage::write_atomic(path, [&](const std::filesystem::path& tmp) {
    if (!cv::imwrite(tmp.string(), image)) throw std::runtime_error("PNG encoder failed");
  });
}

}  // namespace

void write_labels_tiff(const std::filesystem::path& path, const std::vector<uint8_t>& labels,
                       const recon::VolumeGeometry& v) {
  storage::write_label_tiff(path, labels, v.nz, v.ny, v.nx);
}

std::vector<std::string> write_label_previews(const std::filesystem::path& folder,
                                              const std::vector<uint8_t>& labels,
                                              const recon::VolumeGeometry& v, int material_count) {
  auto at = [&](int64_t k, int64_t i, int64_t j) { return labels[(k * v.ny + i) * v.nx + j]; };
  if (v.nz == 1) {
    cv::Mat m(static_cast<int>(v.ny), static_cast<int>(v.nx), CV_8U);
    for (int64_t i = 0; i < v.ny; ++i)
      for (int64_t j = 0; j < v.nx; ++j) m.at<uint8_t>(i, j) = at(0, i, j);
    write_png(folder / "labels.png", colourize_labels(m, material_count));
    return {"labels.png"};
  }
  cv::Mat axial(v.ny, v.nx, CV_8U), coronal(v.nz, v.nx, CV_8U), sagittal(v.nz, v.ny, CV_8U);
  for (int64_t i = 0; i < v.ny; ++i)
    for (int64_t j = 0; j < v.nx; ++j) axial.at<uint8_t>(i, j) = at(v.nz / 2, i, j);
  // Coronal and sagittal slices show z upwards.
  for (int64_t k = 0; k < v.nz; ++k) {
    for (int64_t j = 0; j < v.nx; ++j) coronal.at<uint8_t>(v.nz - 1 - k, j) = at(k, v.ny / 2, j);
    for (int64_t i = 0; i < v.ny; ++i) sagittal.at<uint8_t>(v.nz - 1 - k, i) = at(k, i, v.nx / 2);
  }
  write_png(folder / "labels_axial.png", colourize_labels(axial, material_count));
  write_png(folder / "labels_coronal.png", colourize_labels(coronal, material_count));
  write_png(folder / "labels_sagittal.png", colourize_labels(sagittal, material_count));
  return {"labels_axial.png", "labels_coronal.png", "labels_sagittal.png"};
}

}  // namespace dxct::apps
