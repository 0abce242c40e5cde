// An in-memory MessageSink (frame_sink.h): keeps the scan header, every
// distinct frame and END_OF_SCAN in memory, treating duplicates idempotently.
// For tests, benchmarks of the transport alone, and dry runs; it stores
// nothing durably, so an ACK from a server using it survives no crash.
//
// A duplicate frame (same kind and index) equal to the stored one is
// acknowledged again and counted; one with different content is refused (a
// client sending two different frames under one index has a bug). A second
// scan header different from the first is refused likewise.
//
// Thread-safe: the accessors may be called from any thread while a server
// calls the sink.
//
// Tests: tests/acquisition/test_tcp_server.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>

#include "acquisition/tcp/frame_sink.h"

namespace dxct::acquisition::tcp {

class MemorySink : public MessageSink {
 public:
  using FrameKey = std::pair<protocol::FrameKind, uint32_t>;

  SinkResult on_scan_header(const ConnectionInfo& from,
                            const protocol::ScanHeaderMessage& header) override;
  SinkResult on_frame(const ConnectionInfo& from,
                      const protocol::FrameMessage& frame) override;
  SinkResult on_end_of_scan(const ConnectionInfo& from,
                            const protocol::EndOfScanMessage& end) override;

  std::optional<protocol::ScanHeaderMessage> scan_header() const;
  std::optional<protocol::EndOfScanMessage> end_of_scan() const;
  // Every distinct frame, by (kind, index).
  std::map<FrameKey, protocol::FrameMessage> frames() const;
  std::optional<protocol::FrameMessage> frame(protocol::FrameKind kind,
                                              uint32_t index) const;
  size_t frame_count() const;
  // Frames received again with equal content (acknowledged, not stored).
  size_t duplicate_frames() const;
  // How many times each distinct frame was received (1 = no duplicate).
  std::map<FrameKey, size_t> receive_counts() const;

 private:
  mutable std::mutex mutex_;
  std::optional<protocol::ScanHeaderMessage> header_;
  std::optional<protocol::EndOfScanMessage> end_;
  std::map<FrameKey, protocol::FrameMessage> frames_;
  std::map<FrameKey, size_t> receive_counts_;
  size_t duplicates_ = 0;
};

}  // namespace dxct::acquisition::tcp
