#include "storage/tiff_io.h"

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgcodecs.hpp>
#include <tiffio.h>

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

// OpenCV logs its own WARN lines for a damaged TIFF; our ScanError says what
// is wrong and how to fix it, so its logging is off while a reader runs.
// Counted, so that overlapping reads in several threads restore the level
// the program had, not one another's.
class QuietOpenCv {
 public:
  QuietOpenCv() {
    std::lock_guard<std::mutex> lock(mutex());
    if (depth()++ == 0) {
      saved() = cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
    }
  }
  ~QuietOpenCv() {
    std::lock_guard<std::mutex> lock(mutex());
    if (--depth() == 0) cv::utils::logging::setLogLevel(saved());
  }
  QuietOpenCv(const QuietOpenCv&) = delete;
  QuietOpenCv& operator=(const QuietOpenCv&) = delete;

 private:
  static std::mutex& mutex() {
    static std::mutex m;
    return m;
  }
  static int& depth() {
    static int d = 0;
    return d;
  }
  static cv::utils::logging::LogLevel& saved() {
    static cv::utils::logging::LogLevel level = cv::utils::logging::LOG_LEVEL_WARNING;
    return level;
  }
};

// What libtiff finds walking a TIFF's page directories, before OpenCV
// decodes it. OpenCV's imreadmulti returns true with the pages before a cut:
// where each page's directory follows its pixels (as OpenCV and ImageJ write
// them) the link to the first lost directory points past the end of the
// file, and where the directories come first a page's pixels do.
struct TiffLayout {
  size_t pages = 0;  // page directories read in full
  // The link to the next directory could not be followed: pages after the
  // `pages` read are missing.
  bool directory_cut = false;
  std::optional<size_t> data_cut_page;  // first page whose pixels run past the end
  std::optional<size_t> uint32_page;    // first page of uint32 pixels (OpenCV cannot read them)
  uint64_t file_bytes = 0;
};

// libtiff's messages for one file are counted, not printed (ours replace them).
int count_message(TIFF*, void* count, const char*, const char*, va_list) {
  if (count != nullptr) ++*static_cast<int*>(count);
  return 1;
}

// Whether the current directory, its link to the next one included, lies
// inside the file: libtiff takes a link cut off by the end of the file for
// "no next page" and says nothing (a stack cut just after a directory).
bool directory_is_whole(TIFF* tiff, std::ifstream& in, uint64_t file_bytes) {
  const uint64_t at = TIFFCurrentDirOffset(tiff);
  const bool big = TIFFIsBigTIFF(tiff) != 0;
  const uint64_t count_bytes = big ? 8 : 2, entry_bytes = big ? 20 : 12, link_bytes = big ? 8 : 4;
  if (at > file_bytes || file_bytes - at < count_bytes) return false;
  in.seekg(static_cast<std::streamoff>(at));
  uint64_t entries = 0;
  if (big) {
    uint64_t n = 0;
    in.read(reinterpret_cast<char*>(&n), 8);
    if (TIFFIsByteSwapped(tiff)) TIFFSwabLong8(&n);
    entries = n;
  } else {
    uint16_t n = 0;
    in.read(reinterpret_cast<char*>(&n), 2);
    if (TIFFIsByteSwapped(tiff)) TIFFSwabShort(&n);
    entries = n;
  }
  if (!in) return false;
  const uint64_t rest = file_bytes - at - count_bytes;
  return rest / entry_bytes >= entries && rest - entries * entry_bytes >= link_bytes;
}

