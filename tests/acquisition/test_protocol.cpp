// Tests for acquisition/protocol/{messages,decoder,wire,protocol_error}.cpp:
// the wire protocol of docs/protocol.md.
#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <new>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "acquisition/protocol/decoder.h"
#include "acquisition/protocol/messages.h"
#include "acquisition/protocol/protocol_error.h"
#include "acquisition/protocol/wire.h"

// Tracks the largest single allocation while g_track_allocations is set, so
// a test can show that a claimed length is refused before it is allocated.
namespace {
std::atomic<bool> g_track_allocations{false};
std::atomic<size_t> g_largest_allocation{0};
}  // namespace

// GCC 12 flags free() on memory from this operator new as mismatched; the
// pair is malloc/free on both sides, so the warning does not apply.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
void* operator new(std::size_t n) {
  if (g_track_allocations.load(std::memory_order_relaxed)) {
    size_t seen = g_largest_allocation.load(std::memory_order_relaxed);
    while (n > seen && !g_largest_allocation.compare_exchange_weak(seen, n)) {
    }
  }
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace dxct::acquisition::protocol {
namespace {

using Bytes = std::vector<uint8_t>;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

const char* kScanJson = R"({
  "geometry": {
    "type": "fan2d",
    "detector": {"cols": 16, "spacing_mm": 0.2},
    "angles_rad": [0.0, 0.7853981633974483],
    "source_origin_mm": 300.0,
    "origin_detector_mm": 200.0
  },
  "volume": {"shape": [8, 8], "voxel_mm": 0.25},
  "materials": [{"name": "air", "mu_per_mm": 0.0},
                {"name": "aluminium", "mu_per_mm": 0.0612}],
  "data": {"kind": "intensity", "projections": "projections.tif",
           "flat": "flat.tif", "dark": "dark.tif"}
})";

Bytes pattern_pixels(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  Bytes b(n);
  for (auto& x : b) x = static_cast<uint8_t>(rng());
  return b;
}

FrameMessage make_frame(FrameKind kind, uint32_t index, uint32_t rows,
                        uint32_t cols, PixelType dtype) {
  FrameMessage f;
  f.kind = kind;
  f.index = index;
  f.rows = rows;
  f.cols = cols;
  f.dtype = dtype;
  f.pixels = pattern_pixels(size_t{rows} * cols * bytes_per_pixel(dtype),
                            index * 7 + rows);
  return f;
}

FrameMessage angle_projection(uint32_t index, double angle_rad,
                              uint32_t rows = 3, uint32_t cols = 5) {
  FrameMessage f =
      make_frame(FrameKind::projection, index, rows, cols, PixelType::uint16);
  f.angle_rad = angle_rad;
  return f;
}

FrameMessage vector_projection(uint32_t index) {
  FrameMessage f =
      make_frame(FrameKind::projection, index, 4, 6, PixelType::float32);
  f.geometry_vector =
      std::array<double, 12>{0, -400, 0, 0, 200, 0, 0.4, 0, 0, 0, 0, 0.4};
  return f;
}

// One message of every type and variant.
std::vector<Message> every_message() {
  std::vector<Message> m;
  m.push_back(ScanHeaderMessage{kScanJson});
  m.push_back(make_frame(FrameKind::dark, 0, 3, 5, PixelType::uint16));
  m.push_back(make_frame(FrameKind::dark, 1, 2, 2, PixelType::float32));
  m.push_back(make_frame(FrameKind::flat, 0, 3, 5, PixelType::uint16));
  m.push_back(angle_projection(0, 0.0));
  m.push_back(angle_projection(1, -0.0));
  m.push_back(angle_projection(2, 0.7853981633974483));
  m.push_back(angle_projection(70000, -12.5, 1, 1));
  m.push_back(vector_projection(3));
  m.push_back(EndOfScanMessage{360, 10, 20});
  m.push_back(AckMessage{MessageType::scan_header, 0});
  m.push_back(AckMessage{MessageType::dark, 1});
  m.push_back(AckMessage{MessageType::flat, 0});
  m.push_back(AckMessage{MessageType::projection, 4294967295u});
  m.push_back(AckMessage{MessageType::end_of_scan, 0});
  m.push_back(ErrorMessage{"frame too large: bin the detector (größe > 8192)"});
  m.push_back(ErrorMessage{"server busy: retry later", true});
  return m;
}

bool same_message(const Message& a, const Message& b) {
  if (a.index() != b.index()) return false;
  return std::visit(
      [&](const auto& x) {
        using T = std::decay_t<decltype(x)>;
        return x == std::get<T>(b);
      },
      a);
}

Bytes concat(const std::vector<Message>& messages) {
  Bytes all;
  for (const auto& m : messages) {
    const Bytes e = encode(m);
    all.insert(all.end(), e.begin(), e.end());
  }
  return all;
}

// Feeds bytes in chunks of the given sizes (cycled), calling next() after
// every chunk; returns every message decoded.
std::vector<Message> decode_chunked(const Bytes& bytes,
                                    const std::vector<size_t>& chunks,
                                    Decoder& decoder) {
  std::vector<Message> out;
  size_t pos = 0, k = 0;
  while (pos < bytes.size()) {
    const size_t n = std::min(chunks[k++ % chunks.size()], bytes.size() - pos);
    decoder.feed(bytes.data() + pos, n);
    pos += n;
    while (auto m = decoder.next()) out.push_back(std::move(*m));
  }
  return out;
}

// A message with the given header fields and correct CRCs (unless told).
Bytes raw_message(uint16_t type, const Bytes& payload, uint16_t version = 1,
                  uint32_t flags = 0,
                  std::optional<uint64_t> claimed_length = std::nullopt) {
  Bytes b(wire::kHeaderBytes);
  std::memcpy(b.data(), wire::kMagic.data(), 4);
  wire::put_u16(b.data() + 4, version);
  wire::put_u16(b.data() + 6, type);
  wire::put_u32(b.data() + 8, flags);
  wire::put_u64(b.data() + 12, claimed_length.value_or(payload.size()));
  wire::put_u32(b.data() + 20, wire::crc32(payload.data(), payload.size()));
  wire::put_u32(b.data() + 24, wire::crc32(b.data(), 24));
  b.insert(b.end(), payload.begin(), payload.end());
  return b;
}

Bytes text_bytes(const std::string& s) { return Bytes(s.begin(), s.end()); }

// A frame payload with free fields: geometry numbers and pixel bytes given.
Bytes raw_frame_payload(uint32_t index, uint32_t rows, uint32_t cols,
                        uint8_t dtype, uint8_t geometry,
                        const std::vector<double>& numbers, size_t pixel_bytes,
                        uint16_t reserved = 0) {
  Bytes p(wire::kFramePrefixBytes + 8 * numbers.size() + pixel_bytes, 0x5a);
  wire::put_u32(p.data(), index);
  wire::put_u32(p.data() + 4, rows);
  wire::put_u32(p.data() + 8, cols);
  p[12] = dtype;
  p[13] = geometry;
  wire::put_u16(p.data() + 14, reserved);
  for (size_t i = 0; i < numbers.size(); ++i) {
    wire::put_f64(p.data() + 16 + 8 * i, numbers[i]);
  }
  return p;
}

const uint16_t kProjection = static_cast<uint16_t>(MessageType::projection);
const uint16_t kDark = static_cast<uint16_t>(MessageType::dark);
const uint16_t kScanHeader = static_cast<uint16_t>(MessageType::scan_header);

// Feeds bytes and expects next() to refuse them with this code and every
// one of these words in the reason.
void expect_refused(const Bytes& bytes, ProtocolErrorCode code,
                    const std::vector<std::string>& words,
                    const DecoderLimits& limits = DecoderLimits{}) {
  Decoder decoder(limits);
  decoder.feed(bytes);
  try {
    while (decoder.next()) {
    }
    ADD_FAILURE() << "accepted; expected " << to_string(code);
  } catch (const ProtocolError& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    for (const auto& w : words) {
      EXPECT_NE(std::string(e.what()).find(w), std::string::npos)
          << "'" << w << "' not in: " << e.what();
    }
  }
}

void expect_encode_refused(const Message& m, const std::string& words) {
  try {
    encode(m);
    ADD_FAILURE() << "encoded; expected a refusal naming '" << words << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
  }
}

// --- layout ----------------------------------------------------------------

TEST(ProtocolWire, Crc32IsTheIeeeCrc) {
  const std::string check = "123456789";
  EXPECT_EQ(wire::crc32(reinterpret_cast<const uint8_t*>(check.data()), 9),
            0xCBF43926u);
  EXPECT_EQ(wire::crc32(nullptr, 0), 0u);
}

// The bit-by-bit definition (reflected, polynomial 0xEDB88320) against the
// library's kernels, which differ by length and alignment.
TEST(ProtocolWire, Crc32MatchesTheBitwiseDefinitionAtEveryLengthAndAlignment) {
  const auto reference = [](const uint8_t* data, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
      crc ^= data[i];
      for (int b = 0; b < 8; ++b) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
  };
  std::vector<uint8_t> bytes((1u << 20) + 64);
  uint32_t state = 12345;
  for (auto& b : bytes) {
    state = state * 1664525u + 1013904223u;
    b = static_cast<uint8_t>(state >> 24);
  }
  for (size_t offset = 0; offset < 16; ++offset) {
    for (size_t n = 0; n <= 1100; ++n) {
      ASSERT_EQ(wire::crc32(bytes.data() + offset, n), reference(bytes.data() + offset, n))
          << "offset " << offset << ", " << n << " bytes";
    }
  }
  EXPECT_EQ(wire::crc32(bytes.data() + 3, 1u << 20), reference(bytes.data() + 3, 1u << 20));
}

TEST(ProtocolWire, HeaderLayoutIsAsDocumented) {
  const Bytes b = encode(EndOfScanMessage{0x01020304, 5, 6});
  ASSERT_EQ(b.size(), 28u + 12u);
  EXPECT_EQ(std::string(b.begin(), b.begin() + 4), "DXCT");
  EXPECT_EQ(b[4], 1);  // version, little-endian u16
  EXPECT_EQ(b[5], 0);
  EXPECT_EQ(b[6], 0x05);  // END_OF_SCAN
  EXPECT_EQ(b[7], 0x00);
  for (int i = 8; i < 12; ++i) EXPECT_EQ(b[i], 0) << i;  // flags
  EXPECT_EQ(b[12], 12);                                  // payload length
  for (int i = 13; i < 20; ++i) EXPECT_EQ(b[i], 0) << i;
  EXPECT_EQ(wire::get_u32(b.data() + 20), wire::crc32(b.data() + 28, 12));
  EXPECT_EQ(wire::get_u32(b.data() + 24), wire::crc32(b.data(), 24));
  const Bytes payload(b.begin() + 28, b.end());
  EXPECT_EQ(payload, (Bytes{4, 3, 2, 1, 5, 0, 0, 0, 6, 0, 0, 0}));
}

TEST(ProtocolWire, FrameLayoutIsAsDocumented) {
  FrameMessage f = angle_projection(7, 1.5, 2, 3);
  const Bytes b = encode(f);
  ASSERT_EQ(b.size(), 28u + 16u + 8u + 2u * 3u * 2u);
  const uint8_t* p = b.data() + 28;
  EXPECT_EQ(wire::get_u32(p), 7u);
  EXPECT_EQ(wire::get_u32(p + 4), 2u);
  EXPECT_EQ(wire::get_u32(p + 8), 3u);
  EXPECT_EQ(p[12], 1);  // uint16
  EXPECT_EQ(p[13], 1);  // angle
  EXPECT_EQ(wire::get_u16(p + 14), 0);
  EXPECT_EQ(wire::get_f64(p + 16), 1.5);
  EXPECT_EQ(Bytes(p + 24, p + 36), f.pixels);

  const Bytes v = encode(vector_projection(1));
  EXPECT_EQ(v.size(), 28u + 16u + 96u + 4u * 6u * 4u);
  EXPECT_EQ(v[28 + 12], 2);  // float32
  EXPECT_EQ(v[28 + 13], 2);  // vector
  EXPECT_EQ(wire::get_f64(v.data() + 28 + 16 + 8), -400.0);

  const Bytes d =
      encode(make_frame(FrameKind::dark, 0, 1, 1, PixelType::uint16));
  EXPECT_EQ(d.size(), 28u + 16u + 2u);
  EXPECT_EQ(d[28 + 13], 0);  // no geometry
}

// The example messages of docs/protocol.md, byte for byte: they pin the
// format (and the CRC) against accidental change.
const Bytes kAckExample = {
    0x44, 0x58, 0x43, 0x54, 0x01, 0x00, 0x81, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x69, 0xe1, 0xcd, 0x09,
    0xd0, 0xa9, 0x04, 0x7d, 0x04, 0x00, 0x00, 0x00, 0x11, 0x00, 0x00, 0x00};
const Bytes kProjectionExample = {
    0x44, 0x58, 0x43, 0x54, 0x01, 0x00, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x1c, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x96, 0x10, 0x96, 0xfb,
    0x8c, 0xf0, 0x74, 0x58, 0x02, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00,
    0x02, 0x00, 0x00, 0x00, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0xf8, 0x3f, 0xe8, 0x03, 0x10, 0x27};

FrameMessage projection_example() {
  FrameMessage f;
  f.kind = FrameKind::projection;
  f.index = 2;
  f.rows = 1;
  f.cols = 2;
  f.dtype = PixelType::uint16;
  f.angle_rad = 1.5;
  f.pixels = {0xe8, 0x03, 0x10, 0x27};  // 1000, 10000
  return f;
}

TEST(ProtocolWire, ExampleMessagesEncodeAndDecode) {
  EXPECT_EQ(encode(AckMessage{MessageType::projection, 17}), kAckExample);
  EXPECT_EQ(encode(projection_example()), kProjectionExample);
  Decoder decoder;
  decoder.feed(kProjectionExample);
  const auto m = decoder.next();
  ASSERT_TRUE(m);
  EXPECT_TRUE(same_message(*m, projection_example()));
}

TEST(ProtocolWire, DocumentedExamplesMatch) {
  const char* root = std::getenv("DXCT_SOURCE_DIR");
  if (!root) GTEST_SKIP() << "DXCT_SOURCE_DIR is not set";
  std::ifstream in(std::string(root) + "/docs/protocol.md");
  ASSERT_TRUE(in) << root << "/docs/protocol.md";
  std::vector<Bytes> blocks;
  std::string line;
  bool inside = false;
  while (std::getline(in, line)) {
    if (line.rfind("```hex", 0) == 0) {
      inside = true;
      blocks.emplace_back();
    } else if (inside && line.rfind("```", 0) == 0) {
      inside = false;
    } else if (inside) {
      std::istringstream hex(line);
      unsigned v;
      while (hex >> std::hex >> v)
        blocks.back().push_back(static_cast<uint8_t>(v));
    }
  }
  ASSERT_EQ(blocks.size(), 2u);
  EXPECT_EQ(blocks[0], kAckExample);
  EXPECT_EQ(blocks[1], kProjectionExample);
}

// --- round trips -----------------------------------------------------------

TEST(ProtocolRoundTrip, EveryMessageType) {
  for (const auto& m : every_message()) {
    Decoder decoder;
    decoder.feed(encode(m));
    auto decoded = decoder.next();
    ASSERT_TRUE(decoded.has_value()) << describe(m);
    EXPECT_TRUE(same_message(*decoded, m)) << describe(m);
    EXPECT_EQ(message_type(*decoded), message_type(m));
    EXPECT_FALSE(decoder.next().has_value());
    EXPECT_FALSE(decoder.has_partial());
    EXPECT_EQ(decoder.buffered_bytes(), 0u);
  }
}

TEST(ProtocolRoundTrip, EncodeOfVariantEqualsEncodeOfStruct) {
  const FrameMessage f = vector_projection(9);
  EXPECT_EQ(encode(Message{f}), encode(f));
  const ErrorMessage e{"x"};
  EXPECT_EQ(encode(Message{e}), encode(e));
}

TEST(ProtocolRoundTrip, NegativeZeroAngleKeepsItsSign) {
  Decoder decoder;
  decoder.feed(encode(angle_projection(0, -0.0)));
  const auto m = decoder.next();
  ASSERT_TRUE(m);
  EXPECT_TRUE(std::signbit(*std::get<FrameMessage>(*m).angle_rad));
}

TEST(ProtocolRoundTrip, LargeFrameInSocketSizedChunks) {
  FrameMessage f =
      make_frame(FrameKind::projection, 5, 1024, 2048, PixelType::float32);
  f.angle_rad = 3.0;
  Decoder decoder;
  const auto out = decode_chunked(encode(f), {65536}, decoder);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(same_message(out[0], f));
  EXPECT_FALSE(decoder.has_partial());
}

TEST(ProtocolRoundTrip, ByteByByteGivesTheSameMessages) {
  const auto messages = every_message();
  const Bytes all = concat(messages);
  Decoder whole;
  const auto at_once = decode_chunked(all, {all.size()}, whole);
  Decoder single;
  const auto byte_by_byte = decode_chunked(all, {1}, single);
  Decoder odd;
  const auto odd_chunks = decode_chunked(all, {3, 1, 17, 29, 2, 64}, odd);
  ASSERT_EQ(at_once.size(), messages.size());
  ASSERT_EQ(byte_by_byte.size(), messages.size());
  ASSERT_EQ(odd_chunks.size(), messages.size());
  for (size_t i = 0; i < messages.size(); ++i) {
    EXPECT_TRUE(same_message(at_once[i], messages[i])) << i;
    EXPECT_TRUE(same_message(byte_by_byte[i], messages[i])) << i;
    EXPECT_TRUE(same_message(odd_chunks[i], messages[i])) << i;
  }
  EXPECT_FALSE(single.has_partial());
}

TEST(ProtocolRoundTrip, DuplicateFramesDecodeIdentically) {
  const FrameMessage f = angle_projection(12, 0.25);
  Bytes twice = encode(f);
  const Bytes again = encode(f);
  EXPECT_EQ(twice, again);  // encoding is deterministic
  twice.insert(twice.end(), again.begin(), again.end());
  Decoder decoder;
  decoder.feed(twice);
  const auto a = decoder.next();
  const auto b = decoder.next();
  ASSERT_TRUE(a && b);
  EXPECT_TRUE(same_message(*a, f));
  EXPECT_TRUE(same_message(*b, f));
  EXPECT_EQ(ack_for(std::get<FrameMessage>(*a)),
            (AckMessage{MessageType::projection, 12}));
}

// --- partial messages ------------------------------------------------------

TEST(ProtocolPartial, EveryPrefixIsPartial) {
  for (const auto& m : every_message()) {
    const Bytes b = encode(m);
    for (size_t n = 1; n < b.size(); ++n) {
      Decoder decoder;
      decoder.feed(b.data(), n);
      ASSERT_FALSE(decoder.next().has_value()) << describe(m) << " " << n;
      ASSERT_TRUE(decoder.has_partial()) << describe(m) << " " << n;
      ASSERT_EQ(decoder.buffered_bytes(), n);
    }
  }
  Decoder empty;
  EXPECT_FALSE(empty.has_partial());
  EXPECT_FALSE(empty.next().has_value());
}

TEST(ProtocolPartial, DisconnectMidFrameDropsOnlyThatFrame) {
  const Bytes a = encode(angle_projection(0, 0.0));
  const Bytes b = encode(angle_projection(1, 0.1));
  const Bytes c = encode(angle_projection(2, 0.2));
  Bytes stream = a;
  stream.insert(stream.end(), b.begin(), b.end());
  stream.insert(stream.end(), c.begin(), c.begin() + c.size() / 2);
  Decoder decoder;
  decoder.feed(stream);
  std::vector<Message> got;
  while (auto m = decoder.next()) got.push_back(*m);
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(std::get<FrameMessage>(got[1]).index, 1u);
  EXPECT_TRUE(decoder.has_partial());
  EXPECT_EQ(decoder.buffered_bytes(), c.size() / 2);
  // A complete message followed by nothing is not partial, even unread.
  Decoder whole;
  whole.feed(a);
  EXPECT_FALSE(whole.has_partial());
}

// --- malformed input -------------------------------------------------------

TEST(ProtocolMalformed, BadMagicFromTheFirstByte) {
  expect_refused(text_bytes("GET / HTTP/1.1\r\n\r\n"),
                 ProtocolErrorCode::bad_magic,
                 {"bad magic", "GET ", "DXCT", "docs/protocol.md"});
  Decoder decoder;
  decoder.feed(text_bytes("X"));
  EXPECT_THROW(decoder.next(), ProtocolError);
  Decoder good_prefix;
  good_prefix.feed(text_bytes("DXC"));
  EXPECT_FALSE(good_prefix.next().has_value());
}

TEST(ProtocolMalformed, UnsupportedVersion) {
  expect_refused(raw_message(kScanHeader, text_bytes("{}"), 2),
                 ProtocolErrorCode::unsupported_version,
                 {"unsupported protocol version 2", "version 1"});
}

TEST(ProtocolMalformed, HeaderCrcMismatch) {
  Bytes b = encode(EndOfScanMessage{1, 1, 1});
  b[24] ^= 0x01;
  expect_refused(b, ProtocolErrorCode::header_crc_mismatch,
                 {"header CRC-32 mismatch", "corrupted"});
}

TEST(ProtocolMalformed, UnknownType) {
  expect_refused(raw_message(0x0042, {}), ProtocolErrorCode::unknown_type,
                 {"unknown message type 0x0042", "PROJECTION (0x0004)"});
}

TEST(ProtocolMalformed, UnknownFlags) {
  expect_refused(raw_message(kScanHeader, text_bytes("{}"), 1, 4),
                 ProtocolErrorCode::unknown_flags,
                 {"unknown flags 0x00000004", "send 0"});
}

// ERROR's retry flag is bit 0 of the header's flags; no other message
// type has a flag, and ERROR no other bit.
TEST(ProtocolMalformed, OnlyErrorCarriesOnlyTheRetryFlag) {
  const Bytes retry = encode(ErrorMessage{"idle", true});
  EXPECT_EQ(wire::get_u32(retry.data() + 8), 1u);
  EXPECT_EQ(wire::get_u32(encode(ErrorMessage{"idle"}).data() + 8), 0u);
  Decoder decoder;
  decoder.feed(raw_message(static_cast<uint16_t>(MessageType::error), text_bytes("busy"), 1, 1));
  const auto m = decoder.next();
  ASSERT_TRUE(m.has_value());
  EXPECT_TRUE(std::get<ErrorMessage>(*m).retry);
  expect_refused(raw_message(kScanHeader, text_bytes("{}"), 1, 1), ProtocolErrorCode::unknown_flags,
                 {"unknown flags 0x00000001", "defines none for it"});
  expect_refused(raw_message(static_cast<uint16_t>(MessageType::error), text_bytes("x"), 1, 3),
                 ProtocolErrorCode::unknown_flags, {"unknown flags 0x00000003", "only 0x00000001 (retry)"});
}

TEST(ProtocolMalformed, OversizedLengthsRefusedFromTheHeaderAlone) {
  const uint64_t huge = uint64_t{1} << 60;
  for (uint16_t type : {kScanHeader, kDark, kProjection,
                        static_cast<uint16_t>(MessageType::error)}) {
    const Bytes header = raw_message(type, {}, 1, 0, huge);
    ASSERT_EQ(header.size(), wire::kHeaderBytes);
    Decoder decoder;
    g_largest_allocation = 0;
    g_track_allocations = true;
    decoder.feed(header);
    try {
      decoder.next();
      g_track_allocations = false;
      ADD_FAILURE() << "a claimed 2^60-byte payload was accepted";
    } catch (const ProtocolError& e) {
      g_track_allocations = false;
      EXPECT_EQ(e.code(), ProtocolErrorCode::payload_too_large);
      EXPECT_NE(std::string(e.what()).find("1152921504606846976 bytes is over "
                                           "the limit"),
                std::string::npos)
          << e.what();
    }
    EXPECT_LT(g_largest_allocation.load(), size_t{4096});
  }
  // Fixed-size messages must have their exact size.
  expect_refused(
      raw_message(static_cast<uint16_t>(MessageType::ack), {}, 1, 0, huge),
      ProtocolErrorCode::payload_size_mismatch,
      {"ACK payload must be 8 bytes"});
  expect_refused(
      raw_message(static_cast<uint16_t>(MessageType::end_of_scan), Bytes(13)),
      ProtocolErrorCode::payload_size_mismatch,
      {"END_OF_SCAN payload must be 12 bytes", "13"});
}

TEST(ProtocolMalformed, MemoryFollowsBytesReceivedNotBytesClaimed) {
  // A projection of 8192 x 8192 float32 is within the default limits, but
  // only its first bytes arrive: the decoder holds those, not 256 MiB.
  const Bytes full_payload_prefix =
      raw_frame_payload(0, 8192, 8192, 2, 1, {0.5}, 4096);
  const uint64_t claimed =
      wire::kFramePrefixBytes + 8 + uint64_t{8192} * 8192 * 4;
  Bytes b = raw_message(kProjection, full_payload_prefix, 1, 0, claimed);
  Decoder decoder;
  g_largest_allocation = 0;
  g_track_allocations = true;
  decoder.feed(b);
  const bool got = decoder.next().has_value();
  g_track_allocations = false;
  EXPECT_FALSE(got);
  EXPECT_TRUE(decoder.has_partial());
  EXPECT_LT(g_largest_allocation.load(), size_t{1} << 20);
}

TEST(ProtocolMalformed, ConfigurableLimits) {
  DecoderLimits small;
  small.max_scan_header_bytes = 64;
  small.max_rows = 4;
  small.max_cols = 8;
  small.max_frame_bytes = 40;
  expect_refused(encode(ScanHeaderMessage{kScanJson}),
                 ProtocolErrorCode::payload_too_large,
                 {"SCAN_HEADER payload of", "over the limit of 64 bytes"},
                 small);
  expect_refused(encode(angle_projection(3, 0.0, 5, 2)),
                 ProtocolErrorCode::payload_too_large,
                 {"PROJECTION 3 is 5 rows x 2 cols", "4 x 8"}, small);
  expect_refused(encode(angle_projection(3, 0.0, 3, 8)),  // 48 bytes > 40
                 ProtocolErrorCode::payload_too_large,
                 {"PROJECTION 3 of 3 x 8 uint16", "40 pixel bytes"}, small);
  // At the limit is fine.
  Decoder decoder(small);
  decoder.feed(encode(angle_projection(3, 0.0, 4, 5)));  // 40 bytes
  EXPECT_TRUE(decoder.next().has_value());

  DecoderLimits zero;
  zero.max_rows = 0;
  EXPECT_THROW(validate(zero), std::invalid_argument);
  try {
    Decoder bad(zero);
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("max_rows is 0"), std::string::npos);
  }
  DecoderLimits defaults;
  EXPECT_EQ(defaults.max_scan_header_bytes, 1u << 20);
  EXPECT_EQ(max_payload_bytes(MessageType::projection, defaults),
            16u + 96u + (256u << 20));
}

