#include "storage/tiff_io.h"

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <algorithm>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "tests/support/temp_dir_test.h"
#include <opencv2/core.hpp>

#include "storage/scan_folder.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;

class TiffIoTest : public dxct::test_support::TempDirTest {
 protected:
};

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  return std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

cv::Mat ramp_float(int rows, int cols, float offset) {
  cv::Mat m(rows, cols, CV_32F);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      m.at<float>(r, c) = offset + 0.1f * r - 1e-3f * c + 1e-7f * r * c;
    }
  }
  return m;
}

TEST_F(TiffIoTest, Float32PagesRoundTripBitExactly) {
  std::vector<cv::Mat> pages{ramp_float(5, 7, 0.0f), ramp_float(5, 7, 3.5f),
                             ramp_float(5, 7, -2.0f)};
  pages[1].at<float>(2, 3) = std::numeric_limits<float>::quiet_NaN();
  pages[2].at<float>(0, 0) = std::numeric_limits<float>::infinity();
  write_tiff_pages(dir_ / "p.tif", pages);
  std::vector<cv::Mat> back = read_tiff_pages(dir_ / "p.tif");
  ASSERT_EQ(back.size(), 3u);
  for (size_t p = 0; p < 3; ++p) {
    EXPECT_TRUE(same_pixels(back[p], pages[p])) << "page " << p;
  }
  EXPECT_TRUE(std::isnan(back[1].at<float>(2, 3)));
}

TEST_F(TiffIoTest, Uint16AndUint8RoundTrip) {
  cv::Mat counts(4, 6, CV_16U), labels(3, 2, CV_8U);
  for (int k = 0; k < 24; ++k) {
    counts.at<uint16_t>(k / 6, k % 6) = static_cast<uint16_t>(65535 - 1000 * k);
  }
  for (int k = 0; k < 6; ++k) labels.at<uint8_t>(k / 2, k % 2) = k;
  write_tiff_pages(dir_ / "c.tiff", {counts});
  write_tiff_pages(dir_ / "l.tif", {labels, labels});
  auto c = read_tiff_pages(dir_ / "c.tiff");
  auto l = read_tiff_pages(dir_ / "l.tif");
  ASSERT_EQ(c.size(), 1u);
  ASSERT_EQ(l.size(), 2u);
  EXPECT_TRUE(same_pixels(c[0], counts));
  EXPECT_TRUE(same_pixels(l[1], labels));
}

TEST_F(TiffIoTest, ReplacesExistingFileAndLeavesNoTemporary) {
  write_tiff_pages(dir_ / "p.tif", {ramp_float(2, 2, 0)});
  write_tiff_pages(dir_ / "p.tif", {ramp_float(3, 3, 1), ramp_float(3, 3, 2)});
  EXPECT_EQ(read_tiff_pages(dir_ / "p.tif").size(), 2u);
  size_t entries = 0;
  for (const auto& e : fs::directory_iterator(dir_)) {
    (void)e;
    ++entries;
  }
  EXPECT_EQ(entries, 1u);
}

TEST_F(TiffIoTest, FolderReadInFileNameOrder) {
  fs::create_directories(dir_ / "stack");
  for (int k : {2, 0, 1}) {
    write_tiff_pages(dir_ / "stack" / ("proj_000" + std::to_string(k) + ".tif"),
                     {ramp_float(2, 3, float(k))});
  }
  std::ofstream(dir_ / "stack" / "notes.txt") << "ignored";
  auto pages = read_tiff_folder(dir_ / "stack");
  ASSERT_EQ(pages.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_FLOAT_EQ(pages[k].at<float>(0, 0), float(k));
  }
}

TEST_F(TiffIoTest, MissingFileIsScanErrorNamingIt) {
  try {
    read_tiff_pages(dir_ / "absent.tif");
    FAIL() << "expected ScanError";
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("absent.tif"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("not found"), std::string::npos);
  }
}

TEST_F(TiffIoTest, TruncatedFileIsScanError) {
  write_tiff_pages(dir_ / "p.tif", {ramp_float(64, 64, 1.0f)});
  const auto size = fs::file_size(dir_ / "p.tif");
  fs::resize_file(dir_ / "p.tif", size / 3);
  try {
    read_tiff_pages(dir_ / "p.tif");
    FAIL() << "expected ScanError";
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("p.tif"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos);
  }
}