TiffLayout tiff_layout(const fs::path& path) {
  TiffLayout layout;
  std::error_code ec;
  layout.file_bytes = fs::file_size(path, ec);
  int errors = 0;
  TIFFOpenOptions* options = TIFFOpenOptionsAlloc();
  TIFFOpenOptionsSetErrorHandlerExtR(options, count_message, &errors);
  TIFFOpenOptionsSetWarningHandlerExtR(options, count_message, nullptr);
  TIFF* tiff = TIFFOpenExt(path.c_str(), "r", options);
  TIFFOpenOptionsFree(options);
  if (tiff == nullptr) return layout;  // not a TIFF: OpenCV's reading says so
  std::ifstream in(path, std::ios::binary);
  bool more = true;
  while (more) {
    const size_t page = layout.pages++;
    uint16_t bits = 1, format = SAMPLEFORMAT_UINT;
    TIFFGetFieldDefaulted(tiff, TIFFTAG_BITSPERSAMPLE, &bits);
    TIFFGetFieldDefaulted(tiff, TIFFTAG_SAMPLEFORMAT, &format);
    if (bits == 32 && format == SAMPLEFORMAT_UINT && !layout.uint32_page) layout.uint32_page = page;
    const uint32_t pieces = TIFFIsTiled(tiff) ? TIFFNumberOfTiles(tiff) : TIFFNumberOfStrips(tiff);
    for (uint32_t k = 0; k < pieces && !layout.data_cut_page; ++k) {
      const uint64_t start = TIFFGetStrileOffset(tiff, k), bytes = TIFFGetStrileByteCount(tiff, k);
      if (start > layout.file_bytes || bytes > layout.file_bytes - start) layout.data_cut_page = page;
    }
    if (!directory_is_whole(tiff, in, layout.file_bytes)) {
      layout.directory_cut = true;
      break;
    }
    // The last page links to none (no error); a link that cannot be
    // followed is an error.
    const int before = errors;
    more = TIFFReadDirectory(tiff) != 0;
    if (!more && errors > before) layout.directory_cut = true;
  }
  TIFFClose(tiff);
  return layout;
}