TEST(ProtocolMalformed, PayloadCrcMismatch) {
  Bytes b = encode(angle_projection(4, 0.5));
  b.back() ^= 0x80;  // a pixel bit; the header is intact
  expect_refused(b, ProtocolErrorCode::payload_crc_mismatch,
                 {"PROJECTION payload CRC-32 mismatch", "corrupted"});
}

TEST(ProtocolMalformed, PayloadSizeInconsistentWithRowsColsDtype) {
  // 4 x 4 uint16 with an angle takes 16 + 8 + 32 bytes; send 30 pixel bytes.
  expect_refused(
      raw_message(kProjection, raw_frame_payload(8, 4, 4, 1, 1, {0.1}, 30)),
      ProtocolErrorCode::payload_size_mismatch,
      {"PROJECTION 8 payload is 54 bytes", "4 rows x 4 cols of uint16",
       "take 56"});
  // float32 pixels sent with a uint16 length.
  expect_refused(raw_message(kDark, raw_frame_payload(0, 2, 2, 2, 0, {}, 8)),
                 ProtocolErrorCode::payload_size_mismatch,
                 {"DARK 0", "float32"});
  // Shorter than the frame prefix.
  expect_refused(raw_message(kDark, Bytes(4)),
                 ProtocolErrorCode::payload_size_mismatch,
                 {"shorter than the 16-byte frame prefix"});
}

