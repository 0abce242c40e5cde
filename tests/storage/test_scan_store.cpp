#include "storage/scan_store.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/support/temp_dir_test.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;

std::string header(const std::string& kind = "intensity") {
  return nlohmann::json{
      {"geometry",
       {{"type", "fan2d"},
        {"detector", {{"cols", 8}, {"spacing_mm", 1.5}}},
        {"source_origin_mm", 40.0},
        {"origin_detector_mm", 20.0}}},
      {"volume", {{"shape", {6, 6}}, {"voxel_mm", 1.0}}},
      {"materials", {{{"name", "air"}, {"mu_per_mm", 0.0}}, {{"name", "pla"}, {"mu_per_mm", 0.02}}}},
      {"data", {{"kind", kind}}}}
      .dump();
}

cv::Mat counts(uint16_t base) {
  cv::Mat m(1, 8, CV_16U);
  for (int j = 0; j < 8; ++j) m.at<uint16_t>(0, j) = static_cast<uint16_t>(base + 10 * j);
  return m;
}

class ScanStoreTest : public dxct::test_support::TempDirTest {};

TEST_F(ScanStoreTest, RecordsAReadableScanFrameByFrameInAnyOrder) {
  ScanStore store(dir_ / "scan", header());
  EXPECT_FALSE(store.complete());
  // Out of order, and projections before the calibration frames.
  EXPECT_EQ(store.store_projection(2, 0.4, std::nullopt, counts(500)), ScanStore::Stored::added);
  EXPECT_EQ(store.store_projection(0, 0.0, std::nullopt, counts(600)), ScanStore::Stored::added);
  // No dark/flat yet: scan.json keeps the geometry, but the folder is not
  // yet a readable scan.
  EXPECT_TRUE(fs::exists(dir_ / "scan" / "scan.json"));
  EXPECT_THROW(read_scan_folder(dir_ / "scan"), ScanError);
  store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
  store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
  EXPECT_TRUE(store.complete());
  const Scan scan = read_scan_folder(dir_ / "scan");
  ASSERT_EQ(scan.header.geometry.projection_count(), 2);
  // Index order: projection 0 (angle 0) first; tau from its counts.
  EXPECT_NEAR(scan.header.geometry.vectors[0][1], -40.0, 1e-12);
  EXPECT_NEAR(scan.tau[0], -std::log((600.0 - 100) / (2000.0 - 100)), 1e-5);
  EXPECT_NEAR(scan.tau[8], -std::log((500.0 - 100) / (2000.0 - 100)), 1e-5);
}

// The sender's saturation limit reaches the live preprocessing (header())
// and the recorded scan.json, so both mask what `dxct reconstruct` masks.
TEST_F(ScanStoreTest, TheHeadersSaturationCountsAreKept) {
  nlohmann::json h = nlohmann::json::parse(header());
  h["data"]["saturation_counts"] = 1500;
  ScanStore store(dir_ / "scan", h.dump());
  EXPECT_EQ(store.header().saturation_counts, 1500.0);
  store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
  store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));  // every flat pixel above it
  store.store_projection(0, 0.0, std::nullopt, counts(600));
  const Scan scan = read_scan_folder(dir_ / "scan");
  EXPECT_EQ(scan.header.saturation_counts, 1500.0);
  EXPECT_EQ(scan.invalid.saturated, 8);
  EXPECT_TRUE(std::isinf(ScanStore(dir_ / "plain", header()).header().saturation_counts));
  h["data"]["saturation_counts"] = -3;
  EXPECT_THROW(ScanStore(dir_ / "bad", h.dump()), ScanError);
}

TEST_F(ScanStoreTest, ANominalViewComesFromACircularHeaderOnly) {
  const ScanStore store(dir_ / "scan", header());
  const auto v = store.nominal_view();
  ASSERT_TRUE(v.has_value());  // the header's geometry at angle 0
  EXPECT_NEAR((*v)[1], -40.0, 1e-12);
  EXPECT_NEAR((*v)[4], 20.0, 1e-12);
  EXPECT_NEAR(std::hypot((*v)[6], (*v)[7]), 1.5, 1e-12);
  nlohmann::json h = nlohmann::json::parse(header());
  h["geometry"]["detector"].erase("spacing_mm");  // frames bring vectors
  EXPECT_FALSE(ScanStore(dir_ / "vectors", h.dump()).nominal_view().has_value());
}

