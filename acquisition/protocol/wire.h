// The byte layout of the dxct wire protocol (docs/protocol.md) and the checks
// that the encoder (messages.cpp) and the decoder (decoder.cpp) share.
// Internal to the codec: the rest of dxct uses messages.h and decoder.h.
// Tests: tests/acquisition/test_protocol.cpp (layout, CRC, examples).
//
// Message header, 28 bytes, little-endian:
//   0  magic          4 bytes "DXCT" (44 58 43 54)
//   4  version        u16, 1
//   6  type           u16, MessageType
//   8  flags          u32, 0 (ERROR: kErrorRetryFlag, below)
//  12  payload_length u64, bytes after the header
//  20  payload_crc32  u32, CRC-32 (IEEE 802.3, as zlib) of the payload
//  24  header_crc32   u32, CRC-32 of header bytes 0..23
//
// Frame payload (DARK, FLAT, PROJECTION):
//   0  index          u32
//   4  rows           u32, >= 1
//   8  cols           u32, >= 1
//  12  dtype          u8, 1 uint16 or 2 float32
//  13  geometry       u8, 0 none (DARK, FLAT), 1 angle or 2 vector (PROJECTION)
//  14  reserved       u16, 0
//  16  angle_rad      f64 (geometry 1) or 12 x f64 vector (geometry 2)
//  16 / 24 / 112      rows * cols pixels, row-major
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>

#include "acquisition/protocol/messages.h"
#include "acquisition/protocol/protocol_error.h"

namespace dxct::acquisition::protocol::wire {

constexpr std::array<uint8_t, 4> kMagic = {0x44, 0x58, 0x43, 0x54};  // DXCT
constexpr uint16_t kVersion = 1;

constexpr size_t kHeaderBytes = 28;
constexpr size_t kVersionOffset = 4;
constexpr size_t kTypeOffset = 6;
constexpr size_t kFlagsOffset = 8;
constexpr size_t kLengthOffset = 12;
constexpr size_t kPayloadCrcOffset = 20;
constexpr size_t kHeaderCrcOffset = 24;

constexpr size_t kFramePrefixBytes = 16;
constexpr size_t kAngleBytes = 8;
constexpr size_t kVectorBytes = 12 * 8;
constexpr size_t kEndOfScanBytes = 12;
constexpr size_t kAckBytes = 8;

enum class GeometryKind : uint8_t { none = 0, angle = 1, vector = 2 };
size_t geometry_bytes(GeometryKind kind);

// CRC-32 (IEEE 802.3 polynomial, reflected, initial and final xor
// 0xFFFFFFFF: zlib's crc32, "123456789" -> 0xCBF43926).
uint32_t crc32(const uint8_t* data, size_t n);

// Little-endian scalars, independent of the host's byte order.
inline void put_u16(uint8_t* p, uint16_t v) {
  const uint8_t b[2] = {static_cast<uint8_t>(v), static_cast<uint8_t>(v >> 8)};
  std::memcpy(p, b, sizeof b);
}
inline void put_u32(uint8_t* p, uint32_t v) {
  uint8_t b[4];
  for (int i = 0; i < 4; ++i) b[i] = static_cast<uint8_t>(v >> (8 * i));
  std::memcpy(p, b, sizeof b);
}
inline void put_u64(uint8_t* p, uint64_t v) {
  uint8_t b[8];
  for (int i = 0; i < 8; ++i) b[i] = static_cast<uint8_t>(v >> (8 * i));
  std::memcpy(p, b, sizeof b);
}
inline void put_f64(uint8_t* p, double v) {
  uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  put_u64(p, bits);
}
inline uint16_t get_u16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (p[1] << 8));
}
inline uint32_t get_u32(const uint8_t* p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline uint64_t get_u64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline double get_f64(const uint8_t* p) {
  const uint64_t bits = get_u64(p);
  double v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

// The header fields as found on the wire, unchecked.
struct Header {
  std::array<uint8_t, 4> magic{};
  uint16_t version = 0;
  uint16_t type = 0;
  uint32_t flags = 0;
  uint64_t payload_length = 0;
  uint32_t payload_crc32 = 0;
  uint32_t header_crc32 = 0;
};
Header read_header(const uint8_t* bytes);  // kHeaderBytes bytes
// ERROR's one flag (the only flag version 1 defines): the refusal is
// transient; reconnect after a pause and resend what is not acknowledged.
constexpr uint32_t kErrorRetryFlag = 0x1;
// Writes a version-1 header with both CRCs into out[0..27].
void write_header(uint8_t* out, MessageType type, const uint8_t* payload,
                  uint64_t payload_length, uint32_t flags = 0);

// The fixed part of a frame payload, unchecked.
struct FramePrefix {
  uint32_t index = 0;
  uint32_t rows = 0;
  uint32_t cols = 0;
  uint8_t dtype = 0;
  uint8_t geometry = 0;
  uint16_t reserved = 0;
};
FramePrefix read_frame_prefix(const uint8_t* bytes);  // kFramePrefixBytes

// The limits a frame is checked against; the encoder checks with none.
struct FrameLimits {
  uint64_t max_rows = UINT32_MAX;
  uint64_t max_cols = UINT32_MAX;
  uint64_t max_frame_bytes = UINT64_MAX;  // rows * cols * bytes per pixel
};

struct Problem {
  ProtocolErrorCode code;
  std::string reason;
};

// "PROJECTION 17", "DARK 0".
std::string frame_name(FrameKind kind, uint32_t index);

// Checks a frame's fixed part against its kind, the limits and the payload
// length: dtype, geometry kind, reserved bytes, rows and cols, and that the
// payload is exactly prefix + geometry + rows * cols * bytes per pixel.
std::optional<Problem> check_frame_prefix(FrameKind kind,
                                          const FramePrefix& prefix,
                                          uint64_t payload_length,
                                          const FrameLimits& limits);
// Checks that every geometry number of a projection is finite.
std::optional<Problem> check_geometry_values(const FrameMessage& frame);

// Checks that text is one complete JSON object (UTF-8, nothing after it).
std::optional<Problem> check_scan_header_json(const std::string& json);
// Checks that an ERROR reason is non-empty UTF-8.
std::optional<Problem> check_error_reason(const std::string& reason);

// Strict UTF-8 (no overlong forms, surrogates or code points > U+10FFFF).
// On failure *bad_offset (when given) is the offset of the first bad byte.
bool is_valid_utf8(const char* text, size_t n, size_t* bad_offset = nullptr);

// True for SCAN_HEADER, DARK, FLAT, PROJECTION and END_OF_SCAN: the types an
// ACK may name.
bool is_ackable(MessageType type);

}  // namespace dxct::acquisition::protocol::wire