TEST(ProtocolMalformed, InconsistentFrameRefusedBeforeItsPixelsArrive) {
  // The header claims 16 + 8 + 1000 bytes, but 16 x 16 uint16 take 512.
  const Bytes payload = raw_frame_payload(2, 16, 16, 1, 1, {0.0}, 1000);
  const Bytes b = raw_message(kProjection, payload);
  Decoder decoder;
  decoder.feed(b.data(), wire::kHeaderBytes + wire::kFramePrefixBytes - 1);
  EXPECT_FALSE(decoder.next().has_value());
  decoder.feed(b.data() + wire::kHeaderBytes + wire::kFramePrefixBytes - 1, 1);
  try {
    decoder.next();
    ADD_FAILURE();
  } catch (const ProtocolError& e) {
    EXPECT_EQ(e.code(), ProtocolErrorCode::payload_size_mismatch) << e.what();
  }
}

TEST(ProtocolMalformed, NonFiniteGeometry) {
  for (double bad : {kNaN, kInf, -kInf}) {
    expect_refused(
        raw_message(kProjection, raw_frame_payload(6, 1, 1, 1, 1, {bad}, 2)),
        ProtocolErrorCode::invalid_field,
        {"PROJECTION 6 has angle_rad", "finite angle"});
  }
  std::vector<double> v(12, 1.0);
  v[7] = kNaN;
  expect_refused(
      raw_message(kProjection, raw_frame_payload(6, 1, 1, 1, 2, v, 2)),
      ProtocolErrorCode::invalid_field,
      {"geometry vector element 7", "12 finite numbers"});
}

