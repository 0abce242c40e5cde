#include "storage/scan_folder.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/temp_dir_test.h"
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kPi = 3.14159265358979323846;

class ScanFolderTest : public dxct::test_support::TempDirTest {
 protected:

  void write_json(const json& j, const fs::path& folder) {
    fs::create_directories(folder);
    std::ofstream(folder / "scan.json") << j.dump(2);
  }
  void write_json(const json& j) { write_json(j, dir_); }

  // Writes scan.json and the projection data it names, then reads it back
  // expecting a ScanError whose message holds every word.
  void expect_error(std::initializer_list<const char*> words) {
    try {
      read_scan_folder(dir_);
      ADD_FAILURE() << "expected ScanError";
    } catch (const ScanError& e) {
      const std::string message = e.what();
      for (const char* word : words) {
        EXPECT_NE(message.find(word), std::string::npos)
            << "'" << word << "' not in: " << message;
      }
    }
  }

  std::vector<std::string> entries(const fs::path& folder) const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(folder)) {
      names.push_back(e.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    return names;
  }

};

std::vector<double> linspace_angles(int n) {
  std::vector<double> a;
  for (int k = 0; k < n; ++k) a.push_back(kPi * k / n);
  return a;
}

// A valid 2D log scan: parallel2d, 4 angles, 8 columns, 6 x 6 volume.
json base_2d() {
  return json{
      {"geometry",
       {{"type", "parallel2d"},
        {"angles_rad", linspace_angles(4)},
        {"detector", {{"cols", 8}, {"spacing_mm", 1.0}}}}},
      {"volume", {{"shape", {6, 6}}, {"voxel_mm", 1.0}}},
      {"materials",
       {{{"name", "air"}, {"mu_per_mm", 0.0}},
        {{"name", "aluminium"}, {"mu_per_mm", 0.05}}}},
      {"data", {{"kind", "log"}, {"projections", "projections.tif"}}}};
}

// A valid 3D log scan: cone3d, 5 angles, 3 x 4 detector, 2 x 3 x 4 volume.
json base_3d() {
  return json{
      {"geometry",
       {{"type", "cone3d"},
        {"angles_rad", linspace_angles(5)},
        {"source_origin_mm", 100.0},
        {"origin_detector_mm", 50.0},
        {"detector", {{"rows", 3}, {"cols", 4}, {"spacing_mm", {0.5, 0.25}}}}}},
      {"volume", {{"shape", {2, 3, 4}}, {"voxel_mm", {0.5, 0.25, 0.125}}}},
      {"materials",
       {{{"name", "air"}, {"mu_per_mm", 0.0}},
        {{"name", "plastic"}, {"mu_per_mm", 0.02}},
        {{"name", "steel"}, {"mu_per_mm", 0.5}}}},
      {"data", {{"kind", "log"}, {"projections", "projections.tif"}}}};
}

cv::Mat float_page(int rows, int cols, float value) {
  return cv::Mat(rows, cols, CV_32F, cv::Scalar(value));
}

std::vector<float> random_values(size_t n, float lo, float hi,
                                 unsigned seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> dist(lo, hi);
  std::vector<float> v(n);
  for (float& x : v) x = dist(rng);
  return v;
}

void expect_same_header(const ScanHeader& a, const ScanHeader& b) {
  EXPECT_EQ(a.geometry.type, b.geometry.type);
  EXPECT_EQ(a.geometry.rows, b.geometry.rows);
  EXPECT_EQ(a.geometry.cols, b.geometry.cols);
  ASSERT_EQ(a.geometry.vectors.size(), b.geometry.vectors.size());
  for (size_t p = 0; p < a.geometry.vectors.size(); ++p) {
    for (size_t k = 0; k < 12; ++k) {
      // Exact: to_json must round-trip doubles bit for bit.
      EXPECT_EQ(a.geometry.vectors[p][k], b.geometry.vectors[p][k])
          << "projection " << p << " entry " << k;
    }
  }
  EXPECT_EQ(a.volume.nz, b.volume.nz);
  EXPECT_EQ(a.volume.ny, b.volume.ny);
  EXPECT_EQ(a.volume.nx, b.volume.nx);
  EXPECT_EQ(a.volume.vz_mm, b.volume.vz_mm);
  EXPECT_EQ(a.volume.vy_mm, b.volume.vy_mm);
  EXPECT_EQ(a.volume.vx_mm, b.volume.vx_mm);
  ASSERT_EQ(a.materials.size(), b.materials.size());
  for (size_t m = 0; m < a.materials.size(); ++m) {
    EXPECT_EQ(a.materials[m].name, b.materials[m].name);
    EXPECT_EQ(a.materials[m].mu_per_mm, b.materials[m].mu_per_mm);
  }
  EXPECT_EQ(a.data_kind, b.data_kind);
  EXPECT_EQ(a.projections, b.projections);
  EXPECT_EQ(a.flat, b.flat);
  EXPECT_EQ(a.dark, b.dark);
  EXPECT_EQ(a.truth, b.truth);
  EXPECT_EQ(a.saturation_counts, b.saturation_counts);
}

// ---------------------------------------------------------------------------
// Parsing.

TEST(ParseScanHeader, CircularParallel2dExpandsAsAstra) {
  ScanHeader h = parse_scan_header(base_2d());
  EXPECT_EQ(h.geometry.type, recon::GeometryType::parallel2d);
  EXPECT_EQ(h.geometry.rows, 1);
  EXPECT_EQ(h.geometry.cols, 8);
  ASSERT_EQ(h.geometry.projection_count(), 4);
  const auto& v = h.geometry.vectors[1];  // angle pi/4
  const double s = std::sin(kPi / 4), c = std::cos(kPi / 4);
  EXPECT_DOUBLE_EQ(v[0], s);
  EXPECT_DOUBLE_EQ(v[1], -c);
  EXPECT_DOUBLE_EQ(v[6], c);
  EXPECT_DOUBLE_EQ(v[7], s);
  EXPECT_EQ(v[11], 1.0);
  EXPECT_EQ(h.volume.nz, 1);
  EXPECT_EQ(h.volume.ny, 6);
  EXPECT_EQ(h.volume.nx, 6);
  EXPECT_EQ(h.data_kind, "log");
  EXPECT_TRUE(h.truth.empty());
  EXPECT_TRUE(std::isinf(h.saturation_counts));
}

