// Multi-page TIFF I/O (OpenCV), atomic writes.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace dxct::storage {

// All pages of a TIFF, as stored (CV_8U, CV_16U or CV_32F single channel).
// Throws ScanError naming the file when it is missing or unreadable.
std::vector<cv::Mat> read_tiff_pages(const std::filesystem::path& path);

// Pages of a folder of single-page TIFFs (*.tif, *.tiff), in file-name order.
std::vector<cv::Mat> read_tiff_folder(const std::filesystem::path& folder);

// Writes pages to path.tmp-XXXX then renames over path: a reader never sees
// a half-written file. Throws std::runtime_error when the write fails.
void write_tiff_pages(const std::filesystem::path& path,
                      const std::vector<cv::Mat>& pages);
// Writes pages straight to path and fsyncs the file (not its folder): for a
// file whose name does not count until it is renamed (the scan store's
// pending frames). A failure can leave a partial file at path.
void write_tiff_pages_in_place(const std::filesystem::path& path, const std::vector<cv::Mat>& pages);

// "float32", "uint16", "uint8 x 3 channels": a page's pixel type for
// error messages.
std::string pixel_type_name(const cv::Mat& page);

// A uint8 label image or volume: nz pages of [ny x nx], row-major.
struct LabelVolume {
  int64_t nz = 0, ny = 0, nx = 0;
  std::vector<uint8_t> labels;  // [nz][ny][nx]
};

// Throws ScanError naming the file when a page is not uint8 or the pages
// differ in size.
LabelVolume read_label_tiff(const std::filesystem::path& path);

// Writes labels ([nz][ny][nx]) as nz uint8 pages, atomically.
void write_label_tiff(const std::filesystem::path& path, const std::vector<uint8_t>& labels,
                      int64_t nz, int64_t ny, int64_t nx);

}  // namespace dxct::storage
