#include "acquisition/protocol/messages.h"

#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "acquisition/protocol/wire.h"

namespace dxct::acquisition::protocol {

std::string to_string(MessageType type) {
  switch (type) {
    case MessageType::scan_header:
      return "SCAN_HEADER";
    case MessageType::dark:
      return "DARK";
    case MessageType::flat:
      return "FLAT";
    case MessageType::projection:
      return "PROJECTION";
    case MessageType::end_of_scan:
      return "END_OF_SCAN";
    case MessageType::ack:
      return "ACK";
    case MessageType::error:
      return "ERROR";
  }
  char buffer[16];
  std::snprintf(buffer, sizeof buffer, "type 0x%04x",
                static_cast<unsigned>(type));
  return buffer;
}

bool is_known_message_type(uint16_t value) {
  switch (static_cast<MessageType>(value)) {
    case MessageType::scan_header:
    case MessageType::dark:
    case MessageType::flat:
    case MessageType::projection:
    case MessageType::end_of_scan:
    case MessageType::ack:
    case MessageType::error:
      return true;
  }
  return false;
}

MessageType message_type(FrameKind kind) {
  switch (kind) {
    case FrameKind::dark:
      return MessageType::dark;
    case FrameKind::flat:
      return MessageType::flat;
    case FrameKind::projection:
      return MessageType::projection;
  }
  throw std::invalid_argument("unknown FrameKind " +
                              std::to_string(static_cast<int>(kind)) +
                              "; use dark, flat or projection");
}

const char* to_string(FrameKind kind) {
  switch (kind) {
    case FrameKind::dark:
      return "dark";
    case FrameKind::flat:
      return "flat";
    case FrameKind::projection:
      return "projection";
  }
  return "unknown frame kind";
}

const char* to_string(PixelType dtype) {
  switch (dtype) {
    case PixelType::uint16:
      return "uint16";
    case PixelType::float32:
      return "float32";
  }
  return "unknown dtype";
}

size_t bytes_per_pixel(PixelType dtype) {
  switch (dtype) {
    case PixelType::uint16:
      return 2;
    case PixelType::float32:
      return 4;
  }
  throw std::invalid_argument("unknown PixelType " +
                              std::to_string(static_cast<int>(dtype)) +
                              "; use uint16 or float32");
}

AckMessage ack_for(const FrameMessage& frame) {
  return AckMessage{message_type(frame.kind), frame.index};
}

MessageType message_type(const Message& message) {
  struct Visitor {
    MessageType operator()(const ScanHeaderMessage&) const {
      return MessageType::scan_header;
    }
    MessageType operator()(const FrameMessage& f) const {
      return message_type(f.kind);
    }
    MessageType operator()(const EndOfScanMessage&) const {
      return MessageType::end_of_scan;
    }
    MessageType operator()(const AckMessage&) const { return MessageType::ack; }
    MessageType operator()(const ErrorMessage&) const {
      return MessageType::error;
    }
  };
  return std::visit(Visitor{}, message);
}

std::string describe(const Message& message) {
  std::ostringstream s;
  s << to_string(message_type(message));
  if (const auto* h = std::get_if<ScanHeaderMessage>(&message)) {
    s << " (" << h->json.size() << " bytes of JSON)";
  } else if (const auto* f = std::get_if<FrameMessage>(&message)) {
    s << ' ' << f->index << " (" << f->rows << " x " << f->cols << ' '
      << to_string(f->dtype);
    if (f->angle_rad) s << ", angle " << *f->angle_rad << " rad";
    if (f->geometry_vector) s << ", geometry vector";
    s << ')';
  } else if (const auto* e = std::get_if<EndOfScanMessage>(&message)) {
    s << " (" << e->projection_count << " projections, " << e->dark_count
      << " dark, " << e->flat_count << " flat)";
  } else if (const auto* a = std::get_if<AckMessage>(&message)) {
    s << ' ' << to_string(a->acked) << ' ' << a->index;
  } else if (const auto* r = std::get_if<ErrorMessage>(&message)) {
    s << ": " << r->reason;
  }
  return s.str();
}

bool operator==(const ScanHeaderMessage& a, const ScanHeaderMessage& b) {
  return a.json == b.json;
}
bool operator==(const FrameMessage& a, const FrameMessage& b) {
  return a.kind == b.kind && a.index == b.index && a.angle_rad == b.angle_rad &&
         a.geometry_vector == b.geometry_vector && a.rows == b.rows &&
         a.cols == b.cols && a.dtype == b.dtype && a.pixels == b.pixels;
}
bool operator==(const EndOfScanMessage& a, const EndOfScanMessage& b) {
  return a.projection_count == b.projection_count &&
         a.dark_count == b.dark_count && a.flat_count == b.flat_count;
}
bool operator==(const AckMessage& a, const AckMessage& b) {
  return a.acked == b.acked && a.index == b.index;
}
bool operator==(const ErrorMessage& a, const ErrorMessage& b) {
  return a.reason == b.reason && a.retry == b.retry;
}
bool operator!=(const ScanHeaderMessage& a, const ScanHeaderMessage& b) {
  return !(a == b);
}
bool operator!=(const FrameMessage& a, const FrameMessage& b) {
  return !(a == b);
}
bool operator!=(const EndOfScanMessage& a, const EndOfScanMessage& b) {
  return !(a == b);
}
bool operator!=(const AckMessage& a, const AckMessage& b) { return !(a == b); }
bool operator!=(const ErrorMessage& a, const ErrorMessage& b) {
  return !(a == b);
}

namespace {

// Header + a payload of n bytes; the payload is filled in by the caller,
// then seal() writes the header with its CRCs.
std::vector<uint8_t> allocate(size_t payload_bytes) {
  return std::vector<uint8_t>(wire::kHeaderBytes + payload_bytes, 0);
}
void seal(std::vector<uint8_t>& bytes, MessageType type, uint32_t flags = 0) {
  wire::write_header(bytes.data(), type, bytes.data() + wire::kHeaderBytes,
                     bytes.size() - wire::kHeaderBytes, flags);
}

[[noreturn]] void refuse(const std::string& what, const std::string& reason) {
  throw std::invalid_argument("cannot encode " + what + ": " + reason);
}

}  // namespace

std::vector<uint8_t> encode(const ScanHeaderMessage& message) {
  if (auto p = wire::check_scan_header_json(message.json)) {
    refuse("SCAN_HEADER", p->reason);
  }
  auto bytes = allocate(message.json.size());
  std::memcpy(bytes.data() + wire::kHeaderBytes, message.json.data(),
              message.json.size());
  seal(bytes, MessageType::scan_header);
  return bytes;
}

std::vector<uint8_t> encode(const FrameMessage& message) {
  const MessageType type = message_type(message.kind);
  const std::string name = wire::frame_name(message.kind, message.index);
  if (message.angle_rad && message.geometry_vector) {
    refuse(name,
           "both angle_rad and geometry_vector are set; give exactly "
           "one");
  }
  wire::GeometryKind geometry = wire::GeometryKind::none;
  if (message.angle_rad) geometry = wire::GeometryKind::angle;
  if (message.geometry_vector) geometry = wire::GeometryKind::vector;
  if (message.dtype != PixelType::uint16 &&
      message.dtype != PixelType::float32) {
    refuse(name, "unknown dtype " +
                     std::to_string(static_cast<int>(message.dtype)) +
                     "; use uint16 or float32");
  }
  const uint64_t pixel_bytes =
      uint64_t{message.rows} * message.cols * bytes_per_pixel(message.dtype);
  if (message.rows > 0 && message.cols > 0 &&
      message.pixels.size() != pixel_bytes) {
    refuse(name, "pixels holds " + std::to_string(message.pixels.size()) +
                     " bytes, but " + std::to_string(message.rows) +
                     " rows x " + std::to_string(message.cols) + " cols of " +
                     to_string(message.dtype) + " take " +
                     std::to_string(pixel_bytes));
  }
  wire::FramePrefix prefix;
  prefix.index = message.index;
  prefix.rows = message.rows;
  prefix.cols = message.cols;
  prefix.dtype = static_cast<uint8_t>(message.dtype);
  prefix.geometry = static_cast<uint8_t>(geometry);
  const size_t payload_bytes = wire::kFramePrefixBytes +
                               wire::geometry_bytes(geometry) +
                               message.pixels.size();
  if (auto p = wire::check_frame_prefix(message.kind, prefix, payload_bytes,
                                        wire::FrameLimits{})) {
    refuse(name, p->reason);
  }
  if (auto p = wire::check_geometry_values(message)) refuse(name, p->reason);

  auto bytes = allocate(payload_bytes);
  uint8_t* out = bytes.data() + wire::kHeaderBytes;
  wire::put_u32(out, prefix.index);
  wire::put_u32(out + 4, prefix.rows);
  wire::put_u32(out + 8, prefix.cols);
  out[12] = prefix.dtype;
  out[13] = prefix.geometry;
  wire::put_u16(out + 14, 0);
  out += wire::kFramePrefixBytes;
  if (message.angle_rad) {
    wire::put_f64(out, *message.angle_rad);
    out += wire::kAngleBytes;
  }
  if (message.geometry_vector) {
    for (double v : *message.geometry_vector) {
      wire::put_f64(out, v);
      out += 8;
    }
  }
  if (!message.pixels.empty()) {
    std::memcpy(out, message.pixels.data(), message.pixels.size());
  }
  seal(bytes, type);
  return bytes;
}

std::vector<uint8_t> encode(const EndOfScanMessage& message) {
  auto bytes = allocate(wire::kEndOfScanBytes);
  uint8_t* out = bytes.data() + wire::kHeaderBytes;
  wire::put_u32(out, message.projection_count);
  wire::put_u32(out + 4, message.dark_count);
  wire::put_u32(out + 8, message.flat_count);
  seal(bytes, MessageType::end_of_scan);
  return bytes;
}

std::vector<uint8_t> encode(const AckMessage& message) {
  if (!wire::is_ackable(message.acked)) {
    refuse("ACK", "it names " + to_string(message.acked) +
                      "; an ACK names SCAN_HEADER, DARK, FLAT, PROJECTION "
                      "or END_OF_SCAN");
  }
  if ((message.acked == MessageType::scan_header ||
       message.acked == MessageType::end_of_scan) &&
      message.index != 0) {
    refuse("ACK", "an ACK of " + to_string(message.acked) +
                      " has index 0, not " + std::to_string(message.index));
  }
  auto bytes = allocate(wire::kAckBytes);
  uint8_t* out = bytes.data() + wire::kHeaderBytes;
  wire::put_u16(out, static_cast<uint16_t>(message.acked));
  wire::put_u16(out + 2, 0);
  wire::put_u32(out + 4, message.index);
  seal(bytes, MessageType::ack);
  return bytes;
}

std::vector<uint8_t> encode(const ErrorMessage& message) {
  if (auto p = wire::check_error_reason(message.reason)) {
    refuse("ERROR", p->reason);
  }
  auto bytes = allocate(message.reason.size());
  std::memcpy(bytes.data() + wire::kHeaderBytes, message.reason.data(),
              message.reason.size());
  seal(bytes, MessageType::error, message.retry ? wire::kErrorRetryFlag : 0);
  return bytes;
}

std::vector<uint8_t> encode(const Message& message) {
  return std::visit([](const auto& m) { return encode(m); }, message);
}

}  // namespace dxct::acquisition::protocol
