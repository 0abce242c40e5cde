// Tests for acquisition/tcp/tcp_server.cpp and memory_sink.cpp: the live-scan
// server on loopback, driven by a raw protocol client (docs/protocol.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <chrono>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <boost/asio.hpp>

#include "acquisition/protocol/decoder.h"
#include "acquisition/protocol/messages.h"
#include "acquisition/tcp/frame_sink.h"
#include "acquisition/tcp/memory_sink.h"
#include "acquisition/tcp/tcp_server.h"

namespace dxct::acquisition::tcp {
namespace {

namespace asio = boost::asio;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using namespace std::chrono_literals;
using protocol::AckMessage;
using protocol::EndOfScanMessage;
using protocol::ErrorMessage;
using protocol::FrameKind;
using protocol::FrameMessage;
using protocol::Message;
using protocol::MessageType;
using protocol::PixelType;
using protocol::ScanHeaderMessage;
using Bytes = std::vector<uint8_t>;

const char* kScanJson = R"({"geometry": {"type": "parallel2d",
  "detector": {"cols": 4, "spacing_mm": 1.0}, "angles_rad": [0, 1, 2]},
  "volume": {"shape": [4, 4], "voxel_mm": 1.0},
  "materials": [{"name": "air", "mu_per_mm": 0.0}],
  "data": {"kind": "intensity"}})";

FrameMessage make_frame(FrameKind kind, uint32_t index, uint32_t rows = 2,
                        uint32_t cols = 4) {
  FrameMessage f;
  f.kind = kind;
  f.index = index;
  f.rows = rows;
  f.cols = cols;
  f.dtype = PixelType::uint16;
  f.pixels.resize(size_t{rows} * cols * 2);
  for (size_t i = 0; i < f.pixels.size(); ++i)
    f.pixels[i] = static_cast<uint8_t>(i * 31 + index * 7 + int(kind));
  if (kind == FrameKind::projection) f.angle_rad = 0.1 * index;
  return f;
}

// SCAN_HEADER, 2 darks, 2 flats, `projections` projections, END_OF_SCAN.
std::vector<Message> small_scan(uint32_t projections = 5) {
  std::vector<Message> m;
  m.push_back(ScanHeaderMessage{kScanJson});
  for (uint32_t i = 0; i < 2; ++i) m.push_back(make_frame(FrameKind::dark, i));
  for (uint32_t i = 0; i < 2; ++i) m.push_back(make_frame(FrameKind::flat, i));
  for (uint32_t i = 0; i < projections; ++i)
    m.push_back(make_frame(FrameKind::projection, i));
  m.push_back(EndOfScanMessage{projections, 2, 2});
  return m;
}

AckMessage expected_ack(const Message& m) {
  if (const auto* f = std::get_if<FrameMessage>(&m)) return protocol::ack_for(*f);
  return AckMessage{protocol::message_type(m), 0};
}

template <typename Pred>
bool wait_until(Pred pred, std::chrono::milliseconds timeout = 3s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!pred()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

// A raw protocol client with timeouts (its own io_context, run here).
class LoopbackClient {
 public:
  explicit LoopbackClient(uint16_t port) : socket_(io_) {
    error_code ec;
    socket_.connect({asio::ip::make_address("127.0.0.1"), port}, ec);
    if (ec) throw std::runtime_error("test client connect: " + ec.message());
  }

  // False when the server has closed or reset the connection.
  bool write(const Bytes& bytes) {
    error_code ec;
    asio::write(socket_, asio::buffer(bytes), ec);
    return !ec;
  }
  bool send(const Message& m) { return write(protocol::encode(m)); }

  // The next message from the server; nullopt on timeout or when closed
  // (closed() tells which).
  std::optional<Message> read(std::chrono::milliseconds timeout = 3s) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (auto m = decoder_.next()) return m;
      if (closed_) return std::nullopt;
      const auto left = deadline - std::chrono::steady_clock::now();
      if (left <= 0s) return std::nullopt;
      bool done = false;
      socket_.async_read_some(asio::buffer(buf_),
                              [&](const error_code& ec, size_t n) {
                                done = true;
                                if (ec == asio::error::operation_aborted) return;
                                if (ec) closed_ = true;
                                else decoder_.feed(buf_.data(), n);
                              });
      io_.restart();
      io_.run_for(left);
      if (!done) {  // timed out: cancel the read and let it complete
        error_code ignored;
        socket_.cancel(ignored);
        io_.restart();
        io_.run();
      }
    }
  }

  // True when the server closes the connection within `timeout` (messages
  // still arriving before it are collected into `seen`).
  bool wait_closed(std::chrono::milliseconds timeout = 3s,
                   std::vector<Message>* seen = nullptr) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (!closed_) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left <= 0ms) return false;
      auto m = read(left);
      if (m && seen) seen->push_back(*m);
    }
    return true;
  }

  bool closed() const { return closed_; }
  void close() {
    error_code ec;
    socket_.shutdown(asio_tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }

 private:
  asio::io_context io_;
  asio_tcp::socket socket_;
  protocol::Decoder decoder_;
  Bytes buf_ = Bytes(64 << 10);
  bool closed_ = false;
};