TEST(ProtocolMalformed, ZeroRowsOrCols) {
  expect_refused(
      raw_message(kProjection, raw_frame_payload(1, 0, 16, 1, 1, {0.0}, 0)),
      ProtocolErrorCode::invalid_field, {"rows 0 and cols 16", "at least 1"});
  expect_refused(raw_message(kDark, raw_frame_payload(1, 16, 0, 1, 0, {}, 0)),
                 ProtocolErrorCode::invalid_field, {"cols 0"});
}

TEST(ProtocolMalformed, BadFrameFields) {
  expect_refused(
      raw_message(kProjection, raw_frame_payload(1, 1, 1, 3, 1, {0.0}, 2)),
      ProtocolErrorCode::invalid_field,
      {"unknown dtype 3", "1 (uint16) or 2 (float32)"});
  expect_refused(
      raw_message(kProjection, raw_frame_payload(1, 1, 1, 1, 0, {}, 2)),
      ProtocolErrorCode::invalid_field, {"PROJECTION 1 has no geometry"});
  expect_refused(raw_message(kDark, raw_frame_payload(0, 1, 1, 1, 1, {0.0}, 2)),
                 ProtocolErrorCode::invalid_field,
                 {"DARK 0 carries an angle", "geometry kind 0"});
  expect_refused(
      raw_message(kProjection, raw_frame_payload(1, 1, 1, 1, 9, {}, 2)),
      ProtocolErrorCode::invalid_field, {"unknown geometry kind 9"});
  expect_refused(
      raw_message(kProjection, raw_frame_payload(1, 1, 1, 1, 1, {0.0}, 2, 7)),
      ProtocolErrorCode::invalid_field, {"reserved bytes", "send 0"});
}

