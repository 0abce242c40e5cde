#include "storage/tiff_io.h"

#include <algorithm>
#include <cctype>
#include <stdexcept>
#include <string>
#include <system_error>

#include <opencv2/imgcodecs.hpp>

#include "storage/atomic_file.h"
#include "storage/scan_folder.h"

namespace dxct::storage {

namespace fs = std::filesystem;

namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool is_tiff_name(const fs::path& path) {
  const std::string ext = lower(path.extension().string());
  return ext == ".tif" || ext == ".tiff";
}

bool supported_page(const cv::Mat& page) {
  const int depth = page.depth();
  return page.channels() == 1 &&
         (depth == CV_8U || depth == CV_16U || depth == CV_32F);
}

}  // namespace

std::string pixel_type_name(const cv::Mat& page) {
  std::string depth;
  switch (page.depth()) {
    case CV_8U: depth = "uint8"; break;
    case CV_8S: depth = "int8"; break;
    case CV_16U: depth = "uint16"; break;
    case CV_16S: depth = "int16"; break;
    case CV_32S: depth = "int32"; break;
    case CV_32F: depth = "float32"; break;
    case CV_64F: depth = "float64"; break;
    default: depth = "unknown"; break;
  }
  if (page.channels() != 1) {
    depth += " x " + std::to_string(page.channels()) + " channels";
  }
  return depth;
}

std::vector<cv::Mat> read_tiff_pages(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    throw ScanError("TIFF file '" + path.string() +
                    "' not found; check the path (scan.json paths are "
                    "relative to the scan folder)");
  }
  if (!fs::is_regular_file(path, ec)) {
    throw ScanError("'" + path.string() +
                    "' is not a regular file; give the path of a TIFF file");
  }
  std::vector<cv::Mat> pages;
  bool ok = false;
  try {
    ok = cv::imreadmulti(path.string(), pages, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw ScanError("cannot read TIFF '" + path.string() + "': " + e.what() +
                    "; the file is damaged or not a TIFF");
  }
  if (!ok || pages.empty()) {
    throw ScanError("cannot read TIFF '" + path.string() +
                    "': the file is truncated, damaged or not a TIFF; "
                    "rewrite it as a float32, uint16 or uint8 TIFF");
  }
  for (size_t p = 0; p < pages.size(); ++p) {
    if (!supported_page(pages[p])) {
      throw ScanError("TIFF '" + path.string() + "' page " +
                      std::to_string(p) + " holds " +
                      pixel_type_name(pages[p]) +
                      " pixels; store one channel of float32, uint16 or "
                      "uint8");
    }
  }
  return pages;
}

std::vector<cv::Mat> read_tiff_folder(const fs::path& folder) {
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) {
    throw ScanError("TIFF folder '" + folder.string() +
                    "' not found; check the path (scan.json paths are "
                    "relative to the scan folder)");
  }
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    if (entry.is_regular_file() && is_tiff_name(entry.path())) {
      files.push_back(entry.path());
    }
  }
  if (ec) {
    throw ScanError("cannot list TIFF folder '" + folder.string() +
                    "': " + ec.message());
  }
  if (files.empty()) {
    throw ScanError("TIFF folder '" + folder.string() +
                    "' holds no .tif or .tiff files; put one single-page "
                    "TIFF per projection there");
  }
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) {
              return a.filename().string() < b.filename().string();
            });
  std::vector<cv::Mat> pages;
  pages.reserve(files.size());
  for (const auto& file : files) {
    std::vector<cv::Mat> file_pages = read_tiff_pages(file);
    if (file_pages.size() != 1) {
      throw ScanError("TIFF '" + file.string() + "' in a projection folder "
                      "holds " + std::to_string(file_pages.size()) +
                      " pages; each file of a folder must hold one page");
    }
    pages.push_back(file_pages.front());
  }
  return pages;
}