TcpServerOptions test_options() {
  TcpServerOptions o;
  o.idle_timeout = 10s;
  o.error_linger = 500ms;
  return o;
}

void expect_ack(LoopbackClient& client, const Message& for_message) {
  const auto m = client.read();
  ASSERT_TRUE(m.has_value()) << "no ACK for " << protocol::describe(for_message);
  ASSERT_TRUE(std::holds_alternative<AckMessage>(*m))
      << "got " << protocol::describe(*m) << " for "
      << protocol::describe(for_message);
  EXPECT_EQ(std::get<AckMessage>(*m), expected_ack(for_message));
}

// The next message as an ERROR; fails the test (and returns an empty one)
// when it is not one.
ErrorMessage expect_error_message(LoopbackClient& client) {
  const auto m = client.read();
  if (!m) {
    ADD_FAILURE() << "no ERROR (connection "
                  << (client.closed() ? "closed" : "silent") << ")";
    return {};
  }
  if (!std::holds_alternative<ErrorMessage>(*m)) {
    ADD_FAILURE() << "expected ERROR, got " << protocol::describe(*m);
    return {};
  }
  return std::get<ErrorMessage>(*m);
}

// The ERROR's reason (expect_error_message).
std::string expect_error(LoopbackClient& client) { return expect_error_message(client).reason; }

// Refuses the projection with index refuse_index, stores the rest.
class RefusingSink : public MemorySink {
 public:
  explicit RefusingSink(uint32_t refuse_index) : refuse_index_(refuse_index) {}
  SinkResult on_frame(const ConnectionInfo& from,
                      const FrameMessage& frame) override {
    if (frame.kind == FrameKind::projection && frame.index == refuse_index_)
      return SinkResult::refused(
          "disk full: /data/scan has 0 bytes free; free space or choose "
          "another --out");
    return MemorySink::on_frame(from, frame);
  }

 private:
  uint32_t refuse_index_;
};

// Counts disconnects.
class CountingSink : public MemorySink {
 public:
  void on_disconnect(const ConnectionInfo&) override { ++disconnects; }
  std::atomic<int> disconnects{0};
};

TEST(TcpServer, SmallScanRoundTripsWithEveryMessageAcknowledged) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  ASSERT_NE(server.port(), 0);

  const auto scan = small_scan();
  LoopbackClient client(server.port());
  for (const auto& m : scan) ASSERT_TRUE(client.send(m));  // pipelined
  for (const auto& m : scan) expect_ack(client, m);        // in order

  ASSERT_TRUE(sink.scan_header().has_value());
  EXPECT_EQ(sink.scan_header()->json, kScanJson);
  EXPECT_EQ(sink.frame_count(), scan.size() - 2);
  for (const auto& m : scan)
    if (const auto* f = std::get_if<FrameMessage>(&m)) {
      const auto stored = sink.frame(f->kind, f->index);
      ASSERT_TRUE(stored.has_value()) << protocol::describe(m);
      EXPECT_EQ(*stored, *f);
    }
  ASSERT_TRUE(sink.end_of_scan().has_value());
  EXPECT_EQ(*sink.end_of_scan(), (EndOfScanMessage{5, 2, 2}));
  EXPECT_EQ(server.stats().messages_stored, scan.size());
  EXPECT_EQ(server.stats().protocol_errors, 0u);
}

TEST(TcpServer, DuplicateFramesAreAcknowledgedAgainAndStoredOnce) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  const Message header = ScanHeaderMessage{kScanJson};
  const Message p0 = make_frame(FrameKind::projection, 0);
  for (const Message* m : {&header, &p0, &p0}) {
    ASSERT_TRUE(client.send(*m));
    expect_ack(client, *m);
  }
  EXPECT_EQ(sink.frame_count(), 1u);
  EXPECT_EQ(sink.duplicate_frames(), 1u);
}

