// Incremental decoder of the dxct wire protocol (docs/protocol.md).
//
//   Decoder decoder;                       // DecoderLimits{} by default
//   decoder.feed(bytes, n);                // whatever the socket delivered
//   while (auto message = decoder.next())  // whole messages, in order
//     handle(*message);
//
// next() returns std::nullopt while the front message is incomplete and
// throws ProtocolError (protocol_error.h) for bytes that are not a valid
// message: bad magic, unsupported version, corrupted header, unknown type or
// flags, a payload over its limit, a payload CRC mismatch, a payload size
// inconsistent with rows * cols * dtype, an unknown dtype or geometry kind,
// zero rows or cols, a NaN or infinite angle, JSON that is truncated or not
// an object, an ERROR reason that is not UTF-8... Every check that the
// header allows is made as soon as those bytes arrive: a length over the
// limit is refused from the 28-byte header, before anything is allocated
// for it, and a frame whose rows * cols disagree with its length from the
// first 16 payload bytes. Memory grows with the bytes actually fed, never
// with a length a peer claims.
//
// An error is final: the decoder keeps it (error()), drops its buffer and
// ignores later input; the server sends an ERROR and closes the connection.
// At a disconnect, has_partial() says whether the bytes of an incomplete
// message are being dropped.
//
// The decoder decodes both directions (a server gets SCAN_HEADER, frames and
// END_OF_SCAN; a client gets ACK and ERROR); which types a side accepts, the
// order of messages and duplicate frames are the session's concern: the same
// frame sent twice decodes to two equal messages.
//
// Tests: tests/acquisition/test_protocol.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <system_error>
#include <vector>

#include "acquisition/protocol/messages.h"
#include "acquisition/protocol/protocol_error.h"

namespace dxct::acquisition::protocol {

// Per-message size limits. Frames: rows <= max_rows, cols <= max_cols and
// rows * cols * bytes per pixel <= max_frame_bytes.
struct DecoderLimits {
  uint64_t max_scan_header_bytes = uint64_t{1} << 20;  // 1 MiB of JSON
  uint32_t max_rows = 8192;
  uint32_t max_cols = 8192;
  uint64_t max_frame_bytes = uint64_t{256} << 20;  // 256 MiB of pixels
  uint64_t max_error_bytes = uint64_t{64} << 10;   // 64 KiB of reason
};
// Throws std::invalid_argument naming a zero limit.
void validate(const DecoderLimits& limits);
// The largest payload a message of this type may have under the limits.
uint64_t max_payload_bytes(MessageType type, const DecoderLimits& limits);

class Decoder {
 public:
  explicit Decoder(const DecoderLimits& limits = DecoderLimits{});

  // Appends n bytes (ignored after an error).
  void feed(const uint8_t* data, size_t n);
  void feed(const std::vector<uint8_t>& bytes) {
    feed(bytes.data(), bytes.size());
  }

  // The next whole message, std::nullopt when more bytes are needed; throws
  // ProtocolError (again, for every later call) once the input is invalid.
  std::optional<Message> next();
  // The same, for error_code based code: on an error returns std::nullopt
  // and sets ec (category protocol_category()); error() has the reason.
  std::optional<Message> next(std::error_code& ec);

  // True when bytes are buffered that do not (yet) form a whole message,
  // e.g. after next() returned std::nullopt mid-frame.
  bool has_partial() const;
  // Bytes fed and not yet returned as messages.
  size_t buffered_bytes() const { return buffer_.size() - read_pos_; }

  bool failed() const { return error_.has_value(); }
  const std::optional<ProtocolError>& error() const { return error_; }
  const DecoderLimits& limits() const { return limits_; }

 private:
  std::optional<Message> decode_front();
  void consume(size_t n);

  DecoderLimits limits_;
  std::vector<uint8_t> buffer_;
  size_t read_pos_ = 0;  // buffer_[read_pos_..] is not yet decoded
  std::optional<ProtocolError> error_;
};

}  // namespace dxct::acquisition::protocol