TEST_F(ScanStoreTest, DuplicatesAreIdempotentAndConflictsRefused) {
  ScanStore store(dir_ / "scan", header());
  EXPECT_EQ(store.store_projection(1, 0.1, std::nullopt, counts(500)), ScanStore::Stored::added);
  EXPECT_EQ(store.store_projection(1, 0.1, std::nullopt, counts(500)), ScanStore::Stored::duplicate);
  EXPECT_THROW(store.store_projection(1, 0.1, std::nullopt, counts(501)), ScanError);
  EXPECT_THROW(store.store_projection(1, 0.2, std::nullopt, counts(500)), ScanError);
  EXPECT_EQ(store.projection_count(), 1);
}

TEST_F(ScanStoreTest, ResumesAfterARestartAndRefusesAnotherScan) {
  {
    ScanStore store(dir_ / "scan", header());
    store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
    store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    store.store_projection(0, 0.0, std::nullopt, counts(600));
    store.store_projection(1, 0.5, std::nullopt, counts(700));
  }
  ScanStore again(dir_ / "scan", header());
  EXPECT_EQ(again.projection_count(), 2);
  EXPECT_EQ(again.dark_count(), 1);
  EXPECT_EQ(again.store_projection(1, 0.5, std::nullopt, counts(700)), ScanStore::Stored::duplicate);
  again.store_projection(2, 1.0, std::nullopt, counts(800));
  EXPECT_EQ(read_scan_folder(dir_ / "scan").header.geometry.projection_count(), 3);
  EXPECT_THROW(ScanStore(dir_ / "scan", header("log")), ScanError);
}