TEST(TcpServer, GarbageGetsErrorAndCloseWhileAnotherConnectionKeepsWorking) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  const auto scan = small_scan(3);

  LoopbackClient good(server.port());
  ASSERT_TRUE(good.send(scan[0]));
  expect_ack(good, scan[0]);

  LoopbackClient bad(server.port());
  const std::string http = "GET / HTTP/1.1\r\nHost: x\r\n\r\n";
  ASSERT_TRUE(bad.write(Bytes(http.begin(), http.end())));
  const std::string reason = expect_error(bad);
  EXPECT_NE(reason.find("magic"), std::string::npos) << reason;
  EXPECT_TRUE(bad.wait_closed());

  // The first connection is still served, in the middle of its scan.
  for (size_t i = 1; i < scan.size(); ++i) {
    ASSERT_TRUE(good.send(scan[i]));
    expect_ack(good, scan[i]);
  }
  EXPECT_EQ(sink.frame_count(), scan.size() - 2);
  EXPECT_EQ(server.stats().protocol_errors, 1u);
}

TEST(TcpServer, CorruptedFrameGetsErrorNamingTheCrc) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  ASSERT_TRUE(client.send(ScanHeaderMessage{kScanJson}));
  expect_ack(client, ScanHeaderMessage{kScanJson});
  Bytes bytes = protocol::encode(make_frame(FrameKind::projection, 0));
  bytes.back() ^= 0x01;  // one pixel bit
  ASSERT_TRUE(client.write(bytes));
  const std::string reason = expect_error(client);
  EXPECT_NE(reason.find("CRC"), std::string::npos) << reason;
  EXPECT_TRUE(client.wait_closed());
  EXPECT_EQ(sink.frame_count(), 0u);
}

TEST(TcpServer, DisconnectMidFrameLeavesOnlyCompleteFrames) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  const Message header = ScanHeaderMessage{kScanJson};
  const Message p0 = make_frame(FrameKind::projection, 0);
  const FrameMessage p1 = make_frame(FrameKind::projection, 1, 16, 16);
  {
    LoopbackClient client(server.port());
    ASSERT_TRUE(client.send(header));
    ASSERT_TRUE(client.send(p0));
    expect_ack(client, header);
    expect_ack(client, p0);
    const Bytes whole = protocol::encode(p1);
    ASSERT_TRUE(client.write(Bytes(whole.begin(), whole.begin() + 200)));
    client.close();
  }
  ASSERT_TRUE(wait_until([&] {
    return server.stats().partial_messages_dropped == 1 &&
           server.stats().connections_open == 0;
  }));
  EXPECT_EQ(sink.frame_count(), 1u);
  EXPECT_TRUE(sink.frame(FrameKind::projection, 0).has_value());
  EXPECT_FALSE(sink.frame(FrameKind::projection, 1).has_value());

  // The client reconnects and resends the frame that was never acknowledged.
  LoopbackClient again(server.port());
  ASSERT_TRUE(again.send(header));
  ASSERT_TRUE(again.send(p1));
  expect_ack(again, header);
  expect_ack(again, p1);
  ASSERT_TRUE(sink.frame(FrameKind::projection, 1).has_value());
  EXPECT_EQ(*sink.frame(FrameKind::projection, 1), p1);
}

TEST(TcpServer, SinkRefusalSendsErrorWithItsReasonAndNoAck) {
  RefusingSink sink(/*refuse_index=*/2);
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  std::vector<Message> sent{ScanHeaderMessage{kScanJson}};
  for (uint32_t i = 0; i < 4; ++i)
    sent.push_back(make_frame(FrameKind::projection, i));
  for (const auto& m : sent) ASSERT_TRUE(client.send(m));

  for (size_t i = 0; i < 3; ++i) expect_ack(client, sent[i]);  // header, 0, 1
  const std::string reason = expect_error(client);
  EXPECT_NE(reason.find("disk full"), std::string::npos) << reason;
  std::vector<Message> after;
  EXPECT_TRUE(client.wait_closed(3s, &after));
  EXPECT_TRUE(after.empty()) << "got " << protocol::describe(after.front());
  EXPECT_FALSE(sink.frame(FrameKind::projection, 2).has_value());
  EXPECT_FALSE(sink.frame(FrameKind::projection, 3).has_value());
  EXPECT_EQ(server.stats().messages_refused, 1u);
}