TEST(ProtocolMalformed, ScanHeaderJson) {
  expect_refused(
      raw_message(kScanHeader, text_bytes(R"({"geometry": {"type")")),
      ProtocolErrorCode::invalid_json,
      {"SCAN_HEADER is not valid JSON (truncated)", "scan.json"});
  const std::string json(kScanJson);
  expect_refused(
      raw_message(kScanHeader, text_bytes(json.substr(0, json.size() - 1))),
      ProtocolErrorCode::invalid_json, {"truncated"});
  expect_refused(raw_message(kScanHeader, text_bytes("[1, 2]")),
                 ProtocolErrorCode::invalid_json, {"not an object"});
  expect_refused(raw_message(kScanHeader, text_bytes("{} {}")),
                 ProtocolErrorCode::invalid_json, {"not valid JSON"});
  expect_refused(raw_message(kScanHeader, {}), ProtocolErrorCode::invalid_json,
                 {"SCAN_HEADER is empty"});
  expect_refused(raw_message(kScanHeader, text_bytes("{\"a\": \"\xff\"}")),
                 ProtocolErrorCode::invalid_json, {"not valid JSON"});
  // Deep nesting is refused without recursion (no DOM is built).
  expect_refused(raw_message(kScanHeader, Bytes(500000, '[')),
                 ProtocolErrorCode::invalid_json, {"truncated"});
}