TEST(ParseScanHeader, ConeSpacingIsRowThenColumn) {
  ScanHeader h = parse_scan_header(base_3d());
  const auto& v = h.geometry.vectors[0];  // angle 0
  EXPECT_DOUBLE_EQ(v[1], -100.0);        // source at -SO y
  EXPECT_DOUBLE_EQ(v[4], 50.0);          // detector at +OD y
  EXPECT_DOUBLE_EQ(v[6], 0.25);          // u: column spacing
  EXPECT_DOUBLE_EQ(v[11], 0.5);          // v: row spacing
  EXPECT_EQ(h.volume.nz, 2);
  EXPECT_EQ(h.volume.vz_mm, 0.5);
  EXPECT_EQ(h.volume.vy_mm, 0.25);
  EXPECT_EQ(h.volume.vx_mm, 0.125);
}

TEST(ParseScanHeader, Vectors2dMapToThreeDForm) {
  json j = base_2d();
  j["geometry"] = {{"type", "fan2d"},
                   {"detector", {{"cols", 8}}},
                   {"vectors",
                    {{0, -100, 0, 50, 1, 0}, {100, 0, -50, 0, 0, 1}}}};
  ScanHeader h = parse_scan_header(j);
  ASSERT_EQ(h.geometry.projection_count(), 2);
  const recon::ProjectionVector expected{100, 0, 0, -50, 0, 0,
                                         0,   1, 0, 0,   0, 1};
  EXPECT_EQ(h.geometry.vectors[1], expected);
}

TEST(ParseScanHeader, Vectors3dKeptAsGiven) {
  json j = base_3d();
  j["geometry"] = {
      {"type", "parallel3d"},
      {"detector", {{"rows", 3}, {"cols", 4}}},
      {"vectors", {{0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1},
                   {1, 0, 0, 0, 0, 0.5, 0, 1, 0, 0, 0, 2}}}};
  ScanHeader h = parse_scan_header(j);
  const recon::ProjectionVector expected{1, 0, 0, 0, 0, 0.5, 0, 1, 0, 0, 0, 2};
  EXPECT_EQ(h.geometry.vectors[1], expected);
}

TEST(ParseScanHeader, IntensityFieldsAndTruth) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"},
               {"projections", "raw"},
               {"flat", "flat.tif"},
               {"dark", "dark.tif"},
               {"saturation_counts", 60000}};
  j["truth"] = "truth.tif";
  ScanHeader h = parse_scan_header(j);
  EXPECT_EQ(h.data_kind, "intensity");
  EXPECT_EQ(h.flat, "flat.tif");
  EXPECT_EQ(h.dark, "dark.tif");
  EXPECT_EQ(h.saturation_counts, 60000.0);
  EXPECT_EQ(h.truth, "truth.tif");
}

// data.projection_indices (the scan store's record of each frame's index):
// one per projection, increasing, round-tripped by to_json; anything else is
// refused with the key's name.
TEST(ParseScanHeader, ProjectionIndicesOnePerProjectionIncreasing) {
  json j = base_2d();  // 4 projections
  j["data"]["projection_indices"] = {0, 2, 7, 9};
  const ScanHeader h = parse_scan_header(j);
  EXPECT_EQ(h.projection_indices, (std::vector<int64_t>{0, 2, 7, 9}));
  EXPECT_EQ(to_json(h)["data"]["projection_indices"], json({0, 2, 7, 9}));
  EXPECT_FALSE(to_json(parse_scan_header(base_2d()))["data"].contains("projection_indices"));
  for (const json& bad : {json({0, 2, 7}), json({0, 2, 2, 9}), json({0, -1, 7, 9}), json({0, 1.5, 7, 9}), json({0, 1, 2, 1000000}),
                          json("0,1,2,3")}) {
    j["data"]["projection_indices"] = bad;
    try {
      parse_scan_header(j);
      ADD_FAILURE() << "accepted " << bad.dump();
    } catch (const ScanError& e) {
      EXPECT_NE(std::string(e.what()).find("data.projection_indices"), std::string::npos) << e.what();
    }
  }
}

TEST(ToJson, WritesVectorsWithSixOrTwelveNumbers) {
  json j2 = to_json(parse_scan_header(base_2d()));
  EXPECT_FALSE(j2["geometry"].contains("angles_rad"));
  ASSERT_EQ(j2["geometry"]["vectors"].size(), 4u);
  for (const auto& row : j2["geometry"]["vectors"]) EXPECT_EQ(row.size(), 6u);
  EXPECT_FALSE(j2["geometry"]["detector"].contains("rows"));
  EXPECT_EQ(j2["volume"]["shape"], json({6, 6}));

  json j3 = to_json(parse_scan_header(base_3d()));
  ASSERT_EQ(j3["geometry"]["vectors"].size(), 5u);
  for (const auto& row : j3["geometry"]["vectors"]) EXPECT_EQ(row.size(), 12u);
  EXPECT_EQ(j3["geometry"]["detector"]["rows"], 3);
  EXPECT_EQ(j3["volume"]["shape"], json({2, 3, 4}));
  EXPECT_EQ(j3["volume"]["voxel_mm"], json({0.5, 0.25, 0.125}));
}

TEST(ToJson, RoundTripsThroughTextExactly) {
  for (const json& source : {base_2d(), base_3d()}) {
    ScanHeader h = parse_scan_header(source);
    ScanHeader back = parse_scan_header(json::parse(to_json(h).dump()));
    expect_same_header(h, back);
  }
}