// A sink that stores projections later, on another thread (as the scan
// store's writers do): the server keeps reading up to max_frames_in_flight
// frames ahead, acknowledges each when it is done, in any order, and hands
// END_OF_SCAN over only after every frame before it is done.
class DeferringSink : public MemorySink {
 public:
  void on_frame_async(const ConnectionInfo& from, const FrameMessage& frame, Completion done) override {
    if (frame.kind != FrameKind::projection) {
      MemorySink::on_frame_async(from, frame, std::move(done));
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!released_) {
        waiting_.push_back({from, frame, std::move(done)});
        most_waiting_ = std::max(most_waiting_, waiting_.size());
        return;
      }
    }
    MemorySink::on_frame_async(from, frame, std::move(done));
  }
  SinkResult on_end_of_scan(const ConnectionInfo& from, const EndOfScanMessage& end) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      waiting_at_end_ = waiting_.size();
    }
    return MemorySink::on_end_of_scan(from, end);
  }
  size_t waiting() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return waiting_.size();
  }
  size_t most_waiting() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return most_waiting_;
  }
  size_t waiting_at_end() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return waiting_at_end_;
  }
  // Stores the frame that came last and completes it from another thread.
  void complete_newest() {
    Waiting w;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      w = std::move(waiting_.back());
      waiting_.pop_back();
    }
    std::thread([&] { w.done(MemorySink::on_frame(w.from, w.frame)); }).join();
  }
  // Stops deferring: completes the frames waiting, and later frames are
  // stored at once.
  void release() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      released_ = true;
    }
    while (waiting() > 0) complete_newest();
  }

 private:
  struct Waiting {
    ConnectionInfo from;
    FrameMessage frame;
    Completion done;
  };
  mutable std::mutex mutex_;
  std::vector<Waiting> waiting_;
  size_t most_waiting_ = 0;
  size_t waiting_at_end_ = 99;
  bool released_ = false;
};

TEST(TcpServer, FramesStoredOnOtherThreadsAreAcknowledgedInAnyOrderAndEndWaitsForThem) {
  DeferringSink sink;
  TcpServerOptions options = test_options();
  options.max_frames_in_flight = 3;
  TcpServer server(sink, options);
  // A failed assertion leaves frames waiting (and more may still come in),
  // and stop() waits for them: release the sink before the server goes, so
  // the test fails instead of hanging.
  struct Release {
    DeferringSink& sink;
    ~Release() { sink.release(); }
  } release{sink};
  server.start();
  LoopbackClient client(server.port());
  const std::vector<Message> scan = small_scan(6);  // header, 2 darks, 2 flats, 6 projections, end
  for (const auto& m : scan) ASSERT_TRUE(client.send(m));
  for (size_t i = 0; i < 5; ++i) expect_ack(client, scan[i]);  // stored at once
  ASSERT_TRUE(wait_until([&] { return sink.waiting() == 3; }));
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(sink.most_waiting(), 3u) << "the server read past max_frames_in_flight";
  std::vector<uint32_t> acked;
  while (acked.size() < 6) {
    ASSERT_TRUE(wait_until([&] { return sink.waiting() > 0; })) << "after " << acked.size() << " ACKs";
    sink.complete_newest();
    const auto m = client.read();
    ASSERT_TRUE(m && std::holds_alternative<AckMessage>(*m));
    const AckMessage ack = std::get<AckMessage>(*m);
    ASSERT_EQ(ack.acked, MessageType::projection);
    acked.push_back(ack.index);
  }
  EXPECT_EQ(acked.front(), 2u) << "the third frame, completed first, is acknowledged first";
  std::vector<uint32_t> sorted = acked;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(sorted, (std::vector<uint32_t>{0, 1, 2, 3, 4, 5}));
  expect_ack(client, scan.back());
  EXPECT_EQ(sink.waiting_at_end(), 0u);
  EXPECT_LE(sink.most_waiting(), 3u);
  for (uint32_t i = 0; i < 6; ++i) EXPECT_TRUE(sink.frame(FrameKind::projection, i).has_value());
}

