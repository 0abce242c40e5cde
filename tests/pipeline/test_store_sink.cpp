// Tests for pipeline/store_sink.cpp: the storage stage's writer threads. The
// end-to-end path (server, sink, store) is tested in tests/apps/test_live.cpp.
#include "pipeline/store_sink.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/support/temp_dir_test.h"

namespace dxct::pipeline {
namespace {

namespace fs = std::filesystem;
using acquisition::protocol::FrameKind;
using acquisition::protocol::FrameMessage;
using acquisition::protocol::PixelType;
using acquisition::tcp::ConnectionInfo;
using acquisition::tcp::SinkResult;

std::string header() {
  return nlohmann::json{
      {"geometry",
       {{"type", "parallel2d"}, {"detector", {{"cols", 16}, {"spacing_mm", 1.0}}}}},
      {"volume", {{"shape", {8, 8}}, {"voxel_mm", 1.0}}},
      {"materials", {{{"name", "air"}, {"mu_per_mm", 0.0}}, {{"name", "pla"}, {"mu_per_mm", 0.02}}}},
      {"data", {{"kind", "intensity"}}}}
      .dump();
}

FrameMessage frame(FrameKind kind, uint32_t index, uint16_t level) {
  FrameMessage f;
  f.kind = kind;
  f.index = index;
  f.rows = 1;
  f.cols = 16;
  f.dtype = PixelType::uint16;
  f.pixels.resize(32);
  for (int j = 0; j < 16; ++j) {
    const uint16_t v = static_cast<uint16_t>(level + j);
    std::memcpy(f.pixels.data() + 2 * j, &v, 2);
  }
  if (kind == FrameKind::projection) f.angle_rad = 0.05 * index;
  return f;
}

class CountingListener : public StoreListener {
 public:
  void on_recording(const storage::ScanHeader&, const std::optional<recon::ProjectionVector>&) override {
    if (!refuse_recording.empty()) throw std::runtime_error(refuse_recording);
  }
  void on_stored(StoredFrame f) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (f.kind == StoredKind::projection) projections.insert(f.index);
    if (f.kind == StoredKind::dark) darks.insert(f.index);
  }
  void on_ended(int64_t n) override {
    std::lock_guard<std::mutex> lock(mutex_);
    ended_with = n;
    stored_at_end = static_cast<int64_t>(projections.size());
  }
  std::mutex mutex_;
  std::set<int64_t> projections, darks;
  std::string refuse_recording;  // on_recording throws this
  int64_t ended_with = -1, stored_at_end = -1;
};

class StoreSinkTest : public dxct::test_support::TempDirTest {};

// A resent header is fine; another scan's header is refused, saying where
// it differs and what to do.
TEST_F(StoreSinkTest, AnotherScansHeaderIsRefusedNamingTheDifference) {
  CountingListener listener;
  ScanStoreSink sink(dir_ / "scan", &listener, 1);
  const ConnectionInfo from{1, "test"};
  ASSERT_TRUE(sink.on_scan_header(from, {header()}).is_stored());
  EXPECT_TRUE(sink.on_scan_header(from, {header()}).is_stored());
  nlohmann::json other = nlohmann::json::parse(header());
  other["volume"]["shape"] = {16, 16};
  const SinkResult r = sink.on_scan_header(from, {other.dump()});
  EXPECT_FALSE(r.is_stored());
  EXPECT_NE(r.reason().find("differs at '/volume/shape"), std::string::npos) << r.reason();
  EXPECT_NE(r.reason().find("another --out"), std::string::npos) << r.reason();
}

// Sixty projections handed over at once, an identical resend among them and
// one with other pixels: each is stored once, the resend answered stored, the
// conflict refused; END_OF_SCAN right after them waits for the writers, and
// scan.json lists every frame with its index.
TEST_F(StoreSinkTest, WritersStoreFramesAtOnceAndTheEndWaitsForThem) {
  CountingListener listener;
  ScanStoreSink sink(dir_ / "scan", &listener, 4);
  const ConnectionInfo from{1, "test"};
  ASSERT_TRUE(sink.on_scan_header(from, {header()}).is_stored());
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::dark, 0, 100)).is_stored());
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::flat, 0, 5000)).is_stored());
  std::mutex mutex;
  std::vector<std::pair<uint32_t, SinkResult>> results;
  auto send = [&](const FrameMessage& f) {
    sink.on_frame_async(from, f, [&, index = f.index](SinkResult r) {
      std::lock_guard<std::mutex> lock(mutex);
      results.emplace_back(index, std::move(r));
    });
  };
  const int n = 60;
  for (uint32_t i = 0; i < n; ++i) {
    send(frame(FrameKind::projection, i, static_cast<uint16_t>(1000 + i)));
    if (i == 10) send(frame(FrameKind::projection, 3, 1003));  // identical resend
    if (i == 20) send(frame(FrameKind::projection, 4, 7777));  // conflicting pixels
  }
  EXPECT_TRUE(sink.on_end_of_scan(from, {n, 1, 1}).is_stored());
  {
    std::lock_guard<std::mutex> lock(mutex);
    ASSERT_EQ(results.size(), static_cast<size_t>(n + 2)) << "END_OF_SCAN was answered before the writers were done";
    int refused = 0;
    for (const auto& [index, r] : results) {
      if (r.is_stored()) continue;
      ++refused;
      EXPECT_EQ(index, 4u);
      EXPECT_NE(r.reason().find("different"), std::string::npos) << r.reason();
    }
    EXPECT_EQ(refused, 1);
  }
  EXPECT_EQ(sink.projections_stored(), n);
  EXPECT_EQ(listener.stored_at_end, n);
  EXPECT_EQ(listener.ended_with, n);
  const auto scan_json = nlohmann::json::parse(std::ifstream(dir_ / "scan" / "scan.json"));
  std::vector<int64_t> expected(n);
  for (int i = 0; i < n; ++i) expected[i] = i;
  EXPECT_EQ(scan_json["data"]["projection_indices"].get<std::vector<int64_t>>(), expected);
  EXPECT_TRUE(fs::is_empty(dir_ / "scan" / "pending"));
  const auto scan = storage::read_scan_folder(dir_ / "scan");
  EXPECT_EQ(scan.header.geometry.vectors.size(), static_cast<size_t>(n));
  EXPECT_THROW(ScanStoreSink(dir_ / "other", nullptr, 0), std::invalid_argument);
}