TEST(ScanFormatDoc, EveryJsonExampleParses) {
  const char* source = std::getenv("DXCT_SOURCE_DIR");
  if (source == nullptr) GTEST_SKIP() << "DXCT_SOURCE_DIR not set";
  std::ifstream in(fs::path(source) / "docs" / "scan_format.md");
  ASSERT_TRUE(in) << "docs/scan_format.md not found under " << source;
  std::string line, block;
  bool inside = false;
  int parsed = 0;
  while (std::getline(in, line)) {
    if (!inside && line == "```json") {
      inside = true;
      block.clear();
    } else if (inside && line == "```") {
      inside = false;
      EXPECT_NO_THROW(parse_scan_header(json::parse(block))) << block;
      ++parsed;
    } else if (inside) {
      block += line + "\n";
    }
  }
  EXPECT_GE(parsed, 2);
}

// Every bad scan.json is refused with a message naming the JSON path.
struct BadHeaderCase {
  const char* name;
  std::function<void(json&)> edit;
  std::vector<const char*> words;
};

TEST(ParseScanHeader, BadFieldsNameThePathAndTheFix) {
  const std::vector<BadHeaderCase> cases{
      {"not an object", [](json& j) { j = json::array(); },
       {"JSON object"}},
      {"missing geometry", [](json& j) { j.erase("geometry"); },
       {"lacks geometry"}},
      {"missing cols",
       [](json& j) { j["geometry"]["detector"].erase("cols"); },
       {"geometry.detector.cols"}},
      {"string cols",
       [](json& j) { j["geometry"]["detector"]["cols"] = "8"; },
       {"geometry.detector.cols", "positive integer", "\"8\""}},
      {"zero cols", [](json& j) { j["geometry"]["detector"]["cols"] = 0; },
       {"geometry.detector.cols", "positive integer"}},
      {"unknown type", [](json& j) { j["geometry"]["type"] = "helical"; },
       {"geometry.type", "helical", "parallel2d, fan2d, parallel3d, cone3d"}},
      {"type not a string", [](json& j) { j["geometry"]["type"] = 3; },
       {"geometry.type", "string"}},
      {"rows in 2D", [](json& j) { j["geometry"]["detector"]["rows"] = 4; },
       {"geometry.detector.rows", "2D"}},
      {"both angles and vectors",
       [](json& j) { j["geometry"]["vectors"] = {{0, 1, 0, 0, 1, 0}}; },
       {"both angles_rad and vectors"}},
      {"neither angles nor vectors",
       [](json& j) { j["geometry"].erase("angles_rad"); },
       {"angles_rad", "vectors"}},
      {"angle not a number",
       [](json& j) { j["geometry"]["angles_rad"][2] = "x"; },
       {"geometry.angles_rad[2]", "number"}},
      {"empty angles",
       [](json& j) { j["geometry"]["angles_rad"] = json::array(); },
       {"geometry.angles_rad", "non-empty"}},
      {"missing spacing",
       [](json& j) { j["geometry"]["detector"].erase("spacing_mm"); },
       {"geometry.detector.spacing_mm"}},
      {"negative spacing",
       [](json& j) { j["geometry"]["detector"]["spacing_mm"] = -1; },
       {"geometry.detector.spacing_mm", "positive"}},
      {"fan without source distance",
       [](json& j) { j["geometry"]["type"] = "fan2d"; },
       {"geometry.source_origin_mm"}},
      {"short vector row",
       [](json& j) {
         j["geometry"].erase("angles_rad");
         j["geometry"]["detector"].erase("spacing_mm");
         j["geometry"]["vectors"] = {{0, 1, 0, 0, 1, 0}, {0, 1, 0, 0, 1}};
       },
       {"geometry.vectors[1]", "5 numbers", "needs 6",
        "[ray_x, ray_y, det_x, det_y, u_x, u_y]"}},
      {"zero u vector",
       [](json& j) {
         j["geometry"].erase("angles_rad");
         j["geometry"]["detector"].erase("spacing_mm");
         j["geometry"]["vectors"] = {{0, 1, 0, 0, 0, 0}};
       },
       {"geometry", "zero"}},
      {"unknown key",
       [](json& j) { j["geometry"]["detector"]["colls"] = 8; },
       {"unknown key 'geometry.detector.colls'", "cols"}},
      {"top-level typo", [](json& j) { j["truht"] = "truth.tif"; },
       {"unknown key 'truht'", "keys of scan.json", "truth"}},
      {"3D shape for 2D geometry",
       [](json& j) { j["volume"]["shape"] = {2, 6, 6}; },
       {"volume.shape", "[ny, nx]"}},
      {"zero voxel", [](json& j) { j["volume"]["voxel_mm"] = 0.0; },
       {"volume.voxel_mm", "positive"}},
      {"negative voxel entry",
       [](json& j) { j["volume"]["voxel_mm"] = {1.0, -0.5}; },
       {"volume.voxel_mm[1]", "positive"}},
      {"voxel list length",
       [](json& j) { j["volume"]["voxel_mm"] = {1.0, 1.0, 1.0}; },
       {"volume.voxel_mm", "3 entries"}},
      {"one material",
       [](json& j) { j["materials"] = {{{"name", "air"}, {"mu_per_mm", 0}}}; },
       {"materials", "at least two"}},
      {"repeated mu",
       [](json& j) { j["materials"][1]["mu_per_mm"] = 0.0; },
       {"materials", "distinct"}},
      {"material without mu",
       [](json& j) { j["materials"][1].erase("mu_per_mm"); },
       {"materials[1].mu_per_mm"}},
      {"unknown data kind", [](json& j) { j["data"]["kind"] = "raw"; },
       {"data.kind", "raw", "log, intensity"}},
      {"missing projections",
       [](json& j) { j["data"].erase("projections"); },
       {"data.projections"}},
      {"intensity without flat",
       [](json& j) {
         j["data"]["kind"] = "intensity";
         j["data"]["dark"] = "dark.tif";
       },
       {"data.flat"}},
      {"flat on log data", [](json& j) { j["data"]["flat"] = "flat.tif"; },
       {"data.flat", "intensity"}},
      {"truth not a string", [](json& j) { j["truth"] = 5; },
       {"truth", "string"}},
  };
  for (const auto& c : cases) {
    json j = base_2d();
    c.edit(j);
    try {
      parse_scan_header(j);
      ADD_FAILURE() << c.name << ": expected ScanError";
    } catch (const ScanError& e) {
      const std::string message = e.what();
      for (const char* word : c.words) {
        EXPECT_NE(message.find(word), std::string::npos)
            << c.name << ": '" << word << "' not in: " << message;
      }
    }
  }
}

