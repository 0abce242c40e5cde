#include "acquisition/tcp/memory_sink.h"

#include <string>

namespace dxct::acquisition::tcp {

using protocol::describe;

SinkResult MemorySink::on_scan_header(
    const ConnectionInfo&, const protocol::ScanHeaderMessage& header) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (header_ && header_->json != header.json)
    return SinkResult::refused(
        "SCAN_HEADER differs from the scan header already stored; a server "
        "stores one scan: restart it for a new scan");
  header_ = header;
  return SinkResult::stored();
}

SinkResult MemorySink::on_frame(const ConnectionInfo&,
                                const protocol::FrameMessage& frame) {
  std::lock_guard<std::mutex> lock(mutex_);
  const FrameKey key{frame.kind, frame.index};
  auto it = frames_.find(key);
  if (it != frames_.end()) {
    if (it->second != frame)
      return SinkResult::refused(
          describe(frame) + " differs from the frame already stored under "
          "this kind and index; give every frame its own index");
    ++duplicates_;
    ++receive_counts_[key];
    return SinkResult::stored();
  }
  frames_.emplace(key, frame);
  receive_counts_[key] = 1;
  return SinkResult::stored();
}

SinkResult MemorySink::on_end_of_scan(const ConnectionInfo&,
                                      const protocol::EndOfScanMessage& end) {
  std::lock_guard<std::mutex> lock(mutex_);
  end_ = end;
  return SinkResult::stored();
}

std::optional<protocol::ScanHeaderMessage> MemorySink::scan_header() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return header_;
}

std::optional<protocol::EndOfScanMessage> MemorySink::end_of_scan() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return end_;
}

std::map<MemorySink::FrameKey, protocol::FrameMessage> MemorySink::frames()
    const {
  std::lock_guard<std::mutex> lock(mutex_);
  return frames_;
}

std::optional<protocol::FrameMessage> MemorySink::frame(
    protocol::FrameKind kind, uint32_t index) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = frames_.find({kind, index});
  if (it == frames_.end()) return std::nullopt;
  return it->second;
}

size_t MemorySink::frame_count() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return frames_.size();
}

size_t MemorySink::duplicate_frames() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return duplicates_;
}

std::map<MemorySink::FrameKey, size_t> MemorySink::receive_counts() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return receive_counts_;
}

}  // namespace dxct::acquisition::tcp