// A classic little-endian TIFF of float32 (sample format 3) or uint32
// (sample format 1) pages, one strip each, written byte by byte so a test
// can lay it out as other writers do: each page's directory after its
// pixels (OpenCV, ImageJ) or every directory first (tifffile's
// header-first style), then cut it to keep_bytes.
struct RawPage {
  int rows, cols;
  float value;
};

void write_raw_tiff(const fs::path& path, const std::vector<RawPage>& pages, int sample_format,
                    bool directories_first, size_t keep_bytes = std::numeric_limits<size_t>::max()) {
  std::vector<uint8_t> out{'I', 'I', 42, 0, 0, 0, 0, 0};
  auto put = [&out](uint64_t v, int bytes, size_t at = std::numeric_limits<size_t>::max()) {
    for (int k = 0; k < bytes; ++k) {
      const uint8_t b = static_cast<uint8_t>(v >> (8 * k));
      if (at == std::numeric_limits<size_t>::max()) {
        out.push_back(b);
      } else {
        out[at + k] = b;
      }
    }
  };
  constexpr int kTags = 10;
  constexpr size_t kDirectoryBytes = 2 + 12 * kTags + 4;
  auto pixel_bytes = [](const RawPage& p) { return static_cast<size_t>(p.rows) * p.cols * 4; };
  // Where each page's pixels and directory go.
  std::vector<size_t> data_at, directory_at;
  size_t at = 8;
  for (const RawPage& p : pages) {
    if (directories_first) {
      directory_at.push_back(at);
      at += kDirectoryBytes;
    } else {
      data_at.push_back(at);
      directory_at.push_back(at + pixel_bytes(p));
      at += pixel_bytes(p) + kDirectoryBytes;
    }
  }
  if (directories_first) {
    for (const RawPage& p : pages) {
      data_at.push_back(at);
      at += pixel_bytes(p);
    }
  }
  out.resize(at);
  put(directory_at.front(), 4, 4);
  for (size_t k = 0; k < pages.size(); ++k) {
    const RawPage& p = pages[k];
    const uint64_t tags[kTags][4] = {{256, 4, 1, uint64_t(p.cols)},  {257, 4, 1, uint64_t(p.rows)},
                                     {258, 3, 1, 32},                {259, 3, 1, 1},
                                     {262, 3, 1, 1},                 {273, 4, 1, data_at[k]},
                                     {277, 3, 1, 1},                 {278, 4, 1, uint64_t(p.rows)},
                                     {279, 4, 1, pixel_bytes(p)},    {339, 3, 1, uint64_t(sample_format)}};
    size_t d = directory_at[k];
    put(kTags, 2, d);
    d += 2;
    for (const auto& t : tags) {
      put(t[0], 2, d);
      put(t[1], 2, d + 2);
      put(t[2], 4, d + 4);
      put(t[3], t[1] == 3 ? 2 : 4, d + 8);
      d += 12;
    }
    put(k + 1 < pages.size() ? directory_at[k + 1] : 0, 4, d);
    for (int v = 0; v < p.rows * p.cols; ++v) {
      uint32_t bits = 0;
      if (sample_format == 3) {
        std::memcpy(&bits, &p.value, 4);
      } else {
        bits = static_cast<uint32_t>(p.value);
      }
      put(bits, 4, data_at[k] + 4 * v);
    }
  }
  out.resize(std::min(out.size(), keep_bytes));
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(out.data()),
                                              static_cast<std::streamsize>(out.size()));
}

std::vector<RawPage> ten_pages() {
  std::vector<RawPage> pages;
  for (int k = 0; k < 10; ++k) pages.push_back({6, 8, float(k)});
  return pages;
}

// Bytes of a directory and of one page's pixels in ten_pages().
constexpr size_t kDirectory = 126, kPixels = 6 * 8 * 4;