TEST(ParseScanHeader, ThreeDRequiresRowsAndThreeEntryShape) {
  json j = base_3d();
  j["geometry"]["detector"].erase("rows");
  EXPECT_THROW(parse_scan_header(j), ScanError);
  j = base_3d();
  j["volume"]["shape"] = {3, 4};
  try {
    parse_scan_header(j);
    FAIL();
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("[nz, ny, nx]"), std::string::npos);
  }
  j = base_3d();
  j["geometry"]["detector"]["spacing_mm"] = {1.0, 2.0, 3.0};
  EXPECT_THROW(parse_scan_header(j), ScanError);
  j = base_3d();
  j["geometry"].erase("angles_rad");
  j["geometry"].erase("source_origin_mm");
  j["geometry"].erase("origin_detector_mm");
  j["geometry"]["detector"].erase("spacing_mm");
  j["geometry"]["vectors"] = {{0, -100, 0, 0, 50, 0, 1, 0, 0, 0, 0, 1},
                              {0, -100, 0, 0, 50, 0, 1, 0, 0, 0, 0}};
  try {
    parse_scan_header(j);
    FAIL();
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("needs 12"), std::string::npos)
        << e.what();
  }
}

// ---------------------------------------------------------------------------
// Round trips through a scan folder.

TEST_F(ScanFolderTest, LogRoundTrip2d) {
  json j = base_2d();
  j["geometry"]["type"] = "fan2d";
  j["geometry"]["source_origin_mm"] = 40.0;
  j["geometry"]["origin_detector_mm"] = 20.0;
  ScanHeader header = parse_scan_header(j);
  LogProjections data{random_values(4 * 8, -0.5f, 3.0f)};
  std::vector<uint8_t> truth(36);
  for (size_t k = 0; k < truth.size(); ++k) truth[k] = k % 2;
  write_scan_folder(dir_, header, data, truth);

  EXPECT_EQ(entries(dir_), (std::vector<std::string>{
                               "projections.tif", "scan.json", "truth.tif"}));
  auto pages = read_tiff_pages(dir_ / "projections.tif");
  ASSERT_EQ(pages.size(), 1u);  // 2D: one page [n_proj x cols]
  EXPECT_EQ(pages[0].rows, 4);
  EXPECT_EQ(pages[0].cols, 8);
  EXPECT_EQ(pages[0].depth(), CV_32F);

  Scan scan = read_scan_folder(dir_);
  header.truth = "truth.tif";
  expect_same_header(scan.header, header);
  EXPECT_EQ(scan.tau, data.tau);
  EXPECT_EQ(scan.weights, std::vector<float>(32, 1.0f));
  EXPECT_EQ(scan.invalid.total(), 0);
  EXPECT_EQ(scan.truth, truth);
}

TEST_F(ScanFolderTest, LogRoundTrip3d) {
  ScanHeader header = parse_scan_header(base_3d());
  LogProjections data{random_values(5 * 3 * 4, 0.0f, 2.0f)};
  std::vector<uint8_t> truth(2 * 3 * 4);
  for (size_t k = 0; k < truth.size(); ++k) truth[k] = k % 3;
  header.projections = "log/tau.tif";  // a sub-folder is created
  write_scan_folder(dir_, header, data, truth);

  auto pages = read_tiff_pages(dir_ / "log" / "tau.tif");
  ASSERT_EQ(pages.size(), 5u);  // 3D: one page per projection
  EXPECT_EQ(pages[0].rows, 3);
  EXPECT_EQ(pages[0].cols, 4);
  EXPECT_EQ(read_tiff_pages(dir_ / "truth.tif").size(), 2u);  // nz pages

  Scan scan = read_scan_folder(dir_);
  header.truth = "truth.tif";
  expect_same_header(scan.header, header);
  EXPECT_EQ(scan.tau, data.tau);
  EXPECT_EQ(scan.truth, truth);
}

TEST_F(ScanFolderTest, WrittenJsonHoldsVectorsOnly) {
  write_scan_folder(dir_, parse_scan_header(base_3d()),
                    LogProjections{std::vector<float>(60, 1.0f)});
  std::ifstream in(dir_ / "scan.json");
  json j = json::parse(in);
  EXPECT_FALSE(j["geometry"].contains("angles_rad"));
  EXPECT_EQ(j["geometry"]["vectors"][0].size(), 12u);
  EXPECT_FALSE(j.contains("truth"));
  EXPECT_FALSE(j["data"].contains("flat"));
}

