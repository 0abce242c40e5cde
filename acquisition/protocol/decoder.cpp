#include "acquisition/protocol/decoder.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "acquisition/protocol/wire.h"

namespace dxct::acquisition::protocol {

void validate(const DecoderLimits& limits) {
  const auto refuse_zero = [](const char* name) {
    throw std::invalid_argument(std::string("protocol limit ") + name +
                                " is 0; give a positive limit (docs/"
                                "protocol.md lists the defaults)");
  };
  if (limits.max_scan_header_bytes == 0) refuse_zero("max_scan_header_bytes");
  if (limits.max_rows == 0) refuse_zero("max_rows");
  if (limits.max_cols == 0) refuse_zero("max_cols");
  if (limits.max_frame_bytes == 0) refuse_zero("max_frame_bytes");
  if (limits.max_error_bytes == 0) refuse_zero("max_error_bytes");
}

uint64_t max_payload_bytes(MessageType type, const DecoderLimits& limits) {
  // rows, cols < 2^32, so max_rows * max_cols * 4 < 2^66: bound it first.
  const uint64_t pixels = uint64_t{limits.max_rows} * limits.max_cols;
  const uint64_t pixel_bytes =
      pixels > limits.max_frame_bytes / 4 ? limits.max_frame_bytes : pixels * 4;
  switch (type) {
    case MessageType::scan_header:
      return limits.max_scan_header_bytes;
    case MessageType::dark:
    case MessageType::flat:
      return wire::kFramePrefixBytes + pixel_bytes;
    case MessageType::projection:
      return wire::kFramePrefixBytes + wire::kVectorBytes + pixel_bytes;
    case MessageType::end_of_scan:
      return wire::kEndOfScanBytes;
    case MessageType::ack:
      return wire::kAckBytes;
    case MessageType::error:
      return limits.max_error_bytes;
  }
  return 0;
}

namespace {

[[noreturn]] void fail(ProtocolErrorCode code, const std::string& reason) {
  throw ProtocolError(code, reason);
}
[[noreturn]] void fail(const wire::Problem& problem) {
  throw ProtocolError(problem.code, problem.reason);
}

std::string hex_and_text(const uint8_t* bytes, size_t n) {
  std::string hex, text;
  for (size_t i = 0; i < n; ++i) {
    char b[4];
    std::snprintf(b, sizeof b, i == 0 ? "%02x" : " %02x", bytes[i]);
    hex += b;
    text += std::isprint(bytes[i]) ? static_cast<char>(bytes[i]) : '.';
  }
  return hex + " (\"" + text + "\")";
}

std::string hex32(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "0x%08x", v);
  return b;
}

bool is_frame(MessageType type) {
  return type == MessageType::dark || type == MessageType::flat ||
         type == MessageType::projection;
}

FrameKind frame_kind(MessageType type) {
  switch (type) {
    case MessageType::dark:
      return FrameKind::dark;
    case MessageType::flat:
      return FrameKind::flat;
    default:
      return FrameKind::projection;
  }
}

wire::FrameLimits frame_limits(const DecoderLimits& limits) {
  wire::FrameLimits f;
  f.max_rows = limits.max_rows;
  f.max_cols = limits.max_cols;
  f.max_frame_bytes = limits.max_frame_bytes;
  return f;
}

// Checks the 28-byte header; returns its type.
MessageType check_header(const wire::Header& h, const uint8_t* bytes,
                         const DecoderLimits& limits) {
  const uint32_t computed = wire::crc32(bytes, wire::kHeaderCrcOffset);
  if (computed != h.header_crc32) {
    fail(ProtocolErrorCode::header_crc_mismatch,
         "message header CRC-32 mismatch (the header says " +
             hex32(h.header_crc32) + ", its bytes give " + hex32(computed) +
             "): the header was corrupted in transit or the stream lost its "
             "framing; resend the message on a new connection");
  }
  if (!is_known_message_type(h.type)) {
    char b[8];
    std::snprintf(b, sizeof b, "0x%04x", static_cast<unsigned>(h.type));
    fail(ProtocolErrorCode::unknown_type,
         std::string("unknown message type ") + b +
             "; use one of: SCAN_HEADER (0x0001), DARK (0x0002), FLAT "
             "(0x0003), PROJECTION (0x0004), END_OF_SCAN (0x0005), ACK "
             "(0x0081), ERROR (0x0082)");
  }
  const auto type = static_cast<MessageType>(h.type);
  const uint32_t allowed = type == MessageType::error ? wire::kErrorRetryFlag : 0;
  if ((h.flags & ~allowed) != 0) {
    fail(ProtocolErrorCode::unknown_flags,
         "unknown flags " + hex32(h.flags) + " in a " + to_string(type) + " header; protocol version 1 " +
             (type == MessageType::error ? "defines only 0x00000001 (retry) for it"
                                         : "defines none for it: send 0"));
  }
  const uint64_t length = h.payload_length;
  if (type == MessageType::end_of_scan || type == MessageType::ack) {
    const uint64_t expected = max_payload_bytes(type, limits);
    if (length != expected) {
      fail(ProtocolErrorCode::payload_size_mismatch,
           to_string(type) + " payload must be " + std::to_string(expected) +
               " bytes; the header says " + std::to_string(length));
    }
    return type;
  }
  const uint64_t limit = max_payload_bytes(type, limits);
  if (length > limit) {
    std::string what;
    if (type == MessageType::scan_header) {
      what =
          "the scan header JSON limit; shorten the scan.json content or "
          "raise max_scan_header_bytes";
    } else if (type == MessageType::error) {
      what = "the ERROR reason limit; send a shorter reason";
    } else {
      what = "the frame limit (rows <= " + std::to_string(limits.max_rows) +
             ", cols <= " + std::to_string(limits.max_cols) +
             ", rows * cols * bytes per pixel <= " +
             std::to_string(limits.max_frame_bytes) +
             "); bin or crop the detector, or raise the server's frame "
             "limits";
    }
    fail(ProtocolErrorCode::payload_too_large,
         to_string(type) + " payload of " + std::to_string(length) +
             " bytes is over the limit of " + std::to_string(limit) +
             " bytes for " + what);
  }
  if (is_frame(type) && length < wire::kFramePrefixBytes) {
    fail(ProtocolErrorCode::payload_size_mismatch,
         to_string(type) + " payload of " + std::to_string(length) +
             " bytes is shorter than the " +
             std::to_string(wire::kFramePrefixBytes) +
             "-byte frame prefix (index, rows, cols, dtype, geometry)");
  }
  return type;
}

FrameMessage decode_frame(MessageType type, const uint8_t* p, size_t n,
                          const DecoderLimits& limits) {
  const FrameKind kind = frame_kind(type);
  const wire::FramePrefix prefix = wire::read_frame_prefix(p);
  if (auto problem =
          wire::check_frame_prefix(kind, prefix, n, frame_limits(limits))) {
    fail(*problem);
  }
  FrameMessage f;
  f.kind = kind;
  f.index = prefix.index;
  f.rows = prefix.rows;
  f.cols = prefix.cols;
  f.dtype = static_cast<PixelType>(prefix.dtype);
  const uint8_t* q = p + wire::kFramePrefixBytes;
  const auto geometry = static_cast<wire::GeometryKind>(prefix.geometry);
  if (geometry == wire::GeometryKind::angle) {
    f.angle_rad = wire::get_f64(q);
  } else if (geometry == wire::GeometryKind::vector) {
    std::array<double, 12> v{};
    for (size_t i = 0; i < v.size(); ++i) v[i] = wire::get_f64(q + 8 * i);
    f.geometry_vector = v;
  }
  q += wire::geometry_bytes(geometry);
  if (auto problem = wire::check_geometry_values(f)) fail(*problem);
  f.pixels.assign(q, p + n);
  return f;
}

AckMessage decode_ack(const uint8_t* p) {
  const uint16_t acked = wire::get_u16(p);
  const uint16_t reserved = wire::get_u16(p + 2);
  const uint32_t index = wire::get_u32(p + 4);
  if (!is_known_message_type(acked) ||
      !wire::is_ackable(static_cast<MessageType>(acked))) {
    fail(ProtocolErrorCode::invalid_field,
         "ACK names " + to_string(static_cast<MessageType>(acked)) +
             "; an ACK names SCAN_HEADER, DARK, FLAT, PROJECTION or "
             "END_OF_SCAN");
  }
  const auto type = static_cast<MessageType>(acked);
  if (reserved != 0) {
    fail(ProtocolErrorCode::invalid_field,
         "ACK has reserved bytes 2..3 set to " + std::to_string(reserved) +
             "; send 0");
  }
  if ((type == MessageType::scan_header || type == MessageType::end_of_scan) &&
      index != 0) {
    fail(ProtocolErrorCode::invalid_field,
         "ACK of " + to_string(type) + " has index " + std::to_string(index) +
             "; it must be 0");
  }
  return AckMessage{type, index};
}

}  // namespace

