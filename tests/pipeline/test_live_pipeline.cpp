#include "pipeline/live_pipeline.h"

#include <algorithm>
#include <cmath>
#include <future>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "preprocessing/detector_window.h"
#include "storage/tiff_io.h"
#include "tests/pipeline/live_scene.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::pipeline {
namespace {

using namespace std::chrono_literals;
using test_scenes::make_live_scene;

StoredFrame as_frame(const PreparedView& v, int64_t rows, int64_t cols) {
  StoredFrame f;
  f.kind = StoredKind::projection;
  f.index = v.index;
  f.vector = v.vector;
  f.pixels = cv::Mat(static_cast<int>(rows), static_cast<int>(cols), CV_32F,
                     const_cast<float*>(v.tau.data()))
                 .clone();
  f.received = f.stored = Clock::now();
  return f;
}

struct Rounds {
  std::mutex mutex;
  std::vector<RoundResult> all;
  void add(const RoundResult& r) {
    std::lock_guard<std::mutex> lock(mutex);
    all.push_back(r);
  }
};

LivePipelineOptions options(int round_iterations) {
  LivePipelineOptions o;
  o.refiner.round_iterations = round_iterations;
  o.refiner.final_iterations = 300;
  o.refiner.refinement.automatic = false;  // the scan's grid (test_live_refiner.cpp tries the 2x grid)
  o.queue_capacity = 4;
  return o;
}

TEST(LivePipeline, FramesFasterThanRoundsAreAllTakenIn) {
  auto s = make_live_scene(24, 32);
  Rounds rounds;
  LivePipeline p(options(40), [&](const RoundResult& r) { rounds.add(r); });
  p.on_recording(s.header, std::nullopt);
  // Frames arrive in reverse order and faster than the rounds run (the
  // queue holds only 4); some arrive twice, as after a reconnect.
  for (auto it = s.views.rbegin(); it != s.views.rend(); ++it) {
    p.on_stored(as_frame(*it, 1, s.header.geometry.cols));
  }
  p.on_stored(as_frame(s.views[5], 1, s.header.geometry.cols));
  p.on_ended(24);
  ASSERT_TRUE(p.wait_final(60s));
  p.stop();
  ASSERT_FALSE(rounds.all.empty());
  const RoundResult& last = rounds.all.back();
  EXPECT_TRUE(last.final);
  EXPECT_EQ(last.projections, 24);
  EXPECT_GE(test_scenes::accuracy(last.labels, s.disc.truth), 0.99);
  for (size_t k = 1; k < rounds.all.size(); ++k) {
    EXPECT_EQ(rounds.all[k].round, rounds.all[k - 1].round + 1);
    EXPECT_GE(rounds.all[k].projections, rounds.all[k - 1].projections);
  }
  const PipelineStatus st = p.status();
  EXPECT_EQ(st.frames_stored, 25);  // one was a duplicate...
  EXPECT_EQ(st.views_prepared, 24);  // ...and is taken in once
  EXPECT_TRUE(st.final_done);
  EXPECT_EQ(st.rounds, last.round);
}

TEST(LivePipeline, RaysAreWeightedAsTheOptionsSay) {
  // Noise of +-delta ray by ray, which no segmentation fits: with the true
  // labels the residual is sum_r w_r delta^2, so transmission weights make it
  // the mean transmission times the uniform one (within what the few voxels
  // that the noise moves add).
  auto s = make_live_scene(24, 32);
  constexpr float delta = 0.02f;
  double weighted_sum = 0.0, rays = 0.0;
  for (auto& v : s.views) {
    for (size_t r = 0; r < v.tau.size(); ++r) {
      v.tau[r] += (r + static_cast<size_t>(v.index)) % 2 ? delta : -delta;
      weighted_sum += std::exp(-std::max(0.0f, v.tau[r]));
      rays += 1.0;
    }
  }
  const double mean_transmission = weighted_sum / rays;
  ASSERT_LT(mean_transmission, 0.9);  // the disc attenuates enough to tell
  double residual[2] = {0.0, 0.0};
  for (int k = 0; k < 2; ++k) {
    LivePipelineOptions o = options(40);
    o.ray_weights = k == 0 ? preprocessing::RayWeights::uniform : preprocessing::RayWeights::transmission;
    Rounds rounds;
    LivePipeline p(o, [&](const RoundResult& r) { rounds.add(r); });
    p.on_recording(s.header, std::nullopt);
    for (const auto& v : s.views) p.on_stored(as_frame(v, 1, s.header.geometry.cols));
    p.on_ended(24);
    ASSERT_TRUE(p.wait_final(60s));
    p.stop();
    ASSERT_FALSE(rounds.all.empty());
    const RoundResult& last = rounds.all.back();
    EXPECT_TRUE(last.final);
    EXPECT_GE(test_scenes::accuracy(last.labels, s.disc.truth), 0.99) << "weights " << k;
    residual[k] = last.residual;
  }
  EXPECT_NEAR(residual[0], rays * delta * delta, 0.05 * rays * delta * delta);
  EXPECT_NEAR(residual[1] / residual[0], mean_transmission, 0.03);
}

class LivePipelineStore : public test_support::TempDirTest {};

TEST_F(LivePipelineStore, AFullQueueDefersFramesToTheStoreInsteadOfHoldingBackTheSender) {
  auto s = make_live_scene(24, 32);
  Rounds rounds;
  LivePipelineOptions o = options(40);
  o.queue_capacity = 1;
  // The pipeline's own threads wait in the status handler until every frame
  // has been handed on: a preprocessing stage stuck on its first view.
  std::promise<void> open;
  std::shared_future<void> gate = open.get_future().share();
  const auto sender = std::this_thread::get_id();
  LivePipeline p(o, [&](const RoundResult& r) { rounds.add(r); },
                 [&](const PipelineStatus&) {
                   if (std::this_thread::get_id() != sender) gate.wait();
                 });
  p.on_recording(s.header, std::nullopt);
  std::vector<StoredFrame> frames;
  for (const auto& v : s.views) {
    frames.push_back(as_frame(v, 1, s.header.geometry.cols));
    frames.back().file = dir_ / ("p" + std::to_string(v.index) + ".tif");
    storage::write_tiff_pages(frames.back().file, {frames.back().pixels});
  }
  // on_stored returns at once even though nothing moves downstream.
  for (auto& f : frames) p.on_stored(std::move(f));
  EXPECT_GE(p.status().frames_deferred, 24 - 2);  // one in the stage, one queued
  open.set_value();
  p.on_ended(24);
  ASSERT_TRUE(p.wait_final(60s));
  p.stop();
  const PipelineStatus st = p.status();
  EXPECT_GT(st.frames_deferred, 0);
  EXPECT_EQ(st.views_prepared, 24);
  const RoundResult& last = rounds.all.back();
  EXPECT_TRUE(last.final);
  EXPECT_EQ(last.projections, 24);  // the end waited for the deferred frames
  EXPECT_GE(test_scenes::accuracy(last.labels, s.disc.truth), 0.99);
}

TEST_F(LivePipelineStore, ADeferredFrameWhoseFileIsGoneStopsThePipelineWithTheReason) {
  auto s = make_live_scene(8, 16);
  LivePipelineOptions o = options(40);
  o.queue_capacity = 1;
  std::promise<void> open;
  std::shared_future<void> gate = open.get_future().share();
  const auto sender = std::this_thread::get_id();
  LivePipeline p(o, [](const RoundResult&) {}, [&](const PipelineStatus&) {
    if (std::this_thread::get_id() != sender) gate.wait();
  });
  p.on_recording(s.header, std::nullopt);
  for (const auto& v : s.views) {
    StoredFrame f = as_frame(v, 1, s.header.geometry.cols);
    f.file = dir_ / "missing.tif";
    p.on_stored(std::move(f));
  }
  ASSERT_GT(p.status().frames_deferred, 0);
  open.set_value();
  p.on_ended(8);
  try {
    p.wait_final(60s);
    ADD_FAILURE() << "no error for a missing file";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("missing.tif"), std::string::npos) << e.what();
  }
  p.stop();
}