// Reads path expecting a ScanError holding every word, and nothing of
// OpenCV's own on stderr.
void expect_refused(const fs::path& path, std::initializer_list<std::string> words) {
  ::testing::internal::CaptureStderr();
  try {
    read_tiff_pages(path);
    ADD_FAILURE() << "expected ScanError";
  } catch (const ScanError& e) {
    for (const std::string& word : words) {
      EXPECT_NE(std::string(e.what()).find(word), std::string::npos) << "'" << word << "' not in: " << e.what();
    }
  }
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
}

TEST_F(TiffIoTest, RawTiffHelperWritesWhatOpenCvReads) {
  write_raw_tiff(dir_ / "after.tif", ten_pages(), 3, false);
  write_raw_tiff(dir_ / "first.tif", ten_pages(), 3, true);
  for (const char* name : {"after.tif", "first.tif"}) {
    const auto pages = read_tiff_pages(dir_ / name);
    ASSERT_EQ(pages.size(), 10u) << name;
    EXPECT_EQ(pages[9].at<float>(5, 7), 9.0f) << name;
  }
}

// Directories first: OpenCV decodes pages 0..5 and returns true.
TEST_F(TiffIoTest, TruncatedMultiPageTiffWithDirectoriesFirstIsRefused) {
  // The cut falls inside page 6's pixels.
  write_raw_tiff(dir_ / "flat.tif", ten_pages(), 3, true, 8 + 10 * kDirectory + 6 * kPixels + 100);
  expect_refused(dir_ / "flat.tif", {"flat.tif", "truncated or damaged", "lists 10 pages",
                                     "only 6 could be read", "re-copy or rewrite"});
}

// Each directory after its page (OpenCV's own layout): the cut loses the
// directories after it and libtiff stops quietly at the last whole one.
TEST_F(TiffIoTest, TruncatedMultiPageTiffWithDirectoriesAfterDataIsRefused) {
  // The cut falls inside page 8's pixels, before its directory.
  write_raw_tiff(dir_ / "dark.tif", ten_pages(), 3, false, 8 + 8 * (kPixels + kDirectory) + 100);
  expect_refused(dir_ / "dark.tif", {"dark.tif", "truncated or damaged", "lists at least 9 pages",
                                     "only 8 could be read", "re-copy or rewrite"});
}

TEST_F(TiffIoTest, TruncatedOpenCvWrittenStackIsRefused) {
  std::vector<cv::Mat> pages;
  for (int k = 0; k < 10; ++k) pages.push_back(ramp_float(16, 16, float(k)));
  write_tiff_pages(dir_ / "p.tif", pages);
  fs::resize_file(dir_ / "p.tif", fs::file_size(dir_ / "p.tif") * 8 / 10);
  expect_refused(dir_ / "p.tif", {"p.tif", "truncated or damaged", "could be read", "re-copy"});
}

TEST_F(TiffIoTest, Uint32TiffNamesThePixelType) {
  write_raw_tiff(dir_ / "counts.tif", {{4, 4, 7.0f}}, 1, false);
  expect_refused(dir_ / "counts.tif", {"counts.tif", "uint32", "float32, uint16 or uint8"});
}

TEST_F(TiffIoTest, NotATiffIsScanError) {
  std::ofstream(dir_ / "junk.tif") << "this is not a tiff";
  EXPECT_THROW(read_tiff_pages(dir_ / "junk.tif"), ScanError);
}

// p_10.tif sorts before p_2.tif: the views would be taken out of order.
TEST_F(TiffIoTest, FolderWithUnpaddedNumbersIsRefusedNamingTwoFiles) {
  fs::create_directories(dir_ / "stack");
  for (int k = 0; k < 20; ++k) {
    write_tiff_pages(dir_ / "stack" / ("p_" + std::to_string(k) + ".tif"), {ramp_float(2, 3, float(k))});
  }
  try {
    read_tiff_folder(dir_ / "stack");
    FAIL() << "expected ScanError";
  } catch (const ScanError& e) {
    const std::string message = e.what();
    for (const char* word : {"stack", "'p_19.tif' comes before 'p_2.tif'", "zero-pad", "p_0002.tif"}) {
      EXPECT_NE(message.find(word), std::string::npos) << "'" << word << "' not in: " << message;
    }
  }
  // Flat and dark frames are averaged: their order does not matter.
  EXPECT_EQ(read_tiff_folder(dir_ / "stack", FileOrder::irrelevant).size(), 20u);
}