TEST(TcpServer, SinkExceptionBecomesErrorAndServerKeepsServing) {
  class ThrowingSink : public MemorySink {
    SinkResult on_frame(const ConnectionInfo&, const FrameMessage&) override {
      throw std::runtime_error("store exploded");
    }
  } sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  ASSERT_TRUE(client.send(ScanHeaderMessage{kScanJson}));
  ASSERT_TRUE(client.send(make_frame(FrameKind::dark, 0)));
  expect_ack(client, ScanHeaderMessage{kScanJson});
  EXPECT_NE(expect_error(client).find("store exploded"), std::string::npos);
  EXPECT_TRUE(client.wait_closed());

  LoopbackClient next(server.port());
  ASSERT_TRUE(next.send(ScanHeaderMessage{kScanJson}));
  expect_ack(next, ScanHeaderMessage{kScanJson});
}

TEST(TcpServer, OversizedHeaderIsRefusedFromItsFirst28Bytes) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.limits.max_scan_header_bytes = 1024;
  TcpServer server(sink, options);
  server.start();
  std::string big = R"({"pad": ")" + std::string(4000, 'x') + R"("})";
  const Bytes bytes = protocol::encode(ScanHeaderMessage{big});
  LoopbackClient client(server.port());
  // Only the message header: the claimed length alone is refused.
  ASSERT_TRUE(client.write(Bytes(bytes.begin(), bytes.begin() + 28)));
  const std::string reason = expect_error(client);
  EXPECT_NE(reason.find("1024"), std::string::npos) << reason;
  EXPECT_TRUE(client.wait_closed());
  EXPECT_FALSE(sink.scan_header().has_value());
}

TEST(TcpServer, OversizedFrameIsRefused) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.limits.max_rows = 8;
  TcpServer server(sink, options);
  server.start();
  LoopbackClient client(server.port());
  ASSERT_TRUE(client.send(ScanHeaderMessage{kScanJson}));
  expect_ack(client, ScanHeaderMessage{kScanJson});
  ASSERT_TRUE(client.send(make_frame(FrameKind::projection, 0, 9, 4)));
  const std::string reason = expect_error(client);
  EXPECT_NE(reason.find("rows"), std::string::npos) << reason;
  EXPECT_TRUE(client.wait_closed());
  EXPECT_EQ(sink.frame_count(), 0u);
}

TEST(TcpServer, FrameBeforeScanHeaderIsRefused) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  ASSERT_TRUE(client.send(make_frame(FrameKind::projection, 0)));
  const std::string reason = expect_error(client);
  EXPECT_NE(reason.find("before SCAN_HEADER"), std::string::npos) << reason;
  EXPECT_TRUE(client.wait_closed());
  EXPECT_EQ(sink.frame_count(), 0u);
}

TEST(TcpServer, AckFromClientIsRefused) {
  MemorySink sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient client(server.port());
  ASSERT_TRUE(client.send(AckMessage{MessageType::projection, 0}));
  EXPECT_NE(expect_error(client).find("not by a client"), std::string::npos);
  EXPECT_TRUE(client.wait_closed());
}

TEST(TcpServer, ConnectionsOverTheLimitAreRefusedAsBusy) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.max_connections = 1;
  TcpServer server(sink, options);
  server.start();
  LoopbackClient first(server.port());
  ASSERT_TRUE(first.send(ScanHeaderMessage{kScanJson}));
  expect_ack(first, ScanHeaderMessage{kScanJson});

  LoopbackClient second(server.port());
  const ErrorMessage busy = expect_error_message(second);
  EXPECT_NE(busy.reason.find("server busy"), std::string::npos);
  EXPECT_TRUE(busy.retry);  // the client is to try again
  EXPECT_TRUE(second.wait_closed());

  first.close();  // frees the slot
  ASSERT_TRUE(wait_until([&] { return server.stats().connections_open == 0; }));
  LoopbackClient third(server.port());
  ASSERT_TRUE(third.send(ScanHeaderMessage{kScanJson}));
  expect_ack(third, ScanHeaderMessage{kScanJson});
}

TEST(TcpServer, IdleConnectionIsClosedWithError) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.idle_timeout = 150ms;
  TcpServer server(sink, options);
  server.start();
  LoopbackClient client(server.port());
  const ErrorMessage idle = expect_error_message(client);
  EXPECT_NE(idle.reason.find("idle"), std::string::npos);
  EXPECT_TRUE(idle.retry);  // reconnect to resume
  EXPECT_TRUE(client.wait_closed());
}