TEST_F(ScanFolderTest, IntensityRoundTrip2dMatchesMinusLog) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  ScanHeader header = parse_scan_header(j);
  header.saturation_counts = 60000;
  IntensityProjections data;
  for (int c = 0; c < 8; ++c) {
    data.flat.push_back(static_cast<uint16_t>(50000 + 100 * c));
    data.dark.push_back(static_cast<uint16_t>(100 + c));
  }
  for (int p = 0; p < 4; ++p) {
    for (int c = 0; c < 8; ++c) {
      data.counts.push_back(static_cast<uint16_t>(1000 + 5000 * p + 300 * c));
    }
  }
  data.counts[3] = data.dark[3];  // zero counts after dark: invalid
  data.counts[8 + 2] = 0;         // below dark: invalid
  data.counts[16 + 5] = 61000;    // saturated
  write_scan_folder(dir_, header, data);

  auto dark_pages = read_tiff_pages(dir_ / "d.tif");
  ASSERT_EQ(dark_pages.size(), 1u);
  EXPECT_EQ(dark_pages[0].depth(), CV_16U);
  EXPECT_EQ(read_tiff_pages(dir_ / "p.tif")[0].depth(), CV_16U);

  Scan scan = read_scan_folder(dir_);
  expect_same_header(scan.header, [&] {
    ScanHeader h = header;
    h.data_kind = "intensity";
    return h;
  }());
  EXPECT_EQ(scan.invalid.non_positive, 2);
  EXPECT_EQ(scan.invalid.saturated, 1);
  EXPECT_EQ(scan.invalid.non_finite, 0);
  for (int p = 0; p < 4; ++p) {
    for (int c = 0; c < 8; ++c) {
      const size_t k = static_cast<size_t>(8 * p + c);
      const double i = data.counts[k], d = data.dark[c], f = data.flat[c];
      if (k == 3 || k == 10 || k == 21) {
        EXPECT_EQ(scan.weights[k], 0.0f) << k;
        EXPECT_EQ(scan.tau[k], 0.0f) << k;
      } else {
        EXPECT_EQ(scan.weights[k], 1.0f) << k;
        EXPECT_NEAR(scan.tau[k], -std::log((i - d) / (f - d)), 1e-5) << k;
      }
    }
  }

  // preprocessing.weights "transmission": the same depths, each valid ray
  // weighted by the fraction of the open beam that reached it.
  const Scan weighted = read_scan_folder(dir_, preprocessing::RayWeights::transmission);
  EXPECT_EQ(weighted.tau, scan.tau);
  for (int p = 0; p < 4; ++p) {
    for (int c = 0; c < 8; ++c) {
      const size_t k = static_cast<size_t>(8 * p + c);
      const double i = data.counts[k], d = data.dark[c], f = data.flat[c];
      const double expected = (k == 3 || k == 10 || k == 21) ? 0.0 : (i - d) / (f - d);
      EXPECT_NEAR(weighted.weights[k], expected, 1e-6) << k;
    }
  }
}

TEST_F(ScanFolderTest, IntensityRoundTrip3dMatchesMinusLog) {
  json j = base_3d();
  j["data"] = {{"kind", "intensity"}, {"projections", "counts.tif"},
               {"flat", "flat.tif"}, {"dark", "dark.tif"}};
  ScanHeader header = parse_scan_header(j);
  IntensityProjections data;
  for (int k = 0; k < 12; ++k) {
    data.flat.push_back(static_cast<uint16_t>(40000 + 10 * k));
    data.dark.push_back(static_cast<uint16_t>(200 + k));
  }
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> counts(1000, 39000);
  for (int k = 0; k < 60; ++k) data.counts.push_back(counts(rng));
  std::vector<uint8_t> truth(24, 2);
  write_scan_folder(dir_, header, data, truth);

  Scan scan = read_scan_folder(dir_);
  EXPECT_EQ(scan.header.data_kind, "intensity");
  EXPECT_EQ(scan.invalid.total(), 0);
  ASSERT_EQ(scan.tau.size(), 60u);
  for (size_t k = 0; k < 60; ++k) {
    const double i = data.counts[k], d = data.dark[k % 12],
                 f = data.flat[k % 12];
    EXPECT_NEAR(scan.tau[k], -std::log((i - d) / (f - d)), 1e-5) << k;
  }
  EXPECT_EQ(scan.truth, truth);
}

TEST_F(ScanFolderTest, FlatAndDarkAreAveragedOverPagesAndRows2d) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  write_json(j);
  write_tiff_pages(dir_ / "p.tif", {float_page(4, 8, 300.0f)});
  // flat: 2 pages of 3 rows, mean 1100; dark: 1 page of 2 rows, mean 100.
  cv::Mat flat_a = float_page(3, 8, 1000.0f);
  cv::Mat flat_b = float_page(3, 8, 1200.0f);
  cv::Mat dark = float_page(2, 8, 50.0f);
  dark.row(1).setTo(150.0f);
  write_tiff_pages(dir_ / "f.tif", {flat_a, flat_b});
  write_tiff_pages(dir_ / "d.tif", {dark});
  Scan scan = read_scan_folder(dir_);
  for (float t : scan.tau) EXPECT_NEAR(t, -std::log(200.0 / 1000.0), 1e-6);
}

TEST_F(ScanFolderTest, InvalidPixelsGetZeroWeightAndAreCounted) {
  // Float counts with NaN, inf and zero pixels.
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  write_json(j);
  cv::Mat counts = float_page(4, 8, 500.0f);
  counts.at<float>(0, 1) = std::numeric_limits<float>::quiet_NaN();
  counts.at<float>(1, 2) = std::numeric_limits<float>::infinity();
  counts.at<float>(2, 3) = 0.0f;
  counts.at<float>(3, 4) = 0.0f;
  write_tiff_pages(dir_ / "p.tif", {counts});
  write_tiff_pages(dir_ / "f.tif", {float_page(1, 8, 1000.0f)});
  write_tiff_pages(dir_ / "d.tif", {float_page(1, 8, 0.0f)});
  Scan scan = read_scan_folder(dir_);
  EXPECT_EQ(scan.invalid.non_finite, 2);
  EXPECT_EQ(scan.invalid.non_positive, 2);
  EXPECT_EQ(scan.invalid.total(), 4);
  for (size_t k : {1u, 10u, 19u, 28u}) {
    EXPECT_EQ(scan.weights[k], 0.0f) << k;
    EXPECT_EQ(scan.tau[k], 0.0f) << k;
  }
  EXPECT_NEAR(scan.tau[0], std::log(2.0), 1e-6);
  EXPECT_EQ(scan.weights[0], 1.0f);

  // Log data: NaN optical depths are masked and counted.
  LogProjections log{std::vector<float>(32, 0.5f)};
  log.tau[7] = std::numeric_limits<float>::quiet_NaN();
  log.tau[8] = -std::numeric_limits<float>::infinity();
  write_scan_folder(dir_ / "log", parse_scan_header(base_2d()), log);
  Scan log_scan = read_scan_folder(dir_ / "log");
  EXPECT_EQ(log_scan.invalid.non_finite, 2);
  EXPECT_EQ(log_scan.weights[7], 0.0f);
  EXPECT_EQ(log_scan.tau[8], 0.0f);
  EXPECT_EQ(log_scan.weights[9], 1.0f);
}