Decoder::Decoder(const DecoderLimits& limits) : limits_(limits) {
  validate(limits_);
}

void Decoder::feed(const uint8_t* data, size_t n) {
  if (error_ || n == 0) return;
  // Drop decoded bytes once they are at least half the buffer: amortized
  // O(1) per byte, and the buffer stays within twice the unread bytes.
  if (read_pos_ > 0 && read_pos_ >= buffer_.size() - read_pos_) {
    buffer_.erase(buffer_.begin(),
                  buffer_.begin() + static_cast<std::ptrdiff_t>(read_pos_));
    read_pos_ = 0;
  }
  buffer_.insert(buffer_.end(), data, data + n);
}

std::optional<Message> Decoder::next() {
  if (error_) throw *error_;
  try {
    return decode_front();
  } catch (const ProtocolError& e) {
    error_ = e;
    std::vector<uint8_t>().swap(buffer_);
    read_pos_ = 0;
    throw;
  }
}

std::optional<Message> Decoder::next(std::error_code& ec) {
  ec.clear();
  try {
    return next();
  } catch (const ProtocolError& e) {
    ec = make_error_code(e.code());
    return std::nullopt;
  }
}

bool Decoder::has_partial() const {
  const size_t avail = buffered_bytes();
  if (avail == 0) return false;
  if (avail < wire::kHeaderBytes) return true;
  const uint64_t length =
      wire::get_u64(buffer_.data() + read_pos_ + wire::kLengthOffset);
  return length > avail - wire::kHeaderBytes;
}

