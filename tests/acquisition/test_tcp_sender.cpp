// Tests for acquisition/tcp/tcp_sender.cpp: sending a scan to a TcpServer on
// loopback, resending after a lost connection, and giving up with a reason.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <boost/asio.hpp>

#include "acquisition/protocol/messages.h"
#include "acquisition/tcp/memory_sink.h"
#include "acquisition/tcp/tcp_sender.h"
#include "acquisition/tcp/tcp_server.h"

namespace dxct::acquisition::tcp {
namespace {

namespace asio = boost::asio;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using namespace std::chrono_literals;
using protocol::EndOfScanMessage;
using protocol::FrameKind;
using protocol::FrameMessage;
using protocol::Message;
using protocol::PixelType;
using protocol::ScanHeaderMessage;

const char* kScanJson = R"({"geometry": {"type": "parallel2d"},
  "volume": {"shape": [4, 4], "voxel_mm": 1.0}, "materials": [],
  "data": {"kind": "intensity"}})";

FrameMessage frame(FrameKind kind, uint32_t index, uint32_t rows = 4,
                   uint32_t cols = 8) {
  FrameMessage f;
  f.kind = kind;
  f.index = index;
  f.rows = rows;
  f.cols = cols;
  f.dtype = PixelType::float32;
  f.pixels.resize(size_t{rows} * cols * 4);
  for (size_t i = 0; i < f.pixels.size(); ++i)
    f.pixels[i] = static_cast<uint8_t>(i + 13 * index + 5 * int(kind));
  if (kind == FrameKind::projection) f.angle_rad = 0.05 * index;
  return f;
}

std::vector<Message> scan(uint32_t projections, uint32_t rows = 4,
                          uint32_t cols = 8) {
  std::vector<Message> m{ScanHeaderMessage{kScanJson}};
  m.push_back(frame(FrameKind::dark, 0, rows, cols));
  m.push_back(frame(FrameKind::flat, 0, rows, cols));
  for (uint32_t i = 0; i < projections; ++i)
    m.push_back(frame(FrameKind::projection, i, rows, cols));
  m.push_back(EndOfScanMessage{projections, 1, 1});
  return m;
}

// Every frame of `messages` is in the sink, byte for byte.
void expect_all_stored(const MemorySink& sink,
                       const std::vector<Message>& messages) {
  size_t frames = 0;
  for (const auto& m : messages)
    if (const auto* f = std::get_if<FrameMessage>(&m)) {
      ++frames;
      const auto stored = sink.frame(f->kind, f->index);
      ASSERT_TRUE(stored.has_value()) << "lost " << protocol::describe(m);
      EXPECT_EQ(*stored, *f);
    }
  EXPECT_EQ(sink.frame_count(), frames);
  EXPECT_TRUE(sink.scan_header().has_value());
  EXPECT_TRUE(sink.end_of_scan().has_value());
}

TcpSenderOptions fast_options() {
  TcpSenderOptions o;
  o.initial_backoff = 10ms;
  o.max_backoff = 100ms;
  o.connect_timeout = 1s;
  o.ack_timeout = 3s;
  o.retry_for = 0ms;  // max_attempts alone, unless a test says otherwise
  return o;
}

// A free loopback port: bound, read, released.
uint16_t unused_port() {
  asio::io_context io;
  asio_tcp::acceptor acceptor(io, {asio::ip::make_address("127.0.0.1"), 0});
  return acceptor.local_endpoint().port();
}

TEST(TcpSender, SendsAScanAndEveryMessageIsAcknowledged) {
  MemorySink sink;
  TcpServer server(sink, TcpServerOptions{});
  server.start();
  const auto messages = scan(20);
  std::vector<size_t> progress;
  TcpSender sender("127.0.0.1", server.port(), fast_options());
  const SendReport report = sender.send_all(
      messages, [&](const SendProgress& p) {
        EXPECT_EQ(p.total, messages.size());
        ASSERT_NE(p.last, nullptr);
        progress.push_back(p.acknowledged);
      });
  EXPECT_EQ(report.messages, messages.size());
  EXPECT_EQ(report.connections, 1u);
  EXPECT_EQ(report.writes, messages.size());
  EXPECT_EQ(report.resent, 0u);
  ASSERT_EQ(progress.size(), messages.size());
  for (size_t i = 0; i < progress.size(); ++i) EXPECT_EQ(progress[i], i + 1);
  expect_all_stored(sink, messages);
  EXPECT_EQ(sink.duplicate_frames(), 0u);
}