TEST_F(ScanFolderTest, ProjectionsFromFolderOfSinglePageTiffs) {
  json j = base_3d();
  j["data"]["projections"] = "frames";
  write_json(j);
  fs::create_directories(dir_ / "frames");
  for (int p = 0; p < 5; ++p) {
    write_tiff_pages(dir_ / "frames" / ("frame_" + std::to_string(p) + ".tif"),
                     {float_page(3, 4, 0.1f * p)});
  }
  Scan scan = read_scan_folder(dir_);
  ASSERT_EQ(scan.tau.size(), 60u);
  for (int p = 0; p < 5; ++p) EXPECT_FLOAT_EQ(scan.tau[12 * p + 5], 0.1f * p);
}

TEST_F(ScanFolderTest, SaturationCountsFromJson) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"},
               {"saturation_counts", 2000}};
  write_json(j);
  cv::Mat counts = float_page(4, 8, 500.0f);
  counts.at<float>(0, 0) = 2000.0f;
  write_tiff_pages(dir_ / "p.tif", {counts});
  // Column 3 of the flat is clipped in one of its two pages: its mean (1500)
  // would be too low, so that column is saturated in all 4 views.
  cv::Mat clipped = float_page(1, 8, 1000.0f);
  clipped.at<float>(0, 3) = 2000.0f;
  write_tiff_pages(dir_ / "f.tif", {float_page(1, 8, 1000.0f), clipped});
  write_tiff_pages(dir_ / "d.tif", {float_page(1, 8, 0.0f)});
  Scan scan = read_scan_folder(dir_);
  EXPECT_EQ(scan.invalid.saturated, 5);
  EXPECT_EQ(scan.weights[0], 0.0f);
  for (int view = 0; view < 4; ++view) EXPECT_EQ(scan.weights[8 * view + 3], 0.0f) << view;
  EXPECT_EQ(scan.weights[4], 1.0f);
  EXPECT_NEAR(scan.tau[4], std::log(2.0), 1e-6);

  // A flat pixel a sliver above its dark is dead in every view.
  cv::Mat weak = float_page(1, 8, 1000.0f);
  weak.at<float>(0, 6) = 1.0f;
  write_tiff_pages(dir_ / "f.tif", {weak});
  const Scan dead = read_scan_folder(dir_);
  EXPECT_EQ(dead.invalid.non_positive, 4);
  for (int view = 0; view < 4; ++view) EXPECT_EQ(dead.weights[8 * view + 6], 0.0f) << view;
}

// ---------------------------------------------------------------------------
// Bad scan folders.

TEST_F(ScanFolderTest, MissingFolder) {
  try {
    read_scan_folder(dir_ / "absent");
    FAIL();
  } catch (const ScanError& e) {
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("absent"), std::string::npos);
  }
}

TEST_F(ScanFolderTest, MissingScanJson) { expect_error({"no scan.json"}); }

TEST_F(ScanFolderTest, BadJsonIncludesParserMessage) {
  std::ofstream(dir_ / "scan.json") << "{\"geometry\": {\"type\": }";
  expect_error({"not valid JSON", "parse error", "line 1", "fix the syntax"});
}

// Valid syntax the parser cannot hold is no parse_error (out_of_range.406).
TEST_F(ScanFolderTest, NumberOverflowInScanJsonNamesTheFile) {
  std::string text = base_2d().dump();
  const std::string voxel = "\"voxel_mm\":1.0";
  ASSERT_NE(text.find(voxel), std::string::npos);
  text.replace(text.find(voxel), voxel.size(), "\"voxel_mm\":1e999");
  std::ofstream(dir_ / "scan.json") << text;
  expect_error({"scan.json", "1e999", "fix the value"});
}

TEST_F(ScanFolderTest, HeaderErrorsNameTheFile) {
  json j = base_2d();
  j["geometry"]["detector"].erase("cols");
  write_json(j);
  expect_error({"scan.json", "geometry.detector.cols"});
}

TEST_F(ScanFolderTest, MissingProjectionTiff) {
  write_json(base_2d());
  expect_error({"projections.tif", "not found"});
}

TEST_F(ScanFolderTest, TruncatedProjectionTiff) {
  write_json(base_2d());
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  fs::resize_file(dir_ / "projections.tif", 20);
  expect_error({"projections.tif", "truncated"});
}

// libtiff stops quietly where a multi-page file was cut: the flat would be
// averaged over the pages before the cut.
TEST_F(ScanFolderTest, TruncatedFlatIsRefusedNotAveraged) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  write_json(j);
  write_tiff_pages(dir_ / "p.tif", {float_page(4, 8, 500.0f)});
  write_tiff_pages(dir_ / "f.tif", std::vector<cv::Mat>(10, float_page(4, 8, 1000.0f)));
  write_tiff_pages(dir_ / "d.tif", {float_page(1, 8, 0.0f)});
  fs::resize_file(dir_ / "f.tif", fs::file_size(dir_ / "f.tif") * 8 / 10);
  expect_error({"f.tif", "truncated or damaged", "could be read", "re-copy"});
}

TEST_F(ScanFolderTest, ProjectionFolderWithUnpaddedNumbersIsRefused) {
  json j = base_3d();
  j["geometry"]["angles_rad"] = linspace_angles(12);
  j["data"]["projections"] = "frames";
  write_json(j);
  fs::create_directories(dir_ / "frames");
  for (int p = 0; p < 12; ++p) {
    write_tiff_pages(dir_ / "frames" / ("p_" + std::to_string(p) + ".tif"), {float_page(3, 4, 0.1f * p)});
  }
  expect_error({"frames", "'p_11.tif' comes before 'p_2.tif'", "zero-pad", "p_0002.tif"});
}