// A restarted server resumes the recording, and the sender's header, which
// lists the scan's angles (scan.json content), is still the same scan.
TEST_F(StoreSinkTest, AfterARestartTheSameHeaderWithItsAnglesIsTheSameScan) {
  nlohmann::json with_angles = nlohmann::json::parse(header());
  with_angles["geometry"]["angles_rad"] = {0.0, 0.5, 1.0};
  const ConnectionInfo from{1, "test"};
  {
    ScanStoreSink sink(dir_ / "scan", nullptr, 1);
    ASSERT_TRUE(sink.on_scan_header(from, {with_angles.dump()}).is_stored());
    ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::projection, 0, 1000)).is_stored());
  }
  CountingListener listener;
  ScanStoreSink sink(dir_ / "scan", &listener, 1);
  ASSERT_TRUE(sink.resume_existing());
  const SinkResult again = sink.on_scan_header(from, {with_angles.dump()});
  EXPECT_TRUE(again.is_stored()) << again.reason();
  EXPECT_EQ(listener.projections, std::set<int64_t>({0}));
  with_angles["volume"]["voxel_mm"] = 2.0;
  EXPECT_FALSE(sink.on_scan_header(from, {with_angles.dump()}).is_stored());
}

// A frame stored but refused (its move into projections/, or a dark's
// listing, failed) reaches the pipeline when it is resent and acknowledged.
TEST_F(StoreSinkTest, AFrameStoredButRefusedReachesTheListenerWhenResent) {
  CountingListener listener;
  ScanStoreSink sink(dir_ / "scan", &listener, 1);
  const ConnectionInfo from{1, "test"};
  ASSERT_TRUE(sink.on_scan_header(from, {header()}).is_stored());
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::projection, 0, 1000)).is_stored());

  fs::create_directories(dir_ / "scan" / "projections" / "000002.tif" / "in-the-way");
  EXPECT_FALSE(sink.on_frame(from, frame(FrameKind::projection, 2, 1002)).is_stored());
  // Listed in scan.json but not yet in the pipeline: the end of the scan still misses it.
  const SinkResult early_end = sink.on_end_of_scan(from, {3, 0, 0});
  EXPECT_NE(early_end.reason().find("projections 1, 2;"), std::string::npos) << early_end.reason();
  fs::remove_all(dir_ / "scan" / "projections" / "000002.tif");
  const SinkResult resent = sink.on_frame(from, frame(FrameKind::projection, 2, 1002));
  EXPECT_TRUE(resent.is_stored()) << resent.reason();
  EXPECT_EQ(listener.projections, std::set<int64_t>({0, 2}));

  fs::remove(dir_ / "scan" / "scan.json");
  fs::create_directories(dir_ / "scan" / "scan.json" / "in-the-way");  // dark.tif is written, scan.json fails
  EXPECT_FALSE(sink.on_frame(from, frame(FrameKind::dark, 0, 100)).is_stored());
  fs::remove_all(dir_ / "scan" / "scan.json");
  EXPECT_TRUE(sink.on_frame(from, frame(FrameKind::dark, 0, 100)).is_stored());
  EXPECT_EQ(listener.darks, std::set<int64_t>({0}));
  EXPECT_TRUE(sink.on_frame(from, frame(FrameKind::dark, 0, 100)).is_stored());  // told once
  EXPECT_EQ(listener.darks.size(), 1u);
}

