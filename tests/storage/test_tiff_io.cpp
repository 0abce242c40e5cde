#include "storage/tiff_io.h"

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <fstream>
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

TEST_F(TiffIoTest, NotATiffIsScanError) {
  std::ofstream(dir_ / "junk.tif") << "this is not a tiff";
  EXPECT_THROW(read_tiff_pages(dir_ / "junk.tif"), ScanError);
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