// Flat frames are averaged, so their file names need no padding.
TEST_F(ScanFolderTest, FlatFolderWithUnpaddedNumbersIsAveraged) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "flats"}, {"dark", "d.tif"}};
  write_json(j);
  write_tiff_pages(dir_ / "p.tif", {float_page(4, 8, 500.0f)});
  fs::create_directories(dir_ / "flats");
  for (int k = 0; k < 11; ++k) {
    write_tiff_pages(dir_ / "flats" / ("f_" + std::to_string(k) + ".tif"), {float_page(1, 8, 1000.0f)});
  }
  write_tiff_pages(dir_ / "d.tif", {float_page(1, 8, 0.0f)});
  const Scan scan = read_scan_folder(dir_);
  EXPECT_NEAR(scan.tau[0], -std::log(0.5f), 1e-6);
}

TEST_F(ScanFolderTest, DetectorColsMismatch2d) {
  write_json(base_2d());
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 10, 1.0f)});
  expect_error({"geometry.detector.cols", "expected", "[4 x 8]", "found",
                "[4 x 10]"});
}

TEST_F(ScanFolderTest, DetectorShapeMismatch3d) {
  write_json(base_3d());
  std::vector<cv::Mat> pages(5, float_page(4, 3, 1.0f));
  write_tiff_pages(dir_ / "projections.tif", pages);
  expect_error({"geometry.detector", "expected", "[3 x 4]", "found",
                "[4 x 3]"});
}

TEST_F(ScanFolderTest, ProjectionCountMismatch2d) {
  json j = base_2d();
  j["geometry"]["angles_rad"] = linspace_angles(5);
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  expect_error({"holds 4 projections", "geometry has 5", "angles_rad"});
}

TEST_F(ScanFolderTest, ProjectionCountMismatch3d) {
  write_json(base_3d());
  std::vector<cv::Mat> pages(4, float_page(3, 4, 1.0f));
  write_tiff_pages(dir_ / "projections.tif", pages);
  expect_error({"holds 4 projections", "geometry has 5"});
}

TEST_F(ScanFolderTest, ProjectionsOfWrongPixelType) {
  write_json(base_2d());
  write_tiff_pages(dir_ / "projections.tif", {cv::Mat(4, 8, CV_8U, 1)});
  expect_error({"uint8", "float32 or uint16"});
}

TEST_F(ScanFolderTest, MissingFlatTiff) {
  json j = base_2d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  write_json(j);
  write_tiff_pages(dir_ / "p.tif", {float_page(4, 8, 500.0f)});
  write_tiff_pages(dir_ / "d.tif", {float_page(1, 8, 0.0f)});
  expect_error({"f.tif", "not found"});
}

TEST_F(ScanFolderTest, FlatShapeMismatch3d) {
  json j = base_3d();
  j["data"] = {{"kind", "intensity"}, {"projections", "p.tif"},
               {"flat", "f.tif"}, {"dark", "d.tif"}};
  write_json(j);
  write_tiff_pages(dir_ / "p.tif",
                   std::vector<cv::Mat>(5, float_page(3, 4, 500.0f)));
  write_tiff_pages(dir_ / "f.tif", {float_page(2, 4, 1000.0f)});
  write_tiff_pages(dir_ / "d.tif", {float_page(3, 4, 0.0f)});
  expect_error({"data.flat", "f.tif", "[3 x 4]", "[2 x 4]"});
}

TEST_F(ScanFolderTest, TruthShapeMismatch) {
  json j = base_2d();
  j["truth"] = "truth.tif";
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  write_tiff_pages(dir_ / "truth.tif", {cv::Mat(5, 6, CV_8U, cv::Scalar(0))});
  expect_error({"truth", "[5 x 6]", "expected", "[1 x 6 x 6]", "volume.shape"});
}

TEST_F(ScanFolderTest, TruthPageCountMismatch3d) {
  json j = base_3d();
  j["truth"] = "truth.tif";
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif",
                   std::vector<cv::Mat>(5, float_page(3, 4, 1.0f)));
  write_tiff_pages(dir_ / "truth.tif", {cv::Mat(3, 4, CV_8U, cv::Scalar(0))});
  expect_error({"truth", "1 pages", "[2 x 3 x 4]"});
}

TEST_F(ScanFolderTest, TruthLabelOutOfRange) {
  json j = base_2d();
  j["truth"] = "truth.tif";
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  cv::Mat labels(6, 6, CV_8U, cv::Scalar(1));
  labels.at<uint8_t>(2, 4) = 3;
  write_tiff_pages(dir_ / "truth.tif", {labels});
  expect_error({"label 3", "row 2", "col 4", "2 materials"});
}

TEST_F(ScanFolderTest, TruthOfWrongPixelType) {
  json j = base_2d();
  j["truth"] = "truth.tif";
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  write_tiff_pages(dir_ / "truth.tif", {float_page(6, 6, 0.0f)});
  expect_error({"truth", "float32", "uint8"});
}

TEST_F(ScanFolderTest, MissingTruthTiff) {
  json j = base_2d();
  j["truth"] = "truth.tif";
  write_json(j);
  write_tiff_pages(dir_ / "projections.tif", {float_page(4, 8, 1.0f)});
  expect_error({"truth.tif", "not found"});
}

// ---------------------------------------------------------------------------
// Writing failures.

TEST_F(ScanFolderTest, UnwritableFolderGivesClearErrorAndNoFiles) {
  std::ofstream(dir_ / "plain_file") << "x";
  const fs::path target = dir_ / "plain_file" / "scan";
  try {
    write_scan_folder(target, parse_scan_header(base_2d()),
                      LogProjections{std::vector<float>(32, 1.0f)});
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("plain_file"), std::string::npos) << message;
    EXPECT_NE(message.find("Not a directory"), std::string::npos) << message;
  }
  EXPECT_EQ(entries(dir_), std::vector<std::string>{"plain_file"});
}