// A recording the pipeline cannot take (here its listener refuses it) is
// refused with the reason, and so is every message after it, not answered
// as if the scan had started.
TEST_F(StoreSinkTest, ARecordingThatCannotStartRefusesEveryLaterMessageWithTheReason) {
  CountingListener listener;
  listener.refuse_recording = "preprocessing.crop [0, 0, 0, 40] does not fit the 16-pixel detector";
  ScanStoreSink sink(dir_ / "scan", &listener, 1);
  const ConnectionInfo from{1, "test"};
  for (int attempt = 0; attempt < 2; ++attempt) {
    const SinkResult r = sink.on_scan_header(from, {header()});
    EXPECT_FALSE(r.is_stored());
    EXPECT_NE(r.reason().find("could not start"), std::string::npos) << r.reason();
    EXPECT_NE(r.reason().find("does not fit the 16-pixel detector"), std::string::npos) << r.reason();
  }
  const SinkResult f = sink.on_frame(from, frame(FrameKind::projection, 0, 1000));
  EXPECT_FALSE(f.is_stored());
  EXPECT_NE(f.reason().find("does not fit"), std::string::npos) << f.reason();
  EXPECT_TRUE(listener.projections.empty());
  // A restart with the cause fixed resumes the recording.
  CountingListener fixed;
  ScanStoreSink restarted(dir_ / "scan", &fixed, 1);
  EXPECT_TRUE(restarted.resume_existing());
  EXPECT_TRUE(restarted.on_scan_header(from, {header()}).is_stored());
}

// END_OF_SCAN counts indices 0..count-1: a gap is named, even where as many
// frames as announced are stored, and a scan without darks says so.
TEST_F(StoreSinkTest, EndOfScanNamesTheMissingFrames) {
  ScanStoreSink sink(dir_ / "scan", nullptr, 1);
  const ConnectionInfo from{1, "test"};
  ASSERT_TRUE(sink.on_scan_header(from, {header()}).is_stored());
  for (uint32_t i = 0; i < 11; ++i) {
    if (i == 9) continue;
    ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::projection, i, 1000)).is_stored());
  }
  const SinkResult gap = sink.on_end_of_scan(from, {10, 0, 0});
  EXPECT_FALSE(gap.is_stored());
  EXPECT_NE(gap.reason().find("not stored: projections 9;"), std::string::npos) << gap.reason();
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::projection, 9, 1000)).is_stored());
  const SinkResult no_dark = sink.on_end_of_scan(from, {11, 0, 0});
  EXPECT_FALSE(no_dark.is_stored());
  EXPECT_NE(no_dark.reason().find("without a dark and a flat"), std::string::npos) << no_dark.reason();
  const SinkResult darks = sink.on_end_of_scan(from, {11, 2, 1});
  EXPECT_NE(darks.reason().find("darks 0, 1; flats 0;"), std::string::npos) << darks.reason();
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::dark, 0, 100)).is_stored());
  ASSERT_TRUE(sink.on_frame(from, frame(FrameKind::flat, 0, 5000)).is_stored());
  // A count no scan has is answered at once, naming the first ten missing.
  const SinkResult huge = sink.on_end_of_scan(from, {4000000000u, 1, 1});
  EXPECT_NE(huge.reason().find("projections 11, 12, 13, 14, 15, 16, 17, 18, 19, 20 and 3999999979 more"),
            std::string::npos)
      << huge.reason();
  EXPECT_TRUE(sink.on_end_of_scan(from, {11, 1, 1}).is_stored());
}

}  // namespace
}  // namespace dxct::pipeline