TEST_F(TiffIoTest, ZeroPaddedAndSingleDigitNamesKeepTheirOrder) {
  fs::create_directories(dir_ / "padded");
  for (int k = 0; k < 12; ++k) {
    const std::string number = std::to_string(k);
    write_tiff_pages(dir_ / "padded" / ("p_" + std::string(4 - number.size(), '0') + number + ".tif"),
                     {ramp_float(2, 3, float(k))});
  }
  // Another pattern beside them is not compared with p_NNNN.
  write_tiff_pages(dir_ / "padded" / "q_7.tif", {ramp_float(2, 3, 12.0f)});
  const auto pages = read_tiff_folder(dir_ / "padded");
  ASSERT_EQ(pages.size(), 13u);
  for (int k = 0; k < 13; ++k) EXPECT_FLOAT_EQ(pages[k].at<float>(0, 0), float(k));
}

// Names by angle (p_0.25.tif ... p_1.0.tif) are in order: the digits after
// a decimal point are a fraction, not a number to pad.
TEST_F(TiffIoTest, DecimalNumbersInNamesKeepTheirOrder) {
  fs::create_directories(dir_ / "angles");
  const char* names[] = {"p_0.25.tif", "p_0.5.tif", "p_0.75.tif", "p_1.0.tif", "p_1.25.tif"};
  for (int k = 0; k < 5; ++k) write_tiff_pages(dir_ / "angles" / names[k], {ramp_float(2, 3, float(k))});
  const auto pages = read_tiff_folder(dir_ / "angles");
  ASSERT_EQ(pages.size(), 5u);
  for (int k = 0; k < 5; ++k) EXPECT_FLOAT_EQ(pages[k].at<float>(0, 0), float(k));
}

TEST_F(TiffIoTest, EmptyOrMissingFolderIsScanError) {
  fs::create_directories(dir_ / "empty");
  try {
    read_tiff_folder(dir_ / "empty");
    FAIL() << "expected ScanError";
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("no .tif"), std::string::npos);
  }
  EXPECT_THROW(read_tiff_folder(dir_ / "absent"), ScanError);
}

TEST_F(TiffIoTest, MultiPageFileInFolderIsScanError) {
  fs::create_directories(dir_ / "stack");
  write_tiff_pages(dir_ / "stack" / "a.tif",
                   {ramp_float(2, 2, 0), ramp_float(2, 2, 1)});
  EXPECT_THROW(read_tiff_folder(dir_ / "stack"), ScanError);
}

TEST_F(TiffIoTest, WriteRejectsBadInput) {
  EXPECT_THROW(write_tiff_pages(dir_ / "p.png", {ramp_float(2, 2, 0)}),
               std::runtime_error);
  EXPECT_THROW(write_tiff_pages(dir_ / "p.tif", {}), std::runtime_error);
  EXPECT_THROW(write_tiff_pages(dir_ / "p.tif", {cv::Mat(2, 2, CV_64F)}),
               std::runtime_error);
  EXPECT_FALSE(fs::exists(dir_ / "p.tif"));
}

TEST_F(TiffIoTest, WriteIntoMissingFolderFailsClearly) {
  try {
    write_tiff_pages(dir_ / "nope" / "p.tif", {ramp_float(2, 2, 0)});
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("p.tif"), std::string::npos) << message;
    EXPECT_NE(message.find("No such file or directory"), std::string::npos)
        << message;
  }
}

TEST(PixelTypeName, NamesDepthAndChannels) {
  EXPECT_EQ(pixel_type_name(cv::Mat(1, 1, CV_32F)), "float32");
  EXPECT_EQ(pixel_type_name(cv::Mat(1, 1, CV_16U)), "uint16");
  EXPECT_EQ(pixel_type_name(cv::Mat(1, 1, CV_8UC3)), "uint8 x 3 channels");
}

}  // namespace
}  // namespace dxct::storage