TEST(ProtocolMalformed, AckAndErrorPayloads) {
  Bytes ack(8, 0);
  wire::put_u16(ack.data(), static_cast<uint16_t>(MessageType::error));
  expect_refused(raw_message(static_cast<uint16_t>(MessageType::ack), ack),
                 ProtocolErrorCode::invalid_field,
                 {"ACK names ERROR", "SCAN_HEADER, DARK"});
  wire::put_u16(ack.data(), kScanHeader);
  wire::put_u32(ack.data() + 4, 5);
  expect_refused(raw_message(static_cast<uint16_t>(MessageType::ack), ack),
                 ProtocolErrorCode::invalid_field, {"index 5", "must be 0"});
  const uint16_t error = static_cast<uint16_t>(MessageType::error);
  expect_refused(raw_message(error, {}), ProtocolErrorCode::invalid_field,
                 {"empty reason"});
  expect_refused(raw_message(error, Bytes{'o', 'k', 0xC0, 0x80}),
                 ProtocolErrorCode::invalid_utf8, {"not UTF-8", "offset 2"});
  expect_refused(raw_message(error, Bytes{0xED, 0xA0, 0x80}),  // surrogate
                 ProtocolErrorCode::invalid_utf8, {"not UTF-8"});
}

TEST(ProtocolMalformed, ErrorsAreFinal) {
  Bytes b = text_bytes("nope");
  const Bytes good = encode(EndOfScanMessage{});
  Decoder decoder;
  decoder.feed(b);
  EXPECT_THROW(decoder.next(), ProtocolError);
  EXPECT_TRUE(decoder.failed());
  ASSERT_TRUE(decoder.error().has_value());
  EXPECT_EQ(decoder.error()->code(), ProtocolErrorCode::bad_magic);
  decoder.feed(good);  // ignored
  EXPECT_EQ(decoder.buffered_bytes(), 0u);
  EXPECT_FALSE(decoder.has_partial());
  EXPECT_THROW(decoder.next(), ProtocolError);

  std::error_code ec;
  EXPECT_FALSE(decoder.next(ec).has_value());
  EXPECT_EQ(ec, ProtocolErrorCode::bad_magic);
  EXPECT_EQ(ec.category(), protocol_category());
  EXPECT_EQ(ec.message(), "bad_magic");

  Decoder fine;
  fine.feed(good);
  auto m = fine.next(ec);
  EXPECT_FALSE(ec);
  EXPECT_TRUE(m.has_value());
}

