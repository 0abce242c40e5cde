// Messages of the dxct live-scan wire protocol (docs/protocol.md) and their
// encoding.
//
// A scanner (or `dxct replay`, or the virtual scanner) sends SCAN_HEADER,
// DARK and FLAT frames, PROJECTION frames and END_OF_SCAN; the server answers
// with an ACK per stored message and, on a refused one, an ERROR before it
// closes the connection. Every message is a 28-byte little-endian header
// (magic "DXCT", version, type, flags, payload length, payload CRC-32, header
// CRC-32) followed by its payload; wire.h has the byte layout.
//
// encode() validates the message first and throws std::invalid_argument,
// naming the bad field and the fix, for anything a Decoder would refuse
// regardless of its limits (zero rows, a pixel buffer of the wrong size, a
// NaN angle, a projection without geometry, text that is not UTF-8...).
// Whatever encode() returns, a Decoder with default limits decodes back to
// an equal message when it is within those limits (frames up to 8192 x 8192
// and 256 MiB of pixels, JSON up to 1 MiB, ERROR reasons up to 64 KiB).
//
// Tests: tests/acquisition/test_protocol.cpp.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace dxct::acquisition::protocol {

// The type field of the message header.
enum class MessageType : uint16_t {
  scan_header = 0x0001,  // client -> server
  dark = 0x0002,
  flat = 0x0003,
  projection = 0x0004,
  end_of_scan = 0x0005,
  ack = 0x0081,  // server -> client
  error = 0x0082,
};
// "SCAN_HEADER", "DARK", ..., as in docs/protocol.md; "type 0x0042" for a
// number that is not a MessageType.
std::string to_string(MessageType type);
// True for the seven values above.
bool is_known_message_type(uint16_t value);

enum class FrameKind : uint8_t { dark, flat, projection };
MessageType message_type(FrameKind kind);
// "dark", "flat", "projection".
const char* to_string(FrameKind kind);

// Pixel data type of a frame; pixels are little-endian on the wire.
enum class PixelType : uint8_t { uint16 = 1, float32 = 2 };
const char* to_string(PixelType dtype);   // "uint16", "float32"
size_t bytes_per_pixel(PixelType dtype);  // 2, 4

// The scan.json content (docs/scan_format.md): one UTF-8 JSON object with
// geometry, volume, materials and data. The codec checks that it is one
// complete JSON object; the server validates it as a scan header.
struct ScanHeaderMessage {
  std::string json;
};

// A dark, flat or projection frame: rows x cols pixels, row-major (row 0
// first, columns fastest), little-endian, `pixels` holding exactly
// rows * cols * bytes_per_pixel(dtype) bytes. Projections carry exactly one
// of angle_rad (a circular scan: the scan header's geometry at this angle)
// and geometry_vector ([ray_or_src(3), det(3), u(3), v(3)] in mm, the row
// layout of docs/scan_format.md); dark and flat frames carry neither.
// `index` numbers frames of one kind within a scan (projection index k is
// the k-th projection of the scan, whatever order frames arrive in).
struct FrameMessage {
  FrameKind kind = FrameKind::projection;
  uint32_t index = 0;
  std::optional<double> angle_rad;
  std::optional<std::array<double, 12>> geometry_vector;
  uint32_t rows = 0;
  uint32_t cols = 0;
  PixelType dtype = PixelType::uint16;
  std::vector<uint8_t> pixels;
};

// The client has sent every frame of the scan: the counts of distinct
// projection, dark and flat frames (indices 0..count-1 of each kind), so the
// server can tell whether any is still missing.
struct EndOfScanMessage {
  uint32_t projection_count = 0;
  uint32_t dark_count = 0;
  uint32_t flat_count = 0;
};

// Server -> client: the message of type `acked` (scan_header, dark, flat,
// projection or end_of_scan) with this frame index is stored. index is 0 for
// scan_header and end_of_scan.
struct AckMessage {
  MessageType acked = MessageType::projection;
  uint32_t index = 0;
};
AckMessage ack_for(const FrameMessage& frame);

// Server -> client: why the connection is being closed; non-empty UTF-8.
// retry (the header's retry flag): the refusal is transient (an idle
// connection closed, the server busy or not yet able to keep a frame); the
// client reconnects after a pause and resends what is not acknowledged.
// Without it the scan is refused and resending the same will not help.
struct ErrorMessage {
  std::string reason;
  bool retry = false;
};

using Message = std::variant<ScanHeaderMessage, FrameMessage, EndOfScanMessage,
                             AckMessage, ErrorMessage>;

MessageType message_type(const Message& message);
// "PROJECTION 17 (512 x 512 uint16, angle 0.785 rad)", for logs.
std::string describe(const Message& message);

// Field-wise equality (pixels byte-wise, doubles by value).
bool operator==(const ScanHeaderMessage& a, const ScanHeaderMessage& b);
bool operator==(const FrameMessage& a, const FrameMessage& b);
bool operator==(const EndOfScanMessage& a, const EndOfScanMessage& b);
bool operator==(const AckMessage& a, const AckMessage& b);
bool operator==(const ErrorMessage& a, const ErrorMessage& b);
bool operator!=(const ScanHeaderMessage& a, const ScanHeaderMessage& b);
bool operator!=(const FrameMessage& a, const FrameMessage& b);
bool operator!=(const EndOfScanMessage& a, const EndOfScanMessage& b);
bool operator!=(const AckMessage& a, const AckMessage& b);
bool operator!=(const ErrorMessage& a, const ErrorMessage& b);

// The complete message (header + payload), ready to write to a socket.
// Throws std::invalid_argument for an invalid message (see above).
std::vector<uint8_t> encode(const Message& message);
std::vector<uint8_t> encode(const ScanHeaderMessage& message);
std::vector<uint8_t> encode(const FrameMessage& message);
std::vector<uint8_t> encode(const EndOfScanMessage& message);
std::vector<uint8_t> encode(const AckMessage& message);
std::vector<uint8_t> encode(const ErrorMessage& message);

}  // namespace dxct::acquisition::protocol