void Decoder::consume(size_t n) {
  read_pos_ += n;
  if (read_pos_ == buffer_.size()) {
    buffer_.clear();  // keeps the capacity for the next frame
    read_pos_ = 0;
  }
}

std::optional<Message> Decoder::decode_front() {
  const size_t avail = buffered_bytes();
  const uint8_t* p = buffer_.data() + read_pos_;
  if (avail == 0) return std::nullopt;

  // Refuse a foreign stream (e.g. "GET / HTTP/1.1") from its first byte.
  const size_t magic_bytes = std::min(avail, wire::kMagic.size());
  if (std::memcmp(p, wire::kMagic.data(), magic_bytes) != 0) {
    fail(ProtocolErrorCode::bad_magic,
         "bad magic bytes " + hex_and_text(p, magic_bytes) +
             " at the start of a message; expected " +
             hex_and_text(wire::kMagic.data(), wire::kMagic.size()) +
             ": the peer does not speak the dxct protocol (docs/protocol.md) "
             "or the stream lost its framing");
  }
  if (avail < wire::kVersionOffset + 2) return std::nullopt;
  const uint16_t version = wire::get_u16(p + wire::kVersionOffset);
  if (version != wire::kVersion) {
    fail(ProtocolErrorCode::unsupported_version,
         "unsupported protocol version " + std::to_string(version) +
             "; this side speaks version " + std::to_string(wire::kVersion) +
             ": use a client and server of matching dxct versions");
  }
  if (avail < wire::kHeaderBytes) return std::nullopt;

  const wire::Header header = wire::read_header(p);
  const MessageType type = check_header(header, p, limits_);
  const uint64_t length = header.payload_length;  // within the limits now
  const uint8_t* payload = p + wire::kHeaderBytes;
  const size_t have = avail - wire::kHeaderBytes;

  // A frame's size must match its rows * cols * dtype: check it from the
  // prefix instead of waiting for (up to) max_frame_bytes of pixels.
  if (is_frame(type) && have >= wire::kFramePrefixBytes && have < length) {
    if (auto problem = wire::check_frame_prefix(
            frame_kind(type), wire::read_frame_prefix(payload), length,
            frame_limits(limits_))) {
      fail(*problem);
    }
  }
  if (have < length) return std::nullopt;

  const auto n = static_cast<size_t>(length);
  const uint32_t computed = wire::crc32(payload, n);
  if (computed != header.payload_crc32) {
    fail(ProtocolErrorCode::payload_crc_mismatch,
         to_string(type) + " payload CRC-32 mismatch (the header says " +
             hex32(header.payload_crc32) + ", the " + std::to_string(n) +
             " payload bytes give " + hex32(computed) +
             "): the payload was corrupted in transit; resend it");
  }

  std::optional<Message> message;
  switch (type) {
    case MessageType::scan_header: {
      ScanHeaderMessage h;
      h.json.assign(reinterpret_cast<const char*>(payload), n);
      if (auto problem = wire::check_scan_header_json(h.json)) fail(*problem);
      message = std::move(h);
      break;
    }
    case MessageType::dark:
    case MessageType::flat:
    case MessageType::projection:
      message = decode_frame(type, payload, n, limits_);
      break;
    case MessageType::end_of_scan: {
      EndOfScanMessage e;
      e.projection_count = wire::get_u32(payload);
      e.dark_count = wire::get_u32(payload + 4);
      e.flat_count = wire::get_u32(payload + 8);
      message = e;
      break;
    }
    case MessageType::ack:
      message = decode_ack(payload);
      break;
    case MessageType::error: {
      ErrorMessage e;
      e.reason.assign(reinterpret_cast<const char*>(payload), n);
      e.retry = (header.flags & wire::kErrorRetryFlag) != 0;
      if (auto problem = wire::check_error_reason(e.reason)) fail(*problem);
      message = std::move(e);
      break;
    }
  }
  consume(wire::kHeaderBytes + n);
  return message;
}

}  // namespace dxct::acquisition::protocol