std::string truncated(const fs::path& path, const std::string& what) {
  return "TIFF '" + path.string() + "' is truncated or damaged: " + what +
         "; re-copy or rewrite the file";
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
  const TiffLayout layout = tiff_layout(path);
  const std::string file_bytes = std::to_string(layout.file_bytes) + " bytes";
  if (layout.data_cut_page) {
    const size_t page = *layout.data_cut_page;
    throw ScanError(truncated(
        path, "its header lists " + std::string(layout.directory_cut ? "at least " : "") +
                  std::to_string(std::max(layout.pages, page + 1)) + " pages but only " +
                  std::to_string(page) + " could be read (the pixels of page " +
                  std::to_string(page) + " run past the end of the file, " + file_bytes + ")"));
  }
  if (layout.directory_cut) {
    throw ScanError(truncated(
        path, "its header lists at least " + std::to_string(layout.pages + 1) + " pages but only " +
                  std::to_string(layout.pages) + " could be read (the directory of page " +
                  std::to_string(layout.pages) + " cannot be read; the file has " + file_bytes + ")"));
  }
  if (layout.uint32_page) {
    throw ScanError("TIFF '" + path.string() + "' page " + std::to_string(*layout.uint32_page) +
                    " holds uint32 pixels, which OpenCV cannot read; store one channel of "
                    "float32, uint16 or uint8");
  }
  std::vector<cv::Mat> pages;
  bool ok = false;
  {
    QuietOpenCv quiet;
    try {
      ok = cv::imreadmulti(path.string(), pages, cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception& e) {
      throw ScanError("cannot read TIFF '" + path.string() + "': " + e.what() +
                      "; the file is damaged or not a TIFF");
    }
  }
  if (!ok || pages.empty()) {
    throw ScanError("cannot read TIFF '" + path.string() +
                    "': the file is truncated, damaged, not a TIFF or holds a "
                    "pixel type OpenCV cannot read (uint32?); store float32, "
                    "uint16 or uint8");
  }
  // imreadmulti returns true with the pages it could decode: a page it
  // could not (damaged compressed data) is only seen as a shortfall against
  // the page directory.
  if (pages.size() < layout.pages) {
    throw ScanError(truncated(path, "its header lists " + std::to_string(layout.pages) +
                                        " pages but only " + std::to_string(pages.size()) +
                                        " could be read"));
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

namespace {

// Whether the run of digits at k is the fraction of a decimal number
// ("0.25" in p_0.25.tif): it follows a digit and a point.
bool is_fraction(const std::string& name, size_t k) {
  return k >= 2 && name[k - 1] == '.' && std::isdigit(static_cast<unsigned char>(name[k - 2]));
}

// A file name as a pattern (each run of digits replaced by '/', which no
// file name holds) and the numbers in it: whole numbers with leading zeros
// dropped, fractions as written behind a '.' (they compare as text).
struct NumberedName {
  std::string pattern;
  std::vector<std::string> numbers;
  size_t widest = 0;  // digits of the longest run, leading zeros included
};

NumberedName numbered(const std::string& name) {
  NumberedName out;
  for (size_t k = 0; k < name.size();) {
    if (!std::isdigit(static_cast<unsigned char>(name[k]))) {
      out.pattern += name[k++];
      continue;
    }
    size_t end = k;
    while (end < name.size() && std::isdigit(static_cast<unsigned char>(name[end]))) ++end;
    if (is_fraction(name, k)) {
      out.numbers.push_back("." + name.substr(k, end - k));
      out.pattern += '/';
      k = end;
      continue;
    }
    out.widest = std::max(out.widest, end - k);
    size_t first = k;
    while (first + 1 < end && name[first] == '0') ++first;
    out.numbers.push_back(name.substr(first, end - first));
    out.pattern += '/';
    k = end;
  }
  return out;
}

bool numerically_before(const NumberedName& a, const NumberedName& b) {
  for (size_t k = 0; k < a.numbers.size() && k < b.numbers.size(); ++k) {
    const std::string &x = a.numbers[k], &y = b.numbers[k];
    if (x[0] == '.' || y[0] == '.') {
      if (x != y) return x < y;
      continue;
    }
    if (x.size() != y.size()) return x.size() < y.size();
    if (x != y) return x < y;
  }
  return false;
}

// name with every whole number zero-padded to width digits.
std::string padded(const std::string& name, size_t width) {
  std::string out;
  for (size_t k = 0; k < name.size();) {
    size_t end = k;
    while (end < name.size() && std::isdigit(static_cast<unsigned char>(name[end]))) ++end;
    if (end == k) {
      out += name[k++];
      continue;
    }
    if (is_fraction(name, k)) {
      out += name.substr(k, end - k);
      k = end;
      continue;
    }
    out += std::string(width > end - k ? width - (end - k) : 0, '0') + name.substr(k, end - k);
    k = end;
  }
  return out;
}

// Projections are taken in byte-wise name order, so p_10.tif comes before
// p_2.tif: names that number the views without zero padding would be read
// misordered. Only names of one pattern (the same text around the
// numbers) are compared, so other files in the folder cannot trip it.
void check_numbered_order(const fs::path& folder, const std::vector<fs::path>& files) {
  std::vector<NumberedName> names;
  size_t width = 4;
  for (const auto& file : files) {
    names.push_back(numbered(file.filename().string()));
    width = std::max(width, names.back().widest);
  }
  std::map<std::string, size_t> last_of_pattern;
  for (size_t k = 0; k < files.size(); ++k) {
    if (names[k].numbers.empty()) continue;
    const auto [it, first] = last_of_pattern.emplace(names[k].pattern, k);
    if (first) continue;
    const size_t before = it->second;
    if (numerically_before(names[k], names[before])) {
      const std::string early = files[before].filename().string(), late = files[k].filename().string();
      throw ScanError("TIFF folder '" + folder.string() + "' numbers its files without zero padding: '" +
                      early + "' comes before '" + late +
                      "' in file-name order, the order in which the projections are taken, so the "
                      "views would be misordered; zero-pad the numbers to one width (e.g. '" +
                      padded(late, width) + "')");
    }
    it->second = k;
  }
}

}  // namespace

std::vector<cv::Mat> read_tiff_folder(const fs::path& folder, FileOrder order) {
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
  if (order == FileOrder::significant) check_numbered_order(folder, files);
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

fs::path write_tiff_pages_temporary(const fs::path& path, const std::vector<cv::Mat>& pages) {
  check_pages_to_write(path, pages);
  return write_temporary(path, [&pages](const fs::path& tmp) { encode_tiff(tmp, pages); });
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