TEST_F(ScanFolderTest, ReadOnlyFolderGivesPermissionDenied) {
  if (::geteuid() == 0) GTEST_SKIP() << "root ignores folder permissions";
  fs::create_directories(dir_ / "ro");
  fs::permissions(dir_ / "ro", fs::perms::owner_read | fs::perms::owner_exec);
  try {
    write_scan_folder(dir_ / "ro", parse_scan_header(base_2d()),
                      LogProjections{std::vector<float>(32, 1.0f)});
    ADD_FAILURE() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("Permission denied"),
              std::string::npos)
        << e.what();
  }
  fs::permissions(dir_ / "ro", fs::perms::owner_all);
  EXPECT_TRUE(fs::is_empty(dir_ / "ro"));
}

TEST_F(ScanFolderTest, FailureMidwayLeavesNoScanJsonAndNoTemporaries) {
  const fs::path scan = dir_ / "scan";
  write_scan_folder(scan, parse_scan_header(base_2d()),
                    LogProjections{std::vector<float>(32, 1.0f)});
  ASSERT_TRUE(fs::exists(scan / "scan.json"));
  // The truth file cannot replace a non-empty folder of the same name: the
  // projections are written, the truth fails, scan.json must not appear.
  fs::create_directories(scan / "truth.tif" / "inner");
  EXPECT_THROW(write_scan_folder(scan, parse_scan_header(base_2d()),
                                 LogProjections{std::vector<float>(32, 2.0f)},
                                 std::vector<uint8_t>(36, 0)),
               std::runtime_error);
  EXPECT_EQ(entries(scan),
            (std::vector<std::string>{"projections.tif", "truth.tif"}));
  EXPECT_THROW(read_scan_folder(scan), ScanError);
}

// A write killed midway (kill -9) leaves its temporary; the next write of
// the folder removes it.
TEST_F(ScanFolderTest, AKilledWritesTemporariesAreRemovedByTheNextWrite) {
  const fs::path scan = dir_ / "scan";
  write_scan_folder(scan, parse_scan_header(base_2d()), LogProjections{std::vector<float>(32, 1.0f)});
  std::ofstream(scan / "projections.tif.tmp-abc123.tif") << "half written";
  write_scan_folder(scan, parse_scan_header(base_2d()), LogProjections{std::vector<float>(32, 2.0f)});
  EXPECT_EQ(entries(scan), (std::vector<std::string>{"projections.tif", "scan.json"}));
}

// A soft limit on the size of files written, as a full disk would set one:
// a write past it fails (EFBIG, SIGXFSZ ignored) until the scope ends.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    ::getrlimit(RLIMIT_FSIZE, &saved_);
    old_handler_ = std::signal(SIGXFSZ, SIG_IGN);
    rlimit limit = saved_;
    limit.rlim_cur = bytes;
    ::setrlimit(RLIMIT_FSIZE, &limit);
  }
  ~FileSizeLimit() {
    ::setrlimit(RLIMIT_FSIZE, &saved_);
    std::signal(SIGXFSZ, old_handler_);
  }
  FileSizeLimit(const FileSizeLimit&) = delete;
  FileSizeLimit& operator=(const FileSizeLimit&) = delete;

 private:
  rlimit saved_{};
  void (*old_handler_)(int) = SIG_DFL;
};

// The data are written to temporaries before anything is replaced: a write
// that fails there leaves the old scan, scan.json included, readable.
TEST_F(ScanFolderTest, FailureWhileWritingLeavesTheOldScanReadable) {
  const fs::path scan = dir_ / "scan";
  write_scan_folder(scan, parse_scan_header(base_2d()),
                    LogProjections{std::vector<float>(32, 1.0f)}, std::vector<uint8_t>(36, 1));
  std::string error;
  {
    FileSizeLimit full_disk(16);
    try {
      write_scan_folder(scan, parse_scan_header(base_2d()),
                        LogProjections{std::vector<float>(32, 2.0f)}, std::vector<uint8_t>(36, 0));
    } catch (const std::runtime_error& e) {
      error = e.what();
    }
  }
  EXPECT_NE(error.find("projections.tif"), std::string::npos) << error;
  EXPECT_EQ(entries(scan), (std::vector<std::string>{"projections.tif", "scan.json", "truth.tif"}));
  const Scan back = read_scan_folder(scan);
  EXPECT_EQ(back.tau, std::vector<float>(32, 1.0f));
  EXPECT_EQ(back.truth, std::vector<uint8_t>(36, 1));
}

TEST_F(ScanFolderTest, WrongDataSizeIsRefusedBeforeWriting) {
  const fs::path scan = dir_ / "scan";
  write_scan_folder(scan, parse_scan_header(base_2d()),
                    LogProjections{std::vector<float>(32, 1.0f)});
  EXPECT_THROW(write_scan_folder(scan, parse_scan_header(base_2d()),
                                 LogProjections{std::vector<float>(31, 1.0f)}),
               std::invalid_argument);
  EXPECT_THROW(write_scan_folder(scan, parse_scan_header(base_2d()),
                                 LogProjections{std::vector<float>(32, 1.0f)},
                                 std::vector<uint8_t>(36, 2)),
               std::invalid_argument);  // label 2 with two materials
  IntensityProjections bad{std::vector<uint16_t>(32, 1),
                           std::vector<uint16_t>(7, 1),
                           std::vector<uint16_t>(8, 0)};
  EXPECT_THROW(write_scan_folder(scan, parse_scan_header(base_2d()), bad),
               std::invalid_argument);
  // The earlier scan is untouched.
  Scan back = read_scan_folder(scan);
  EXPECT_EQ(back.tau, std::vector<float>(32, 1.0f));
}

TEST_F(ScanFolderTest, InvalidHeaderIsRefusedBeforeWriting) {
  ScanHeader header = parse_scan_header(base_2d());
  header.materials.pop_back();
  EXPECT_THROW(write_scan_folder(dir_ / "scan", header,
                                 LogProjections{std::vector<float>(32, 1.0f)}),
               std::invalid_argument);
  EXPECT_FALSE(fs::exists(dir_ / "scan"));
}

}  // namespace
}  // namespace dxct::storage
