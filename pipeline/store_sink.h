// The acquisition -> storage stage of `dxct live`: receives the messages of
// a scan from the TCP server and records them in a ScanStore (every frame
// synced to disk before it is acknowledged). A frame the store refuses
// (conflicting duplicate, wrong size, disk full) is answered with an ERROR
// naming the reason, and nothing is acknowledged that was not stored.
// After each frame is on disk it is handed to the StoreListener (the rest of
// the live pipeline), which sees a resumed recording from its start again.
// Projections are stored on `writers` threads at once (on_frame_async):
// each writes and syncs its pixels under pending/ alone, then lists and
// moves it (storage/scan_store.h) in batches: whichever writer comes to
// list first lists every projection written by then, with one scan.json
// write and one folder sync (a group commit). A slow disk's sync is then
// no longer paid once per frame in turn: 2 MB files written and synced,
// this machine's disk, 147 MB/s from one thread, 206 from 2, 251 from 4,
// 247 from 8 (docs/live.md). Dark and flat frames are stored at once.
// Thread-safe: the server calls it from its thread, the writers from
// theirs, the command waits on it.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "acquisition/tcp/frame_sink.h"
#include "pipeline/store_listener.h"
#include "storage/scan_store.h"

namespace dxct::pipeline {

class ScanStoreSink final : public acquisition::tcp::MessageSink {
 public:
  static constexpr int kDefaultWriters = 8;
  // listener may be null (record only); it must outlive the sink. writers:
  // the threads that store projections at once (>= 1).
  explicit ScanStoreSink(std::filesystem::path scan_folder, StoreListener* listener = nullptr,
                         int writers = kDefaultWriters);
  // Finishes the projections handed over (their completions are called).
  ~ScanStoreSink() override;
  ScanStoreSink(const ScanStoreSink&) = delete;
  ScanStoreSink& operator=(const ScanStoreSink&) = delete;

  // Reopens a recording already in the folder (after a crash or restart):
  // the listener is told its header, every stored frame and, if recorded,
  // its end. False when the folder holds no recording. Throws ScanError.
  bool resume_existing();

  acquisition::tcp::SinkResult on_scan_header(const acquisition::tcp::ConnectionInfo& from,
                                              const acquisition::protocol::ScanHeaderMessage& header) override;
  acquisition::tcp::SinkResult on_frame(const acquisition::tcp::ConnectionInfo& from,
                                        const acquisition::protocol::FrameMessage& frame) override;
  // A projection goes to a writer thread; other frames are stored at once.
  void on_frame_async(const acquisition::tcp::ConnectionInfo& from,
                      const acquisition::protocol::FrameMessage& frame, Completion done) override;
  acquisition::tcp::SinkResult on_end_of_scan(const acquisition::tcp::ConnectionInfo& from,
                                              const acquisition::protocol::EndOfScanMessage& end) override;

  // Waits until a scan has ended (every frame it announced is stored) or the
  // timeout passes; true when it has ended.
  bool wait_for_end(std::chrono::milliseconds timeout);
  int64_t projections_stored() const;

 private:
  struct Projection {
    int64_t index = 0;
    std::optional<double> angle_rad;
    std::optional<recon::ProjectionVector> vector;
    cv::Mat pixels;
    Clock::time_point received;
  };
  struct Job {
    Projection projection;
    Completion done;
  };
  // Opens the store and tells the listener what it holds; on failure the
  // sink refuses every later message with the reason (open_error_).
  void open_store(const std::string& header_json);
  // Hands a stored frame to the listener (mutex_ held).
  void tell(StoredKind kind, int64_t index, const cv::Mat& pixels, Clock::time_point received);
  // The refusal of a message that needs the recording open: why it could
  // not start, else `before_header`.
  acquisition::tcp::SinkResult not_open(const char* before_header = "a frame arrived before the scan header") const;
  static Projection copy_projection(const acquisition::protocol::FrameMessage& frame);
  static cv::Mat copy_pixels(const acquisition::protocol::FrameMessage& frame);
  // Stores one projection; any thread. Waits while another thread writes
  // the same index.
  acquisition::tcp::SinkResult store_projection(const Projection& projection);
  void writer_loop();

  std::filesystem::path folder_;
  StoreListener* listener_ = nullptr;
  mutable std::mutex mutex_;
  std::condition_variable ended_cv_;
  std::optional<storage::ScanStore> store_;
  std::string open_error_;  // why the recording could not start
  bool ended_ = false;
  // The frames handed to the listener: a duplicate of a frame stored but
  // refused (a failed move or listing) is handed on when it is resent.
  std::set<std::pair<StoredKind, int64_t>> told_;
  std::set<int64_t> writing_;  // projections between begin and finish (mutex_)
  std::condition_variable writing_cv_;
  // Written projections waiting to be listed: whichever writer next holds
  // mutex_ lists all of them at once (finish_projections).
  struct Listing {
    storage::ScanStore::PendingProjection projection;
    bool done = false;   // mutex_
    std::string error;   // why it was not stored
  };
  std::mutex listing_mutex_;
  // Each writer's own entry, on its stack: it waits (on mutex_) until done.
  std::vector<Listing*> to_list_;  // listing_mutex_
  void list_written(std::unique_lock<std::mutex>& lock);

  std::mutex jobs_mutex_;
  std::condition_variable jobs_cv_, idle_cv_;
  std::deque<Job> jobs_;
  int unfinished_ = 0;  // jobs queued or being stored
  bool closing_ = false;
  std::vector<std::thread> writers_;
};

}  // namespace dxct::pipeline