TEST(TcpSender, SmallWindowStillDeliversEverything) {
  MemorySink sink;
  TcpServer server(sink, TcpServerOptions{});
  server.start();
  const auto messages = scan(30, 32, 32);
  TcpSenderOptions options = fast_options();
  options.max_unacked_bytes = 1;  // one message in flight at a time
  TcpSender sender("127.0.0.1", server.port(), options);
  EXPECT_EQ(sender.send_all(messages).resent, 0u);
  expect_all_stored(sink, messages);
}

TEST(TcpSender, PacesFramesToTheRequestedRate) {
  MemorySink sink;
  TcpServer server(sink, TcpServerOptions{});
  server.start();
  const auto messages = scan(8);  // 10 frames at 50 fps: >= 9 periods
  TcpSender sender("127.0.0.1", server.port(), fast_options());
  const SendReport report = sender.send_all(messages, {}, 50.0);
  EXPECT_GE(report.elapsed.count(), 9 / 50.0 * 0.9);
  expect_all_stored(sink, messages);
}

// Blocks in on_frame for one projection until released, so that a test can
// stop the server while frames are in flight.
class GateSink : public MemorySink {
 public:
  explicit GateSink(uint32_t gate_index) : gate_index_(gate_index) {}
  SinkResult on_frame(const ConnectionInfo& from,
                      const FrameMessage& f) override {
    SinkResult result = MemorySink::on_frame(from, f);
    if (f.kind == FrameKind::projection && f.index == gate_index_) {
      std::unique_lock<std::mutex> lock(mutex_);
      if (armed_) {
        reached_ = true;
        changed_.notify_all();
        changed_.wait(lock, [&] { return released_; });
        armed_ = false;
      }
    }
    return result;
  }
  bool wait_reached(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    return changed_.wait_for(lock, timeout, [&] { return reached_; });
  }
  void release() {
    std::lock_guard<std::mutex> lock(mutex_);
    released_ = true;
    changed_.notify_all();
  }

 private:
  const uint32_t gate_index_;
  std::mutex mutex_;
  std::condition_variable changed_;
  bool armed_ = true, reached_ = false, released_ = false;
};

TEST(TcpSender, ResendsUnacknowledgedMessagesAfterServerRestartOnSamePort) {
  GateSink sink(/*gate_index=*/5);
  TcpServerOptions server_options;
  auto server = std::make_unique<TcpServer>(sink, server_options);
  server->start();
  server_options.port = server->port();

  const auto messages = scan(20);
  TcpSenderOptions options = fast_options();
  options.max_attempts = 100;  // ~10 s of retries at most
  TcpSender sender("127.0.0.1", server->port(), options);
  std::optional<SendReport> report;
  std::exception_ptr error;
  std::thread client([&] {
    try {
      report = sender.send_all(messages);
    } catch (...) {
      error = std::current_exception();
    }
  });

  // The server is inside the sink for projection 5, with more frames (and
  // END_OF_SCAN) sent behind it and not yet acknowledged: stop it there.
  ASSERT_TRUE(sink.wait_reached(5s));
  std::thread stopper([&] { server->stop(); });
  std::this_thread::sleep_for(50ms);  // stop() has begun: no more ACKs
  sink.release();
  stopper.join();
  server.reset();
  std::this_thread::sleep_for(100ms);  // the sender retries meanwhile

  TcpServer restarted(sink, server_options);
  restarted.start();
  client.join();
  if (error) std::rethrow_exception(error);
  ASSERT_TRUE(report.has_value());

  EXPECT_EQ(report->messages, messages.size());
  EXPECT_GE(report->connections, 2u);
  EXPECT_GE(report->resent, 1u);
  expect_all_stored(sink, messages);
  // Every frame arrived at least once; the resent ones that had been stored
  // without an ACK are duplicates, stored once.
  for (const auto& [key, count] : sink.receive_counts()) EXPECT_GE(count, 1u);
  EXPECT_GE(sink.duplicate_frames(), 1u);  // projection 5 itself
}

