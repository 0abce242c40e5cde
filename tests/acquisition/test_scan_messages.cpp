// Tests for acquisition/replay/scan_messages.cpp: a recorded scan folder as
// the messages `dxct replay` sends.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <string>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "acquisition/replay/scan_messages.h"
#include "storage/scan_folder.h"
#include "storage/tiff_io.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::acquisition {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const json kCircular{{"type", "cone3d"},
                     {"detector", {{"rows", 4}, {"cols", 6}, {"spacing_mm", {0.3, 0.25}}}},
                     {"angles_rad", {0.0, 0.7, 2.1}},
                     {"source_origin_mm", 50.0},
                     {"origin_detector_mm", 30.0}};

class ScanMessages : public test_support::TempDirTest {
 protected:
  // A 3-view cone scan of 4 x 6 pixels (log data) with the given geometry.
  fs::path write_scan(const std::string& name, const json& geometry) {
    const fs::path folder = dir_ / name;
    fs::create_directories(folder);
    std::vector<cv::Mat> pages;
    for (int p = 0; p < 3; ++p) pages.emplace_back(4, 6, CV_32F, cv::Scalar(0.1 * p));
    storage::write_tiff_pages(folder / "projections.tif", pages);
    const json scan{{"geometry", geometry},
                    {"volume", {{"shape", {4, 4, 4}}, {"voxel_mm", 1.0}}},
                    {"materials", {{{"name", "air"}, {"mu_per_mm", 0.0}}, {{"name", "al"}, {"mu_per_mm", 0.05}}}},
                    {"data", {{"kind", "log"}, {"projections", "projections.tif"}}}};
    std::ofstream(folder / "scan.json") << scan.dump(2);
    return folder;
  }

  // A 3-view intensity scan on the kCircular detector (4 x 6) whose
  // projection, flat and dark pages have the given sizes.
  fs::path write_intensity_scan(const std::string& name, cv::Size projection, cv::Size flat, cv::Size dark) {
    const fs::path folder = write_scan(name, kCircular);
    storage::write_tiff_pages(folder / "projections.tif",
                              std::vector<cv::Mat>(3, cv::Mat(projection, CV_16U, cv::Scalar(500))));
    storage::write_tiff_pages(folder / "flat.tif", {cv::Mat(flat, CV_16U, cv::Scalar(1000))});
    storage::write_tiff_pages(folder / "dark.tif", {cv::Mat(dark, CV_16U, cv::Scalar(10))});
    json scan = json::parse(std::ifstream(folder / "scan.json"));
    scan["data"] = {{"kind", "intensity"}, {"projections", "projections.tif"}, {"flat", "flat.tif"}, {"dark", "dark.tif"}};
    std::ofstream(folder / "scan.json") << scan.dump(2);
    return folder;
  }

  static std::vector<protocol::FrameMessage> projections(const std::vector<protocol::Message>& messages) {
    std::vector<protocol::FrameMessage> out;
    for (const auto& m : messages) {
      if (const auto* f = std::get_if<protocol::FrameMessage>(&m)) out.push_back(*f);
    }
    return out;
  }
};

// Expects scan_folder_messages to refuse the scan with every word.
void expect_refused(const fs::path& scan, std::initializer_list<const char*> words) {
  try {
    scan_folder_messages(scan);
    ADD_FAILURE() << "expected ScanError";
  } catch (const storage::ScanError& e) {
    for (const char* word : words) {
      EXPECT_NE(std::string(e.what()).find(word), std::string::npos) << "'" << word << "' not in: " << e.what();
    }
  }
}

// A frame is the detector's size or the scan is refused, as `dxct
// reconstruct` refuses it: slicing pages into detector-high blocks would
// send a cropped scan that the server records without a word.
TEST_F(ScanMessages, PagesTallerThanTheDetectorAreRefusedNotCropped) {
  expect_refused(write_intensity_scan("tall", {6, 6}, {6, 4}, {6, 4}),
                 {"data.projections", "page 0 does not match geometry.detector", "[4 x 6]", "[6 x 6]"});
}

TEST_F(ScanMessages, FlatTallerThanTheDetectorIsRefused) {
  expect_refused(write_intensity_scan("tall_flat", {6, 4}, {6, 8}, {6, 4}),
                 {"data.flat", "flat.tif", "does not match geometry.detector", "[4 x 6]", "[8 x 6]"});
}

// Too short, the flat would give no frame at all, and the server would
// later refuse the scan for "missing" flats.
TEST_F(ScanMessages, FlatShorterThanTheDetectorIsRefused) {
  expect_refused(write_intensity_scan("short_flat", {6, 4}, {6, 2}, {6, 4}),
                 {"data.flat", "flat.tif", "does not match geometry.detector", "[4 x 6]", "[2 x 6]"});
}

// scan.json is read as `dxct reconstruct` reads it, with the same messages.
TEST_F(ScanMessages, AScanJsonTheParserCannotHoldIsRefusedNamingTheFile) {
  const fs::path scan = write_scan("overflow", kCircular);
  std::ofstream(scan / "scan.json") << "{\"geometry\": {\"source_origin_mm\": 1e999}}";
  expect_refused(scan, {"scan.json", "1e999", "fix the value"});
  std::ofstream(scan / "scan.json") << "{\"geometry\": {}}";
  expect_refused(scan, {"scan.json: ", "geometry.type"});
}

