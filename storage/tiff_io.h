// Multi-page TIFF I/O (OpenCV), atomic writes.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace dxct::storage {

// All pages of a TIFF, as stored (CV_8U, CV_16U or CV_32F single channel).
// Throws ScanError naming the file when it is missing or unreadable, when
// fewer pages can be read than its page directory lists (a truncated or
// damaged file), or when it holds another pixel type. OpenCV's own logging
// is silenced while it reads: the ScanError replaces it.
std::vector<cv::Mat> read_tiff_pages(const std::filesystem::path& path);

// Whether the order of a folder's files means something: projections are
// views in file-name order; flat and dark frames are averaged.
enum class FileOrder { significant, irrelevant };

// Pages of a folder of single-page TIFFs (*.tif, *.tiff), in byte-wise
// file-name order. With FileOrder::significant, throws ScanError naming two
// files when names of one pattern number their files without zero padding
// (p_10.tif before p_2.tif), as that order would not be the numbers' order.
std::vector<cv::Mat> read_tiff_folder(const std::filesystem::path& folder,
                                      FileOrder order = FileOrder::significant);

// Writes pages to path.tmp-XXXX then renames over path: a reader never sees
// a half-written file. Throws std::runtime_error when the write fails.
void write_tiff_pages(const std::filesystem::path& path,
                      const std::vector<cv::Mat>& pages);
// The first half of write_tiff_pages, for files replaced together (a scan
// folder): the pages in a synced temporary file beside path, returned for
// rename_durably(tmp, path). Throws as write_tiff_pages, leaving no file.
std::filesystem::path write_tiff_pages_temporary(const std::filesystem::path& path,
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