namespace {

void check_pages_to_write(const fs::path& path, const std::vector<cv::Mat>& pages) {
  if (!is_tiff_name(path)) {
    throw std::runtime_error("cannot write '" + path.string() +
                             "': the name must end in .tif or .tiff");
  }
  if (pages.empty()) {
    throw std::runtime_error("cannot write '" + path.string() +
                             "': no pages given");
  }
  for (size_t p = 0; p < pages.size(); ++p) {
    if (pages[p].empty() || !supported_page(pages[p])) {
      throw std::runtime_error(
          "cannot write '" + path.string() + "': page " + std::to_string(p) +
          " is " + (pages[p].empty() ? "empty" : pixel_type_name(pages[p])) +
          "; pages must be non-empty single-channel float32, uint16 or "
          "uint8");
    }
  }
}

void encode_tiff(const fs::path& file, const std::vector<cv::Mat>& pages) {
  bool ok = false;
  try {
    // Uncompressed: OpenCV's default (LZW) costs more than the disk write
    // at live ingest rates.
    ok = cv::imwritemulti(file.string(), pages, {cv::IMWRITE_TIFF_COMPRESSION, 1});
  } catch (const cv::Exception& e) {
    throw std::runtime_error(std::string("OpenCV TIFF writer failed: ") + e.what());
  }
  if (!ok) {
    throw std::runtime_error("OpenCV could not write TIFF '" + file.string() +
                             "' (disk full or folder not writable?)");
  }
}

}  // namespace

void write_tiff_pages(const fs::path& path, const std::vector<cv::Mat>& pages) {
  check_pages_to_write(path, pages);
  write_atomic(path, [&pages](const fs::path& tmp) { encode_tiff(tmp, pages); });
}

void write_tiff_pages_in_place(const fs::path& path, const std::vector<cv::Mat>& pages) {
  check_pages_to_write(path, pages);
  encode_tiff(path, pages);
  sync_file(path);
}

LabelVolume read_label_tiff(const fs::path& path) {
  const std::vector<cv::Mat> pages = read_tiff_pages(path);
  LabelVolume v;
  v.nz = static_cast<int64_t>(pages.size());
  v.ny = pages.empty() ? 0 : pages[0].rows;
  v.nx = pages.empty() ? 0 : pages[0].cols;
  v.labels.reserve(static_cast<size_t>(v.nz * v.ny * v.nx));
  for (size_t p = 0; p < pages.size(); ++p) {
    if (pages[p].type() != CV_8U) {
      throw ScanError("'" + path.string() + "' page " + std::to_string(p) + " holds " +
                      pixel_type_name(pages[p]) + " pixels; label images are uint8");
    }
    if (pages[p].rows != v.ny || pages[p].cols != v.nx) {
      throw ScanError("'" + path.string() + "' page " + std::to_string(p) +
                      " differs in size from page 0; every slice must be [ny x nx]");
    }
    const cv::Mat page = pages[p].isContinuous() ? pages[p] : pages[p].clone();
    v.labels.insert(v.labels.end(), page.ptr<uint8_t>(), page.ptr<uint8_t>() + page.total());
  }
  return v;
}

void write_label_tiff(const fs::path& path, const std::vector<uint8_t>& labels, int64_t nz,
                      int64_t ny, int64_t nx) {
  if (static_cast<int64_t>(labels.size()) != nz * ny * nx) {
    throw std::invalid_argument("label volume has " + std::to_string(labels.size()) +
                                " values, not " + std::to_string(nz) + " x " + std::to_string(ny) +
                                " x " + std::to_string(nx));
  }
  std::vector<cv::Mat> pages;
  for (int64_t k = 0; k < nz; ++k) {
    pages.emplace_back(static_cast<int>(ny), static_cast<int>(nx), CV_8U,
                       const_cast<uint8_t*>(labels.data() + k * ny * nx));
  }
  write_tiff_pages(path, pages);
}

}  // namespace dxct::storage