TEST(LivePipeline, RoundsRunWhileTheScanIsStillComing) {
  auto s = make_live_scene(24, 32);
  Rounds rounds;
  std::vector<PipelineStatus> statuses;
  std::mutex status_mutex;
  LivePipeline p(options(20), [&](const RoundResult& r) { rounds.add(r); },
                 [&](const PipelineStatus& st) {
                   std::lock_guard<std::mutex> lock(status_mutex);
                   statuses.push_back(st);
                 });
  p.on_recording(s.header, std::nullopt);
  for (const auto& v : s.views) {
    p.on_stored(as_frame(v, 1, s.header.geometry.cols));
    std::this_thread::sleep_for(30ms);
  }
  p.on_ended(24);
  ASSERT_TRUE(p.wait_final(60s));
  // Interim rounds were published before the end, with fewer projections.
  ASSERT_GE(rounds.all.size(), 3u);
  EXPECT_LT(rounds.all.front().projections, 24);
  EXPECT_FALSE(rounds.all.front().final);
  std::lock_guard<std::mutex> lock(status_mutex);
  ASSERT_FALSE(statuses.empty());
  EXPECT_TRUE(statuses.back().final_done);
  EXPECT_GT(statuses.back().round_ms, 0.0);
}

TEST(LivePipeline, StopEndsARunningRoundEarly) {
  auto s = make_live_scene(24, 32);
  Rounds rounds;
  LivePipelineOptions o = options(1000000);  // a round that would run for hours
  LivePipeline p(o, [&](const RoundResult& r) { rounds.add(r); });
  p.on_recording(s.header, std::nullopt);
  for (const auto& v : s.views) p.on_stored(as_frame(v, 1, s.header.geometry.cols));
  std::this_thread::sleep_for(300ms);
  const auto t0 = Clock::now();
  p.stop();
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 5.0);
  EXPECT_FALSE(p.wait_final(10ms));
  for (const auto& r : rounds.all) EXPECT_FALSE(r.final);
}