// Darks and flats may come in any order: a restart knows each page's frame
// index (calibration.json), so the frames still to come are not taken for
// conflicts, and a resent one is a duplicate. An index listed without its
// page (a kill between the two writes) is dropped. A stray file in
// pending/ is not taken for a frame.
TEST_F(ScanStoreTest, DarkAndFlatIndicesSurviveARestart) {
  const cv::Mat dark1(1, 8, CV_16U, cv::Scalar(110)), dark0(1, 8, CV_16U, cv::Scalar(100));
  {
    ScanStore store(dir_ / "scan", header());
    store.store_dark(1, dark1);
    store.store_flat(2, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    store.store_projection(0, 0.0, std::nullopt, counts(600));
  }
  std::ofstream(dir_ / "scan" / "pending" / "notes1.tif") << "not a frame";
  {
    ScanStore again(dir_ / "scan", header());
    EXPECT_FALSE(fs::exists(dir_ / "scan" / "pending" / "notes1.tif"));
    ASSERT_EQ(again.darks().size(), 1u);
    EXPECT_EQ(again.darks().begin()->first, 1);
    EXPECT_EQ(again.flats().begin()->first, 2);
    EXPECT_EQ(again.store_dark(1, dark1), ScanStore::Stored::duplicate);
    EXPECT_EQ(again.store_dark(0, dark0), ScanStore::Stored::added);
  }
  {
    std::ifstream in(dir_ / "scan" / "calibration.json");
    nlohmann::json listing = nlohmann::json::parse(in);
    EXPECT_EQ(listing["dark"], nlohmann::json({1, 0}));
    listing["dark"].push_back(7);  // what a kill before dark 7's pages were written leaves
    std::ofstream(dir_ / "scan" / "calibration.json") << listing.dump();
  }
  ScanStore third(dir_ / "scan", header());
  ASSERT_EQ(third.darks().size(), 2u);
  EXPECT_EQ(cv::norm(third.darks().at(0), dark0, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(third.darks().at(1), dark1, cv::NORM_INF), 0.0);
  EXPECT_EQ(third.store_dark(7, cv::Mat(1, 8, CV_16U, cv::Scalar(170))), ScanStore::Stored::added);
  EXPECT_EQ(read_scan_folder(dir_ / "scan").header.geometry.projection_count(), 1);
}

// A dark of another pixel type is stored as the first one's type; its
// resend is a duplicate, not a conflict.
TEST_F(ScanStoreTest, AResentDarkOfAnotherPixelTypeIsADuplicate) {
  ScanStore store(dir_ / "scan", header());
  store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
  const cv::Mat float_dark(1, 8, CV_32F, cv::Scalar(104.0f));
  EXPECT_EQ(store.store_dark(1, float_dark), ScanStore::Stored::added);
  EXPECT_EQ(store.store_dark(1, float_dark), ScanStore::Stored::duplicate);
  EXPECT_THROW(store.store_dark(1, cv::Mat(1, 8, CV_32F, cv::Scalar(90.0f))), ScanError);
}

// A circular scan's frames come with angles: scan.json then lists angles_rad
// (one number per projection, not a 6- or 12-number vector; each batch of
// frames rewrites it), which read back as exactly the vectors the store
// compared resends with. One frame with its own vector turns the listing
// into vectors, the same ones.
TEST_F(ScanStoreTest, ScanJsonListsAnglesWhileEveryFrameCameWithOne) {
  const auto scan_json = [&] {
    std::ifstream in(dir_ / "scan" / "scan.json");
    return nlohmann::json::parse(in);
  };
  const std::vector<double> angles{2.0943951023931957, 0.1, 1.0e-7 + 0.7853981633974483};
  std::vector<recon::ProjectionVector> by_angle;
  {
    ScanStore store(dir_ / "scan", header());
    store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
    store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    for (int p : {2, 0, 1}) store.store_projection(p, angles[p], std::nullopt, counts(500 + 10 * p));
    const nlohmann::json j = scan_json();
    EXPECT_EQ(j["geometry"]["angles_rad"], nlohmann::json(angles));
    EXPECT_FALSE(j["geometry"].contains("vectors"));
    EXPECT_EQ(j["data"]["projection_indices"], nlohmann::json({0, 1, 2}));
    by_angle = read_scan_folder(dir_ / "scan").header.geometry.vectors;
    ASSERT_EQ(by_angle.size(), 3u);
  }
  ScanStore again(dir_ / "scan", header());
  for (int p : {0, 1, 2}) {
    EXPECT_EQ(again.store_projection(p, angles[p], std::nullopt, counts(500 + 10 * p)),
              ScanStore::Stored::duplicate)
        << p;
  }
  again.store_projection(4, 3.0, std::nullopt, counts(540));
  EXPECT_EQ(scan_json()["geometry"]["angles_rad"].size(), 4u) << "the angles survive a restart";
  const recon::ProjectionVector own = *again.nominal_view();
  again.store_projection(3, std::nullopt, own, counts(530));
  const nlohmann::json j = scan_json();
  EXPECT_FALSE(j["geometry"].contains("angles_rad"));
  ASSERT_EQ(j["geometry"]["vectors"].size(), 5u);
  const auto vectors = read_scan_folder(dir_ / "scan").header.geometry.vectors;
  for (size_t k = 0; k < 3; ++k) EXPECT_EQ(vectors[k], by_angle[k]) << k;
  EXPECT_EQ(vectors[3], own);
}

TEST_F(ScanStoreTest, ProjectionsStoredBeforeDarkAndFlatSurviveARestart) {
  {
    ScanStore store(dir_ / "scan", header());
    store.store_projection(3, 0.3, std::nullopt, counts(600));
    store.store_projection(1, 0.1, std::nullopt, counts(700));
  }
  ScanStore again(dir_ / "scan", header());
  ASSERT_EQ(again.projection_count(), 2);
  EXPECT_EQ(again.store_projection(1, 0.1, std::nullopt, counts(700)), ScanStore::Stored::duplicate);
  EXPECT_EQ(again.store_projection(3, 0.3, std::nullopt, counts(600)), ScanStore::Stored::duplicate);
}

// kill -9 between the steps of storing an out-of-order frame: frames 0, 1
// and 5 are stored (and acknowledged), frame 3 is on its way in.
TEST_F(ScanStoreTest, AKillWhileStoringAnOutOfOrderFrameLosesNoAcknowledgedFrame) {
  const fs::path scan = dir_ / "scan";
  auto record = [&](bool with_frame_3) {
    fs::remove_all(scan);
    ScanStore store(scan, header());
    store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
    store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    for (int64_t i : {0, 1, 5}) store.store_projection(i, 0.1 * i, std::nullopt, counts(500 + 10 * i));
    if (with_frame_3) store.store_projection(3, 0.1 * 3, std::nullopt, counts(530));
  };
  auto expect_frames = [&](const std::vector<int64_t>& expected) {
    ScanStore again(scan, header());
    ASSERT_EQ(again.projection_count(), static_cast<int64_t>(expected.size()));
    for (int64_t i : expected) {
      EXPECT_EQ(again.store_projection(i, 0.1 * i, std::nullopt, counts(500 + 10 * i)),
                ScanStore::Stored::duplicate)
          << "frame " << i << " came back with other pixels or geometry";
    }
    EXPECT_TRUE(fs::is_empty(scan / "pending"));
  };
  // Killed after the pending file was synced, before scan.json listed it.
  record(false);
  fs::copy_file(scan / "projections" / "000001.tif", scan / "pending" / "000003.tif");
  expect_frames({0, 1, 5});
  // Killed after scan.json listed it, before it moved into projections/.
  record(true);
  fs::rename(scan / "projections" / "000003.tif", scan / "pending" / "000003.tif");
  expect_frames({0, 1, 3, 5});
  // A geometry listed without any file is refused, not guessed.
  record(true);
  fs::remove(scan / "projections" / "000003.tif");
  EXPECT_THROW(ScanStore(scan, header()), ScanError);
}

// Several frames written at once (the ingest stage's writers) and listed as
// one batch: scan.json's data.projection_indices says which file each listed
// geometry is, so a kill with many pending files loses no listed frame and
// keeps no unlisted one; a store recorded before the key existed still
// resumes by the one-pending-frame rule.
TEST_F(ScanStoreTest, AKillAmidABatchOfFramesKeepsExactlyTheListedOnes) {
  const fs::path scan = dir_ / "scan";
  fs::remove_all(scan);
  {
    ScanStore store(scan, header());
    store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
    store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    for (int64_t i : {0, 1, 5}) store.store_projection(i, 0.1 * i, std::nullopt, counts(500 + 10 * i));
    std::vector<ScanStore::PendingProjection> batch;
    for (int64_t i : {4, 3, 7}) {
      const auto p = store.begin_projection(i, 0.1 * i, std::nullopt, counts(500 + 10 * i));
      ASSERT_TRUE(p.has_value());
      ScanStore::write_pending(*p, counts(500 + 10 * i));
      if (i != 7) batch.push_back(*p);
    }
    const auto failed = store.finish_projections(batch);
    EXPECT_EQ(failed, std::vector<std::string>(2));
    // Killed after listing 3 and 4, before their moves; 7 written, unlisted.
    for (int64_t i : {3, 4}) {
      fs::rename(scan / "projections" / ("00000" + std::to_string(i) + ".tif"),
                 scan / "pending" / ("00000" + std::to_string(i) + ".tif"));
    }
  }
  const auto listed = nlohmann::json::parse(std::ifstream(scan / "scan.json"))["data"]["projection_indices"];
  EXPECT_EQ(listed, nlohmann::json({0, 1, 3, 4, 5}));
  {
    ScanStore again(scan, header());
    EXPECT_EQ(again.projection_count(), 5);
    for (int64_t i : {0, 1, 3, 4, 5}) {
      EXPECT_EQ(again.store_projection(i, 0.1 * i, std::nullopt, counts(500 + 10 * i)),
                ScanStore::Stored::duplicate)
          << "frame " << i << " came back with other pixels or geometry";
    }
    EXPECT_EQ(again.projections().count(7), 0u);
    EXPECT_TRUE(fs::is_empty(scan / "pending"));
    // The recorded folder reads as a scan, in index order.
    EXPECT_EQ(read_scan_folder(scan).header.geometry.vectors.size(), 5u);
  }
  // The same folder as an older store wrote it (no projection_indices) and a
  // kill between listing 6 and moving it: the one pending frame is moved in.
  {
    ScanStore store(scan, header());
    store.store_projection(6, 0.6, std::nullopt, counts(560));
  }
  fs::rename(scan / "projections" / "000006.tif", scan / "pending" / "000006.tif");
  auto j = nlohmann::json::parse(std::ifstream(scan / "scan.json"));
  j["data"].erase("projection_indices");
  std::ofstream(scan / "scan.json") << j.dump(2);
  ScanStore old(scan, header());
  EXPECT_EQ(old.projection_count(), 6);
  EXPECT_EQ(old.store_projection(6, 0.6, std::nullopt, counts(560)), ScanStore::Stored::duplicate);
}

// A frame listed in scan.json whose final move into projections/ failed (it
// was not acknowledged) is moved when the sender sends it again.
TEST_F(ScanStoreTest, AResentFrameWhoseMoveFailedIsFinishedAndAcknowledged) {
  const fs::path scan = dir_ / "scan";
  ScanStore store(scan, header());
  store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
  store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
  store.store_projection(2, 0.2, std::nullopt, counts(520));
  fs::rename(scan / "projections" / "000002.tif", scan / "pending" / "000002.tif");
  EXPECT_EQ(store.store_projection(2, 0.2, std::nullopt, counts(520)), ScanStore::Stored::duplicate);
  EXPECT_TRUE(fs::exists(scan / "projections" / "000002.tif"));
  EXPECT_TRUE(fs::is_empty(scan / "pending"));
  EXPECT_THROW(store.store_projection(2, 0.2, std::nullopt, counts(530)), ScanError);
}

// A listing that fails takes its frames back out entirely: the next one
// still lists the stored frames by angle.
TEST_F(ScanStoreTest, AFailedListingLeavesTheAngleListingAsItWas) {
  const fs::path scan = dir_ / "scan";
  ScanStore store(scan, header());
  store.store_projection(0, 0.1, std::nullopt, counts(500));
  fs::remove(scan / "scan.json");
  fs::create_directories(scan / "scan.json" / "in-the-way");  // the rename onto it fails
  EXPECT_ANY_THROW(store.store_projection(1, 0.2, std::nullopt, counts(510)));
  fs::remove_all(scan / "scan.json");
  store.store_projection(2, 0.3, std::nullopt, counts(520));
  std::ifstream in(scan / "scan.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["geometry"]["angles_rad"], nlohmann::json({0.1, 0.3}));
  EXPECT_EQ(j["data"]["projection_indices"], nlohmann::json({0, 2}));
}

TEST_F(ScanStoreTest, AResumeRemovesTheTemporariesOfAKilledRecorder) {
  {
    ScanStore store(dir_ / "scan", header());
    store.store_dark(0, cv::Mat(1, 8, CV_16U, cv::Scalar(100)));
    store.store_flat(0, cv::Mat(1, 8, CV_16U, cv::Scalar(2000)));
    store.store_projection(0, 0.0, std::nullopt, counts(600));
  }
  // What kill -9 during the next frame's write and during scan.json's leaves.
  fs::copy_file(dir_ / "scan" / "projections" / "000000.tif",
                dir_ / "scan" / "projections" / "000001.tif.tmp-k1ll3d.tif");
  std::ofstream(dir_ / "scan" / "scan.json.tmp-abc123.json") << "{";
  ScanStore again(dir_ / "scan", header());
  EXPECT_FALSE(fs::exists(dir_ / "scan" / "projections" / "000001.tif.tmp-k1ll3d.tif"));
  EXPECT_FALSE(fs::exists(dir_ / "scan" / "scan.json.tmp-abc123.json"));
  EXPECT_EQ(read_scan_folder(dir_ / "scan").header.geometry.projection_count(), 1);
}

TEST_F(ScanStoreTest, RefusesBadFrames) {
  ScanStore store(dir_ / "scan", header("log"));
  EXPECT_THROW(store.store_projection(0, 0.0, std::nullopt, cv::Mat(1, 7, CV_32F, cv::Scalar(0))), ScanError);
  EXPECT_THROW(store.store_projection(0, 0.0, std::nullopt, counts(1)), ScanError);  // uint16 log
  EXPECT_THROW(store.store_projection(0, std::nullopt, std::nullopt, cv::Mat(1, 8, CV_32F)), ScanError);
  EXPECT_THROW(store.store_dark(0, cv::Mat(1, 8, CV_32F, cv::Scalar(0))), ScanError);
  EXPECT_THROW(ScanStore(dir_ / "other", "{not json"), ScanError);
  EXPECT_THROW(ScanStore(dir_ / "other2", R"({"geometry": {"type": "helix"}})"), ScanError);
  // A geometry vector instead of an angle.
  recon::ProjectionVector v{0, -40, 0, 0, 20, 0, 1.5, 0, 0, 0, 0, 1};
  EXPECT_EQ(store.store_projection(0, std::nullopt, v, cv::Mat(1, 8, CV_32F, cv::Scalar(0.1))),
            ScanStore::Stored::added);
  EXPECT_TRUE(store.complete());
  EXPECT_EQ(read_scan_folder(dir_ / "scan").header.geometry.projection_count(), 1);
}

}  // namespace
}  // namespace dxct::storage