// A peer that sends frames but reads none of their ACKs: the server stops
// reading once its ACKs back up, and the ERROR for the idle connection
// waits behind ACK writes that never finish. The connection is still closed.
TEST(TcpServer, APeerThatReadsNothingIsClosed) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.idle_timeout = 300ms;
  TcpServer server(sink, options);
  server.start();
  // More ACK bytes (36 each) than the kernel's buffers and the server's own
  // 1 MiB hold: 250000 frames of one pixel.
  Bytes bytes = protocol::encode(ScanHeaderMessage{kScanJson});
  for (uint32_t i = 0; i < 250000; ++i) {
    const Bytes frame = protocol::encode(make_frame(FrameKind::projection, i, 1, 1));
    bytes.insert(bytes.end(), frame.begin(), frame.end());
  }
  asio::io_context io;
  asio_tcp::socket peer(io);
  peer.open(asio_tcp::v4());
  peer.set_option(asio::socket_base::receive_buffer_size(2048));
  peer.connect({asio::ip::make_address("127.0.0.1"), server.port()});
  peer.non_blocking(true);
  size_t sent = 0;
  auto blocked_since = std::chrono::steady_clock::now();
  while (sent < bytes.size() && std::chrono::steady_clock::now() - blocked_since < 500ms) {
    error_code ec;
    const size_t n = peer.write_some(asio::buffer(bytes.data() + sent, bytes.size() - sent), ec);
    if (n > 0) {
      sent += n;
      blocked_since = std::chrono::steady_clock::now();
    } else if (ec == asio::error::would_block) {
      std::this_thread::sleep_for(5ms);
    } else {
      break;  // closed by the server
    }
  }
  // The server stopped taking frames in once its ACKs backed up.
  EXPECT_LT(sink.frame_count(), 250000u) << "nothing backed up: the test needs more frames";
  EXPECT_TRUE(wait_until([&] { return server.stats().connections_open == 0; }, 5s))
      << "a peer that reads nothing keeps its connection";
}

TEST(TcpServer, StopClosesConnectedClientsAndJoins) {
  CountingSink sink;
  TcpServer server(sink, test_options());
  server.start();
  LoopbackClient a(server.port()), b(server.port()), c(server.port());
  ASSERT_TRUE(a.send(ScanHeaderMessage{kScanJson}));
  expect_ack(a, ScanHeaderMessage{kScanJson});
  const Bytes frame = protocol::encode(make_frame(FrameKind::flat, 0, 8, 8));
  ASSERT_TRUE(b.write(Bytes(frame.begin(), frame.begin() + 40)));  // mid-message
  ASSERT_TRUE(wait_until([&] { return server.stats().connections_open == 3; }));

  const auto t0 = std::chrono::steady_clock::now();
  server.stop();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  EXPECT_FALSE(server.running());
  EXPECT_EQ(sink.disconnects, 3);
  EXPECT_TRUE(a.wait_closed());
  EXPECT_TRUE(b.wait_closed());
  EXPECT_TRUE(c.wait_closed());
  server.stop();  // idempotent
}

TEST(TcpServer, BindFailureNamesHostAndPort) {
  MemorySink sink;
  TcpServer first(sink, test_options());
  first.start();
  TcpServerOptions options = test_options();
  options.port = first.port();
  TcpServer second(sink, options);
  try {
    second.start();
    FAIL() << "bound a port already in use";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("127.0.0.1:" + std::to_string(first.port())),
              std::string::npos)
        << what;
  }
  EXPECT_EQ(second.port(), 0);
}

TEST(TcpServer, InvalidOptionsAreRefusedUpFront) {
  MemorySink sink;
  TcpServerOptions options = test_options();
  options.max_connections = 0;
  EXPECT_THROW(TcpServer(sink, options), std::invalid_argument);
  options = test_options();
  options.limits.max_rows = 0;
  EXPECT_THROW(TcpServer(sink, options), std::invalid_argument);
}

TEST(MemorySink, RefusesADifferentFrameUnderAStoredIndex) {
  MemorySink sink;
  const ConnectionInfo from{1, "test"};
  FrameMessage f = make_frame(FrameKind::dark, 3);
  EXPECT_TRUE(sink.on_frame(from, f).is_stored());
  EXPECT_TRUE(sink.on_frame(from, f).is_stored());
  f.pixels[0] ^= 1;
  const SinkResult r = sink.on_frame(from, f);
  EXPECT_FALSE(r.is_stored());
  EXPECT_NE(r.reason().find("DARK 3"), std::string::npos) << r.reason();
  EXPECT_EQ(sink.frame_count(), 1u);
  EXPECT_EQ(sink.duplicate_frames(), 1u);
}

}  // namespace
}  // namespace dxct::acquisition::tcp