TEST(LivePipeline, AnEmptyScanIsAnError) {
  auto s = make_live_scene(4, 16);
  LivePipeline p(options(10), [](const RoundResult&) {});
  p.on_recording(s.header, std::nullopt);
  p.on_ended(0);
  EXPECT_THROW(p.wait_final(10s), std::runtime_error);
}

TEST(LivePipeline, AnAutoBinIsResolvedFromTheHeadersGeometry) {
  auto s = make_live_scene(4, 16);
  s.header.geometry.vectors.clear();  // a new recording: no projection stored yet
  // A view whose pixels are a quarter voxel wide at the axis.
  recon::ProjectionVector nominal = s.views[0].vector;
  const double width = preprocessing::pixel_width_at_axis_mm(s.header.geometry.type, 1, nominal);
  for (int d = 6; d < 12; ++d) nominal[static_cast<size_t>(d)] *= 0.25 * s.header.volume.vx_mm / width;
  LivePipelineOptions o = options(10);
  o.window.bin = preprocessing::kAutoBin;
  {
    LivePipeline p(o, [](const RoundResult&) {});
    p.on_recording(s.header, nominal);
    EXPECT_EQ(p.window().bin, 4);
  }
  // Frames that bring their own vectors and none stored: the first
  // projection's decides (AnAutoBinWaitsForTheFirstProjectionsVector).
  LivePipeline p(o, [](const RoundResult&) {});
  p.on_recording(s.header, std::nullopt);
  EXPECT_TRUE(p.window().is_auto());
}

// A header without a circular geometry, frames that bring their vectors: the
// first projection's vector sets the auto bin, as the recorded vectors do for
// `dxct reconstruct`. The detector here has four pixels for each of the
// scene's, each a quarter voxel wide and holding the scene pixel's value, so
// the views binned 4 to 1 are the scene's own and reconstruct it.
TEST(LivePipeline, AnAutoBinWaitsForTheFirstProjectionsVector) {
  auto s = make_live_scene(24, 32);
  constexpr int kFine = 4;
  ASSERT_NEAR(preprocessing::pixel_width_at_axis_mm(s.header.geometry.type, 1, s.views[0].vector),
              s.header.volume.vx_mm, 1e-9);  // the scene's pixels are a voxel wide
  storage::ScanHeader header = s.header;
  header.geometry.vectors.clear();
  header.geometry.cols *= kFine;
  std::vector<StoredFrame> frames;
  for (const auto& v : s.views) {
    PreparedView fine = v;
    fine.tau.clear();
    for (float t : v.tau) fine.tau.insert(fine.tau.end(), kFine, t);
    for (int d = 6; d < 12; ++d) fine.vector[static_cast<size_t>(d)] /= kFine;
    frames.push_back(as_frame(fine, 1, header.geometry.cols));
  }
  Rounds rounds;
  LivePipelineOptions o = options(40);
  o.window.bin = preprocessing::kAutoBin;
  LivePipeline p(o, [&](const RoundResult& r) { rounds.add(r); });
  p.on_recording(header, std::nullopt);
  EXPECT_TRUE(p.window().is_auto());  // nothing to tell from yet
  for (auto& f : frames) p.on_stored(std::move(f));
  p.on_ended(24);
  ASSERT_TRUE(p.wait_final(60s));
  p.stop();
  EXPECT_EQ(p.window().bin, kFine);
  EXPECT_EQ(p.status().views_prepared, 24);
  ASSERT_FALSE(rounds.all.empty());
  EXPECT_TRUE(rounds.all.back().final);
  EXPECT_GE(test_scenes::accuracy(rounds.all.back().labels, s.disc.truth), 0.99);
}

}  // namespace
}  // namespace dxct::pipeline