// --- the encoder refuses what a decoder would ------------------------------

TEST(ProtocolEncode, RefusesInvalidMessages) {
  FrameMessage f = angle_projection(3, 0.0);
  f.pixels.pop_back();
  expect_encode_refused(f, "pixels holds 29 bytes");
  f = angle_projection(3, kNaN);
  expect_encode_refused(f, "angle_rad nan");
  f = angle_projection(3, 0.0);
  f.angle_rad.reset();
  expect_encode_refused(f, "PROJECTION 3 has no geometry");
  f = vector_projection(3);
  f.angle_rad = 0.0;
  expect_encode_refused(f, "exactly one");
  f = make_frame(FrameKind::flat, 2, 2, 2, PixelType::uint16);
  f.angle_rad = 1.0;
  expect_encode_refused(f, "FLAT 2 carries an angle");
  f = make_frame(FrameKind::dark, 0, 2, 2, PixelType::uint16);
  f.rows = 0;
  f.pixels.clear();
  expect_encode_refused(f, "rows 0");
  expect_encode_refused(ScanHeaderMessage{"{\"geometry\": "}, "truncated");
  expect_encode_refused(ErrorMessage{""}, "empty reason");
  expect_encode_refused(AckMessage{MessageType::ack, 0}, "ACK");
  expect_encode_refused(AckMessage{MessageType::end_of_scan, 3}, "index 0");
}

TEST(ProtocolNames, ToStringAndDescribe) {
  EXPECT_EQ(to_string(MessageType::projection), "PROJECTION");
  EXPECT_EQ(to_string(static_cast<MessageType>(0x42)), "type 0x0042");
  EXPECT_STREQ(to_string(PixelType::float32), "float32");
  EXPECT_EQ(bytes_per_pixel(PixelType::uint16), 2u);
  EXPECT_EQ(describe(Message{angle_projection(17, 0.5, 2, 3)}),
            "PROJECTION 17 (2 x 3 uint16, angle 0.5 rad)");
  EXPECT_EQ(describe(Message{AckMessage{MessageType::dark, 2}}), "ACK DARK 2");
}

// --- robustness ------------------------------------------------------------

// Runs the decoder over bytes in random chunks; returns the messages, and
// whether it stopped on a ProtocolError. Any other exception fails the test.
struct Outcome {
  std::vector<Message> messages;
  bool refused = false;
};
Outcome run(const Bytes& bytes, std::mt19937& rng) {
  Outcome out;
  Decoder decoder;
  size_t pos = 0;
  try {
    while (pos < bytes.size()) {
      const size_t n = std::min<size_t>(1 + rng() % 40, bytes.size() - pos);
      decoder.feed(bytes.data() + pos, n);
      pos += n;
      while (auto m = decoder.next()) out.messages.push_back(std::move(*m));
    }
  } catch (const ProtocolError&) {
    out.refused = true;
  }
  return out;
}