// The server closes a connection idle longer than its idle_timeout with a
// retry ERROR: a scanner slower than that resumes on a new connection.
TEST(TcpSender, AnIdleConnectionClosedWithRetryIsResumed) {
  MemorySink sink;
  TcpServerOptions server_options;
  server_options.idle_timeout = 150ms;
  TcpServer server(sink, server_options);
  server.start();
  const auto messages = scan(3);
  TcpSender sender("127.0.0.1", server.port(), fast_options());
  const SendReport report = sender.send_all(messages, {}, 4.0);  // a frame every 250 ms
  EXPECT_GE(report.connections, 2u);
  expect_all_stored(sink, messages);
}

// A server at its connection limit answers "busy" with the retry flag.
TEST(TcpSender, ABusyServerIsTriedAgain) {
  MemorySink sink;
  TcpServerOptions server_options;
  server_options.max_connections = 1;
  TcpServer server(sink, server_options);
  server.start();
  asio::io_context io;
  asio_tcp::socket holder(io);
  holder.connect({asio::ip::make_address("127.0.0.1"), server.port()});
  std::thread release([&] {
    std::this_thread::sleep_for(300ms);
    error_code ignored;
    holder.close(ignored);
  });
  const auto messages = scan(2);
  TcpSenderOptions options = fast_options();
  options.max_attempts = 100;
  TcpSender sender("127.0.0.1", server.port(), options);
  const SendReport report = sender.send_all(messages);
  release.join();
  EXPECT_GE(report.connections, 2u);
  expect_all_stored(sink, messages);
}

