// The acquisition -> storage stage of `dxct live`: receives the messages of
// a scan from the TCP server and records them in a ScanStore (every frame
// synced to disk before it is acknowledged). A frame the store refuses
// (conflicting duplicate, wrong size, disk full) is answered with an ERROR
// naming the reason, and nothing is acknowledged that was not stored.
// After each frame is on disk it is handed to the StoreListener (the rest of
// the live pipeline), which sees a resumed recording from its start again.
// Thread-safe: the server calls it from its thread, the command waits on it.
#pragma once

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>

#include "acquisition/tcp/frame_sink.h"
#include "pipeline/store_listener.h"
#include "storage/scan_store.h"

namespace dxct::pipeline {

class ScanStoreSink final : public acquisition::tcp::MessageSink {
 public:
  // listener may be null (record only); it must outlive the sink.
  explicit ScanStoreSink(std::filesystem::path scan_folder, StoreListener* listener = nullptr);

  // Reopens a recording already in the folder (after a crash or restart):
  // the listener is told its header, every stored frame and, if recorded,
  // its end. False when the folder holds no recording. Throws ScanError.
  bool resume_existing();

  acquisition::tcp::SinkResult on_scan_header(const acquisition::tcp::ConnectionInfo& from,
                                              const acquisition::protocol::ScanHeaderMessage& header) override;
  acquisition::tcp::SinkResult on_frame(const acquisition::tcp::ConnectionInfo& from,
                                        const acquisition::protocol::FrameMessage& frame) override;
  acquisition::tcp::SinkResult on_end_of_scan(const acquisition::tcp::ConnectionInfo& from,
                                              const acquisition::protocol::EndOfScanMessage& end) override;

  // Waits until a scan has ended (every frame it announced is stored) or the
  // timeout passes; true when it has ended.
  bool wait_for_end(std::chrono::milliseconds timeout);
  int64_t projections_stored() const;

 private:
  void open_store(const std::string& header_json);

  std::filesystem::path folder_;
  StoreListener* listener_ = nullptr;
  mutable std::mutex mutex_;
  std::condition_variable ended_cv_;
  std::optional<storage::ScanStore> store_;
  std::string header_json_;
  bool ended_ = false;
};

}  // namespace dxct::pipeline
