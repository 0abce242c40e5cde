// The live pipeline after the storage stage (DESIGN.md section 1):
//
//   storage stage --StoredFrame--> [bounded queue] --> preprocessing thread
//     (dark/flat, -log, masks: ViewPreprocessor) --> LiveRefiner views
//     <-- recon thread: refinement rounds, then the final round
//
// The storage stage (ScanStoreSink) calls the StoreListener methods after
// each frame is on disk. A projection that finds the queue full is deferred
// (its pixels dropped, its file kept) and read back from the store when the
// queue has drained, so a slow reconstruction never holds back the sender
// and never drops a frame; calibration frames wait for room. Rounds
// run back to back while new views arrive; each takes every view present
// when it starts. After the end of the scan and once every frame before it
// has been preprocessed, the final round runs and the pipeline is done.
//
// Both threads are joined by stop() / the destructor; stop() makes a running
// round return early (its result is still published and checkpointed).
// Tests: tests/pipeline/test_live_pipeline.cpp.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "pipeline/live_refiner.h"
#include "pipeline/store_listener.h"
#include "preprocessing/detector_window.h"
#include "preprocessing/flat_field.h"

namespace dxct::pipeline {

struct PipelineStatus {
  int64_t frames_stored = 0;  // projections (acknowledged)
  int64_t frames_expected = 0;  // announced by the end of scan, else 0
  int64_t darks = 0, flats = 0;
  int64_t views_prepared = 0;
  int64_t frames_deferred = 0;  // queue full: read back from the store later
  int64_t invalid_pixels = 0;
  bool scan_ended = false;
  bool final_done = false;
  int rounds = 0;
  double store_ms = 0.0;       // receive -> on disk, last frame
  double preprocess_ms = 0.0;  // last frame
  double queue_ms = 0.0;       // on disk -> taken in by a round, last round
  double round_ms = 0.0;       // last round
};

struct LivePipelineOptions {
  RefinerOptions refiner;
  preprocessing::DetectorWindow window;  // crop and binning of every view
  preprocessing::RayWeights ray_weights = preprocessing::RayWeights::uniform;  // before the window
  size_t queue_capacity = 32;  // frames; more are deferred to the store
};

class LivePipeline final : public StoreListener {
 public:
  using RoundHandler = std::function<void(const RoundResult&)>;      // recon thread
  using StatusHandler = std::function<void(const PipelineStatus&)>;  // any thread

  LivePipeline(LivePipelineOptions options, RoundHandler on_round, StatusHandler on_status = {});
  ~LivePipeline() override;  // stop()

  // StoreListener (called by the storage stage).
  // preprocessing.bin auto is resolved here: from the stored projections'
  // vectors, else nominal_view; frames that bring their own vectors under a
  // header without a circular geometry: from the first projection's vector,
  // once it reaches the preprocessing stage (logged either way).
  void on_recording(const storage::ScanHeader& header,
                    const std::optional<recon::ProjectionVector>& nominal_view) override;
  void on_stored(StoredFrame frame) override;
  void on_ended(int64_t projections) override;

  // Stops both threads (a running round returns early) and joins them.
  void stop();
  // Waits until the final round has been published (true) or the timeout
  // passes. Rethrows an error of the recon or preprocessing thread.
  bool wait_final(std::chrono::milliseconds timeout);
  PipelineStatus status() const;
  // The crop and binning the views get (an auto bin resolved once the
  // recording has started, or once the first projection has been prepared
  // when only that projection's vector can tell).
  preprocessing::DetectorWindow window() const;

 private:
  struct Item;
  void preprocess_loop();
  void recon_loop();
  void fail(std::exception_ptr error);
  std::optional<StoredFrame> take_deferred();
  void push(Item item);  // blocks while the queue is full; nothing once stopped
  void publish_status();
  // The auto bin from the first projection's vector (preprocess thread).
  void resolve_bin_from(const recon::ProjectionVector& view);

  LivePipelineOptions options_;
  // The recording whose auto bin waits for its first projection (set by
  // on_recording; then the preprocess thread's alone).
  std::optional<storage::ScanHeader> unresolved_bin_;
  RoundHandler on_round_;
  StatusHandler on_status_;
  struct Queue;
  std::unique_ptr<Queue> queue_;
  std::unique_ptr<ViewPreprocessor> preprocessor_;
  std::unique_ptr<LiveRefiner> refiner_;
  std::thread preprocess_thread_, recon_thread_;
  std::atomic<bool> stopping_{false};
  // Set when preprocess_loop returns: stop() aborts the queue until then (an
  // abort reaches only a pop already waiting, not one about to start).
  std::atomic<bool> preprocess_exited_{false};

  mutable std::mutex mutex_;
  std::condition_variable cv_;  // new views, the end, failure, final
  PipelineStatus status_;
  bool preprocessed_end_ = false;  // every frame before the end is a view
  std::optional<Clock::time_point> oldest_pending_;  // stored time of the oldest view not in a round
  std::exception_ptr error_;
  std::deque<StoredFrame> deferred_;  // projections that found the queue full
};

}  // namespace dxct::pipeline
