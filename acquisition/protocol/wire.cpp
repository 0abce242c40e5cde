#include "acquisition/protocol/wire.h"

#include <isa-l/crc.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

namespace dxct::acquisition::protocol::wire {

size_t geometry_bytes(GeometryKind kind) {
  switch (kind) {
    case GeometryKind::none:
      return 0;
    case GeometryKind::angle:
      return kAngleBytes;
    case GeometryKind::vector:
      return kVectorBytes;
  }
  return 0;
}

uint32_t crc32(const uint8_t* data, size_t n) {
  // ISA-L takes a 64-bit length; zero bytes give 0, as zlib's crc32 does.
  return n == 0 ? 0u : ::crc32_gzip_refl(0, data, static_cast<uint64_t>(n));
}

Header read_header(const uint8_t* bytes) {
  Header h;
  std::memcpy(h.magic.data(), bytes, 4);
  h.version = get_u16(bytes + kVersionOffset);
  h.type = get_u16(bytes + kTypeOffset);
  h.flags = get_u32(bytes + kFlagsOffset);
  h.payload_length = get_u64(bytes + kLengthOffset);
  h.payload_crc32 = get_u32(bytes + kPayloadCrcOffset);
  h.header_crc32 = get_u32(bytes + kHeaderCrcOffset);
  return h;
}

void write_header(uint8_t* out, MessageType type, const uint8_t* payload,
                  uint64_t payload_length, uint32_t flags) {
  std::memcpy(out, kMagic.data(), 4);
  put_u16(out + kVersionOffset, kVersion);
  put_u16(out + kTypeOffset, static_cast<uint16_t>(type));
  put_u32(out + kFlagsOffset, flags);
  put_u64(out + kLengthOffset, payload_length);
  put_u32(out + kPayloadCrcOffset,
          crc32(payload, static_cast<size_t>(payload_length)));
  put_u32(out + kHeaderCrcOffset, crc32(out, kHeaderCrcOffset));
}

FramePrefix read_frame_prefix(const uint8_t* bytes) {
  FramePrefix p;
  p.index = get_u32(bytes);
  p.rows = get_u32(bytes + 4);
  p.cols = get_u32(bytes + 8);
  p.dtype = bytes[12];
  p.geometry = bytes[13];
  p.reserved = get_u16(bytes + 14);
  return p;
}

std::string frame_name(FrameKind kind, uint32_t index) {
  return to_string(message_type(kind)) + " " + std::to_string(index);
}

namespace {

Problem problem(ProtocolErrorCode code, const std::string& reason) {
  return Problem{code, reason};
}

const char* geometry_words(GeometryKind kind) {
  switch (kind) {
    case GeometryKind::none:
      return "no geometry";
    case GeometryKind::angle:
      return "an angle";
    case GeometryKind::vector:
      return "a geometry vector";
  }
  return "?";
}

}  // namespace

std::optional<Problem> check_frame_prefix(FrameKind kind,
                                          const FramePrefix& prefix,
                                          uint64_t payload_length,
                                          const FrameLimits& limits) {
  const std::string name = frame_name(kind, prefix.index);
  std::ostringstream s;
  if (prefix.dtype != static_cast<uint8_t>(PixelType::uint16) &&
      prefix.dtype != static_cast<uint8_t>(PixelType::float32)) {
    s << name << " has unknown dtype " << int{prefix.dtype}
      << "; use 1 (uint16) or 2 (float32)";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (prefix.geometry > static_cast<uint8_t>(GeometryKind::vector)) {
    s << name << " has unknown geometry kind " << int{prefix.geometry}
      << "; use 0 (none: dark and flat frames), 1 (angle_rad) or 2 "
         "(12-number vector)";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  const auto geometry = static_cast<GeometryKind>(prefix.geometry);
  if (kind == FrameKind::projection && geometry == GeometryKind::none) {
    s << name
      << " has no geometry (geometry kind 0); send 1 with angle_rad "
         "or 2 with a 12-number geometry vector";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (kind != FrameKind::projection && geometry != GeometryKind::none) {
    s << name << " carries " << geometry_words(geometry) << " (geometry kind "
      << int{prefix.geometry}
      << "); dark and flat frames have none: send geometry kind 0";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (prefix.reserved != 0) {
    s << name << " has reserved bytes 14..15 set to " << prefix.reserved
      << "; send 0";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (prefix.rows == 0 || prefix.cols == 0) {
    s << name << " has rows " << prefix.rows << " and cols " << prefix.cols
      << "; both must be at least 1";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (prefix.rows > limits.max_rows || prefix.cols > limits.max_cols) {
    s << name << " is " << prefix.rows << " rows x " << prefix.cols
      << " cols, over the limit of " << limits.max_rows << " x "
      << limits.max_cols
      << ": bin or crop the detector, or raise the server's frame limits";
    return problem(ProtocolErrorCode::payload_too_large, s.str());
  }
  const auto dtype = static_cast<PixelType>(prefix.dtype);
  const uint64_t bpp = bytes_per_pixel(dtype);
  const uint64_t pixels = uint64_t{prefix.rows} * prefix.cols;  // < 2^64
  const uint64_t fixed = kFramePrefixBytes + geometry_bytes(geometry);
  if (pixels > (std::numeric_limits<uint64_t>::max() - fixed) / bpp ||
      pixels * bpp > limits.max_frame_bytes) {
    s << name << " of " << prefix.rows << " x " << prefix.cols << ' '
      << to_string(dtype) << " pixels is over the limit of "
      << limits.max_frame_bytes
      << " pixel bytes per frame: bin or crop the detector, or raise the "
         "server's frame limits";
    return problem(ProtocolErrorCode::payload_too_large, s.str());
  }
  const uint64_t expected = fixed + pixels * bpp;
  if (payload_length != expected) {
    s << name << " payload is " << payload_length << " bytes, but "
      << prefix.rows << " rows x " << prefix.cols << " cols of "
      << to_string(dtype) << " with " << geometry_words(geometry) << " take "
      << expected << " (" << kFramePrefixBytes << " + "
      << geometry_bytes(geometry) << " + " << pixels * bpp
      << "): send exactly rows * cols pixels";
    return problem(ProtocolErrorCode::payload_size_mismatch, s.str());
  }
  return std::nullopt;
}

std::optional<Problem> check_geometry_values(const FrameMessage& frame) {
  const std::string name = frame_name(frame.kind, frame.index);
  std::ostringstream s;
  if (frame.angle_rad && !std::isfinite(*frame.angle_rad)) {
    s << name << " has angle_rad " << *frame.angle_rad
      << "; send a finite angle in radians";
    return problem(ProtocolErrorCode::invalid_field, s.str());
  }
  if (frame.geometry_vector) {
    const auto& v = *frame.geometry_vector;
    for (size_t i = 0; i < v.size(); ++i) {
      if (!std::isfinite(v[i])) {
        s << name << " has geometry vector element " << i << " = " << v[i]
          << "; send 12 finite numbers [ray_or_src(3), det(3), u(3), v(3)]";
        return problem(ProtocolErrorCode::invalid_field, s.str());
      }
    }
  }
  return std::nullopt;
}

namespace {

// A SAX consumer that builds nothing (any depth, no recursion) and notes
// whether the top-level value is an object and why parsing failed.
class JsonChecker : public nlohmann::json_sax<nlohmann::json> {
 public:
  bool null() override { return value(); }
  bool boolean(bool) override { return value(); }
  bool number_integer(number_integer_t) override { return value(); }
  bool number_unsigned(number_unsigned_t) override { return value(); }
  bool number_float(number_float_t, const string_t&) override {
    return value();
  }
  bool string(string_t&) override { return value(); }
  bool binary(binary_t&) override { return value(); }
  bool start_object(std::size_t) override {
    if (!started_) top_is_object_ = true;
    started_ = true;
    return true;
  }
  bool key(string_t&) override { return true; }
  bool end_object() override { return true; }
  bool start_array(std::size_t) override { return value(); }
  bool end_array() override { return true; }
  bool parse_error(std::size_t, const std::string&,
                   const nlohmann::detail::exception& ex) override {
    error_ = ex.what();
    return false;
  }

  bool top_is_object() const { return top_is_object_; }
  const std::string& error() const { return error_; }

 private:
  bool value() {
    started_ = true;
    return true;
  }
  bool started_ = false;
  bool top_is_object_ = false;
  std::string error_;
};

}  // namespace

std::optional<Problem> check_scan_header_json(const std::string& json) {
  if (json.empty()) {
    return problem(ProtocolErrorCode::invalid_json,
                   "SCAN_HEADER is empty; send the scan.json content "
                   "(docs/scan_format.md) as UTF-8 JSON");
  }
  JsonChecker checker;
  const bool ok = nlohmann::json::sax_parse(
      json.data(), json.data() + json.size(), &checker,
      nlohmann::json::input_format_t::json, /*strict=*/true);
  if (!ok) {
    std::string detail = checker.error();
    const bool truncated =
        detail.find("unexpected end of input") != std::string::npos;
    return problem(ProtocolErrorCode::invalid_json,
                   std::string("SCAN_HEADER is not valid JSON") +
                       (truncated ? " (truncated)" : "") + ": " + detail +
                       "; send the whole scan.json content as UTF-8 JSON");
  }
  if (!checker.top_is_object()) {
    return problem(ProtocolErrorCode::invalid_json,
                   "SCAN_HEADER JSON is not an object; send the scan.json "
                   "content: {\"geometry\": ..., \"volume\": ..., "
                   "\"materials\": ...}");
  }
  return std::nullopt;
}

std::optional<Problem> check_error_reason(const std::string& reason) {
  if (reason.empty()) {
    return problem(ProtocolErrorCode::invalid_field,
                   "ERROR has an empty reason; say why the connection is "
                   "closed");
  }
  size_t bad = 0;
  if (!is_valid_utf8(reason.data(), reason.size(), &bad)) {
    return problem(ProtocolErrorCode::invalid_utf8,
                   "ERROR reason is not UTF-8 (bad byte at offset " +
                       std::to_string(bad) + "); send UTF-8 text");
  }
  return std::nullopt;
}

bool is_valid_utf8(const char* text, size_t n, size_t* bad_offset) {
  const auto* s = reinterpret_cast<const unsigned char*>(text);
  size_t i = 0;
  while (i < n) {
    const unsigned c = s[i];
    size_t len = 0;
    unsigned lo = 0x80, hi = 0xBF;  // allowed range of the second byte
    if (c < 0x80) {
      ++i;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0) lo = 0xA0;  // no overlong forms
      if (c == 0xED) hi = 0x9F;  // no surrogates
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0) lo = 0x90;  // no overlong forms
      if (c == 0xF4) hi = 0x8F;  // nothing above U+10FFFF
    } else {
      if (bad_offset) *bad_offset = i;
      return false;
    }
    if (n - i < len) {
      if (bad_offset) *bad_offset = i;
      return false;
    }
    for (size_t k = 1; k < len; ++k) {
      const unsigned b = s[i + k];
      const unsigned b_lo = k == 1 ? lo : 0x80, b_hi = k == 1 ? hi : 0xBF;
      if (b < b_lo || b > b_hi) {
        if (bad_offset) *bad_offset = i + k;
        return false;
      }
    }
    i += len;
  }
  return true;
}

bool is_ackable(MessageType type) {
  switch (type) {
    case MessageType::scan_header:
    case MessageType::dark:
    case MessageType::flat:
    case MessageType::projection:
    case MessageType::end_of_scan:
      return true;
    case MessageType::ack:
    case MessageType::error:
      return false;
  }
  return false;
}

}  // namespace dxct::acquisition::protocol::wire