// Once connected, the sender waits retry_for for a server that went away
// (a `dxct live` restart re-reads its store before it listens), however
// many attempts that takes; with retry_for 0 it gives up after max_attempts.
TEST(TcpSender, AServerThatComesBackLateIsWaitedFor) {
  for (const auto retry_for : {0ms, 10'000ms}) {
    MemorySink sink;
    TcpServerOptions server_options;
    auto server = std::make_unique<TcpServer>(sink, server_options);
    server->start();
    server_options.port = server->port();
    TcpSenderOptions options = fast_options();
    options.max_attempts = 3;  // about 30 ms of attempts
    options.retry_for = retry_for;
    TcpSender sender("127.0.0.1", server->port(), options);
    const auto messages = scan(6);
    std::optional<SendReport> report;
    std::exception_ptr error;
    std::thread client([&] {
      try {
        report = sender.send_all(messages, {}, 10.0);
      } catch (...) {
        error = std::current_exception();
      }
    });
    std::this_thread::sleep_for(250ms);  // the header and a few frames are in
    server.reset();
    std::this_thread::sleep_for(800ms);
    TcpServer restarted(sink, server_options);
    restarted.start();
    client.join();
    if (retry_for.count() == 0) {
      ASSERT_TRUE(error) << "gave up only after the server was back";
      try {
        std::rethrow_exception(error);
      } catch (const SendError& e) {
        EXPECT_EQ(e.kind(), SendError::Kind::unreachable);
      }
    } else {
      if (error) std::rethrow_exception(error);
      ASSERT_TRUE(report.has_value());
      EXPECT_GE(report->connections, 2u);
      expect_all_stored(sink, messages);
    }
  }
}

TEST(TcpSender, ServerErrorThrowsWithTheServersReason) {
  class DiskFullSink : public MemorySink {
    SinkResult on_frame(const ConnectionInfo& from,
                        const FrameMessage& f) override {
      if (f.kind == FrameKind::projection && f.index == 1)
        return SinkResult::refused("disk full: 0 bytes free in /out");
      return MemorySink::on_frame(from, f);
    }
  } sink;
  TcpServer server(sink, TcpServerOptions{});
  server.start();
  TcpSender sender("127.0.0.1", server.port(), fast_options());
  try {
    sender.send_all(scan(4));
    FAIL() << "send_all returned although the server refused a frame";
  } catch (const SendError& e) {
    EXPECT_EQ(e.kind(), SendError::Kind::server_error);
    EXPECT_EQ(e.server_reason(), "disk full: 0 bytes free in /out");
    EXPECT_NE(std::string(e.what()).find("disk full"), std::string::npos);
  }
  EXPECT_FALSE(sink.frame(FrameKind::projection, 1).has_value());
  EXPECT_EQ(server.stats().connections_accepted, 1u);  // no retry
}

TEST(TcpSender, GivesUpAfterMaxAttemptsWhenNothingListens) {
  const uint16_t port = unused_port();
  TcpSenderOptions options = fast_options();
  options.max_attempts = 3;
  TcpSender sender("127.0.0.1", port, options);
  try {
    sender.send_all(scan(2));
    FAIL() << "send_all returned with no server";
  } catch (const SendError& e) {
    const std::string what = e.what();
    EXPECT_EQ(e.kind(), SendError::Kind::unreachable);
    EXPECT_NE(what.find("127.0.0.1:" + std::to_string(port)),
              std::string::npos)
        << what;
    EXPECT_NE(what.find("3 connection attempts"), std::string::npos) << what;
  }
}

// Accepts connections and reads everything, never answering.
class SilentServer {
 public:
  SilentServer() : acceptor_(io_, {asio::ip::make_address("127.0.0.1"), 0}) {
    accept();
    thread_ = std::thread([this] { io_.run(); });
  }
  ~SilentServer() {
    asio::post(io_, [this] {
      error_code ec;
      acceptor_.close(ec);
      for (auto& s : sockets_) s->close(ec);
    });
    thread_.join();
  }
  uint16_t port() const { return acceptor_.local_endpoint().port(); }
  std::atomic<int> accepted{0};

 private:
  void accept() {
    acceptor_.async_accept([this](const error_code& ec, asio_tcp::socket s) {
      if (ec) return;
      ++accepted;
      sockets_.push_back(std::make_shared<asio_tcp::socket>(std::move(s)));
      drain(sockets_.back());
      accept();
    });
  }
  void drain(std::shared_ptr<asio_tcp::socket> s) {
    s->async_read_some(asio::buffer(buf_), [this, s](const error_code& ec,
                                                     size_t) {
      if (!ec) drain(s);
    });
  }
  asio::io_context io_;
  asio_tcp::acceptor acceptor_;
  std::vector<std::shared_ptr<asio_tcp::socket>> sockets_;
  std::vector<uint8_t> buf_ = std::vector<uint8_t>(1 << 16);
  std::thread thread_;
};

TEST(TcpSender, AckTimeoutReconnectsThenGivesUp) {
  SilentServer server;
  TcpSenderOptions options = fast_options();
  options.ack_timeout = 150ms;
  options.max_attempts = 2;
  TcpSender sender("127.0.0.1", server.port(), options);
  try {
    sender.send_all(scan(2));
    FAIL() << "send_all returned without ACKs";
  } catch (const SendError& e) {
    EXPECT_EQ(e.kind(), SendError::Kind::unreachable);
    EXPECT_NE(std::string(e.what()).find("no ACK"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(server.accepted, 2);
}

TEST(TcpSender, RefusesMessagesThatAreNotOneScan) {
  TcpSender sender("127.0.0.1", 1, fast_options());
  auto messages = scan(2);
  std::vector<Message> no_header(messages.begin() + 1, messages.end());
  EXPECT_THROW(sender.send_all(no_header), std::invalid_argument);
  auto duplicate = messages;
  duplicate.insert(duplicate.begin() + 3, messages[3]);
  EXPECT_THROW(sender.send_all(duplicate), std::invalid_argument);
  auto with_ack = messages;
  with_ack.push_back(protocol::AckMessage{});
  EXPECT_THROW(sender.send_all(with_ack), std::invalid_argument);
  EXPECT_THROW(sender.send_all(messages, {}, 0.0), std::invalid_argument);
  TcpSenderOptions bad = fast_options();
  bad.max_attempts = 0;
  EXPECT_THROW(TcpSender("127.0.0.1", 1, bad), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::acquisition::tcp