TEST(ProtocolRobustness, RandomBytesNeverDecode) {
  std::mt19937 rng(20240601);
  for (int trial = 0; trial < 4000; ++trial) {
    Bytes b(rng() % 300);
    for (auto& x : b) x = static_cast<uint8_t>(rng());
    // Half the trials start with a valid magic and version, so the header
    // CRC and the later checks are reached.
    if (trial % 2 == 1 && b.size() >= 6) {
      std::memcpy(b.data(), "DXCT\x01\x00", 6);
      if (b.size() >= 8) b[7] = 0;  // a known type more often
    }
    const Outcome o = run(b, rng);
    EXPECT_TRUE(o.messages.empty()) << "trial " << trial;
  }
}

TEST(ProtocolRobustness, RandomPayloadsUnderValidHeadersDecodeCanonically) {
  // Headers with correct CRCs around random payloads reach every payload
  // check. Anything accepted must re-encode to exactly the same bytes.
  std::mt19937 rng(7);
  const uint16_t types[] = {0x0001, 0x0002, 0x0003, 0x0004,
                            0x0005, 0x0081, 0x0082};
  int accepted = 0, refused = 0;
  for (int trial = 0; trial < 6000; ++trial) {
    const uint16_t type = types[rng() % 7];
    Bytes payload;
    if (type >= 0x0002 && type <= 0x0004) {
      // Plausible frames: small rows/cols, any dtype/geometry byte, a
      // length close to what they need.
      const uint32_t rows = rng() % 4, cols = rng() % 4;
      const uint8_t dtype = rng() % 4, geometry = rng() % 4;
      std::vector<double> numbers(geometry == 1 ? 1 : geometry == 2 ? 12 : 0);
      for (auto& v : numbers) {
        v = rng() % 10 == 0 ? kNaN : static_cast<double>(rng() % 1000) / 7.0;
      }
      const size_t pixel_bytes =
          rows * cols * (dtype == 2 ? 4 : 2) + (rng() % 4 == 0 ? rng() % 3 : 0);
      payload = raw_frame_payload(rng(), rows, cols, dtype, geometry, numbers,
                                  pixel_bytes, rng() % 8 == 0 ? 1 : 0);
      for (size_t i = wire::kFramePrefixBytes + 8 * numbers.size();
           i < payload.size(); ++i) {
        payload[i] = static_cast<uint8_t>(rng());
      }
    } else if (type == 0x0001) {
      const char* pieces[] = {"{", "}", "[",    "]", "\"a\"",        ":",
                              ",", "1", "null", " ", "\"\xc3\xa9\"", "\xff"};
      const int n = rng() % 12;
      for (int i = 0; i < n; ++i) {
        const std::string p = pieces[rng() % 12];
        payload.insert(payload.end(), p.begin(), p.end());
      }
    } else {
      payload.resize(rng() % 16);
      for (auto& x : payload)
        x = static_cast<uint8_t>(rng() % 4 ? rng() % 6 : rng());
      if (type == 0x0082 && rng() % 2) {
        for (auto& x : payload) x = 'a' + x % 26;
      }
    }
    const Bytes b = raw_message(type, payload);
    const Outcome o = run(b, rng);
    if (o.refused) {
      EXPECT_TRUE(o.messages.empty());
      ++refused;
    } else if (o.messages.size() == 1) {
      EXPECT_EQ(encode(o.messages[0]), b) << "trial " << trial;
      ++accepted;
    } else {
      ADD_FAILURE() << "a whole message was neither decoded nor refused, "
                    << "trial " << trial;
    }
  }
  EXPECT_GT(accepted, 100);
  EXPECT_GT(refused, 100);
}

TEST(ProtocolRobustness, EverySingleByteCorruptionIsRefused) {
  std::mt19937 rng(99);
  std::vector<Message> messages = every_message();
  FrameMessage big =
      make_frame(FrameKind::projection, 1, 64, 64, PixelType::uint16);
  big.angle_rad = 1.0;
  messages.push_back(big);
  const Bytes trailer = encode(EndOfScanMessage{1, 2, 3});
  size_t cases = 0;
  for (const auto& m : messages) {
    const Bytes good = encode(m);
    for (size_t pos = 0; pos < good.size(); ++pos) {
      Bytes bad = good;
      bad[pos] ^= static_cast<uint8_t>(1 + rng() % 255);
      bad.insert(bad.end(), trailer.begin(), trailer.end());
      const Outcome o = run(bad, rng);
      ASSERT_TRUE(o.refused) << describe(m) << ", byte " << pos;
      ASSERT_TRUE(o.messages.empty()) << describe(m) << ", byte " << pos;
      ++cases;
    }
  }
  EXPECT_GT(cases, 9000u);
}

TEST(ProtocolRobustness, TruncatedStreamsWaitAndNeverMisparse) {
  std::mt19937 rng(5);
  const auto messages = every_message();
  const Bytes all = concat(messages);
  for (int trial = 0; trial < 500; ++trial) {
    const size_t n = rng() % all.size();
    const Outcome o = run(Bytes(all.begin(), all.begin() + n), rng);
    ASSERT_FALSE(o.refused) << n;
    ASSERT_LE(o.messages.size(), messages.size());
    for (size_t i = 0; i < o.messages.size(); ++i) {
      ASSERT_TRUE(same_message(o.messages[i], messages[i])) << n << " " << i;
    }
  }
}

}  // namespace
}  // namespace dxct::acquisition::protocol