TEST_F(ScanMessages, AnIntensityScanSendsItsDarkAndFlatFrames) {
  const std::vector<protocol::Message> messages =
      scan_folder_messages(write_intensity_scan("ok", {6, 4}, {6, 4}, {6, 4}));
  const std::vector<protocol::FrameMessage> frames = projections(messages);
  ASSERT_EQ(frames.size(), 5u);
  EXPECT_EQ(frames[0].kind, protocol::FrameKind::dark);
  EXPECT_EQ(frames[1].kind, protocol::FrameKind::flat);
  for (const auto& f : frames) {
    EXPECT_EQ(f.rows, 4u);
    EXPECT_EQ(f.cols, 6u);
  }
  const auto& end = std::get<protocol::EndOfScanMessage>(messages.back());
  EXPECT_EQ(end.dark_count, 1u);
  EXPECT_EQ(end.flat_count, 1u);
  EXPECT_FALSE(json::parse(std::get<protocol::ScanHeaderMessage>(messages.front()).json)["data"].contains(
      "saturation_counts"));
}

// The header carries what preprocessing needs: a server that records a
// replay masks the same saturated pixels as `dxct reconstruct` of the scan.
TEST_F(ScanMessages, TheHeaderCarriesTheSaturationCounts) {
  const fs::path folder = write_intensity_scan("saturated", {6, 4}, {6, 4}, {6, 4});
  json scan = json::parse(std::ifstream(folder / "scan.json"));
  scan["data"]["saturation_counts"] = 4000;
  std::ofstream(folder / "scan.json") << scan.dump(2);
  const std::vector<protocol::Message> messages = scan_folder_messages(folder);
  const json header = json::parse(std::get<protocol::ScanHeaderMessage>(messages.front()).json);
  EXPECT_EQ(header["data"]["saturation_counts"], 4000.0);
}

// A circular scan goes out as a rotation stage sends it: the header with
// the pixel pitch and source distances, every frame with its angle; the
// header plus the angles mean exactly the recorded rays.
TEST_F(ScanMessages, ACircularScanSendsAnglesAndTheHeaderHoldsItsGeometry) {
  const fs::path scan = write_scan("circular", kCircular);
  const std::vector<protocol::Message> messages = scan_folder_messages(scan);
  const auto* header = std::get_if<protocol::ScanHeaderMessage>(&messages.front());
  ASSERT_NE(header, nullptr);
  const json h = json::parse(header->json);
  EXPECT_EQ(h["geometry"]["detector"]["spacing_mm"], json({0.3, 0.25}));
  EXPECT_EQ(h["geometry"]["source_origin_mm"], 50.0);
  EXPECT_EQ(h["geometry"]["origin_detector_mm"], 30.0);
  EXPECT_FALSE(h["geometry"].contains("angles_rad"));  // they come with the frames
  const std::vector<protocol::FrameMessage> frames = projections(messages);
  ASSERT_EQ(frames.size(), 3u);
  json geometry = h["geometry"];
  geometry["angles_rad"] = json::array();
  for (size_t p = 0; p < frames.size(); ++p) {
    ASSERT_TRUE(frames[p].angle_rad.has_value()) << p;
    EXPECT_FALSE(frames[p].geometry_vector.has_value()) << p;
    EXPECT_EQ(frames[p].index, p);
    geometry["angles_rad"].push_back(*frames[p].angle_rad);
  }
  json sent = json::parse(std::ifstream(scan / "scan.json"));
  const storage::ScanHeader recorded = storage::parse_scan_header(sent);
  sent["geometry"] = geometry;
  const storage::ScanHeader rebuilt = storage::parse_scan_header(sent);
  ASSERT_EQ(rebuilt.geometry.vectors.size(), recorded.geometry.vectors.size());
  for (size_t p = 0; p < recorded.geometry.vectors.size(); ++p) {
    for (size_t k = 0; k < 12; ++k) {
      EXPECT_DOUBLE_EQ(rebuilt.geometry.vectors[p][k], recorded.geometry.vectors[p][k]) << p << ", " << k;
    }
  }
}

// A scan given by vectors sends each frame's vector and no pixel pitch.
TEST_F(ScanMessages, AVectorScanSendsEachFramesVector) {
  const storage::ScanHeader circular = storage::parse_scan_header(
      json::parse(std::ifstream(write_scan("circular", kCircular) / "scan.json")));
  const json vectors = storage::to_json(circular)["geometry"];
  ASSERT_TRUE(vectors.contains("vectors"));
  const std::vector<protocol::Message> messages = scan_folder_messages(write_scan("vectors", vectors));
  const json h = json::parse(std::get<protocol::ScanHeaderMessage>(messages.front()).json);
  EXPECT_FALSE(h["geometry"]["detector"].contains("spacing_mm"));
  EXPECT_FALSE(h["geometry"].contains("source_origin_mm"));
  const std::vector<protocol::FrameMessage> frames = projections(messages);
  ASSERT_EQ(frames.size(), 3u);
  for (size_t p = 0; p < frames.size(); ++p) {
    EXPECT_FALSE(frames[p].angle_rad.has_value());
    ASSERT_TRUE(frames[p].geometry_vector.has_value());
    for (size_t k = 0; k < 12; ++k) EXPECT_DOUBLE_EQ((*frames[p].geometry_vector)[k], circular.geometry.vectors[p][k]);
  }
}

}  // namespace
}  // namespace dxct::acquisition
