#include "acquisition/tcp/tcp_server.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <type_traits>
#include <unordered_set>
#include <utility>
#include <variant>
#include <vector>

#include <boost/asio.hpp>

#include "acquisition/tcp/tcp_error_message.h"
#include "acquisition/tcp/tcp_log.h"

namespace dxct::acquisition::tcp {

namespace asio = boost::asio;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using protocol::describe;
using protocol::Message;
using protocol::MessageType;

namespace {

// Input is read in chunks of this size per connection.
constexpr size_t kReadChunkBytes = 256 << 10;
// Reading pauses while this many ACK/ERROR bytes wait to be written (a peer
// that does not read its ACKs), and resumes when they are written.
constexpr size_t kMaxPendingWriteBytes = 1 << 20;

std::string endpoint_text(const std::string& host, uint16_t port) {
  return host + ":" + std::to_string(port);
}

}  // namespace

void validate(const TcpServerOptions& options) {
  if (options.host.empty())
    throw std::invalid_argument(
        "TCP server host is empty; give an address to listen on, e.g. "
        "127.0.0.1 (loopback) or 0.0.0.0 (every interface)");
  if (options.max_connections == 0)
    throw std::invalid_argument(
        "TCP server max_connections is 0; allow at least 1 connection");
  if (options.idle_timeout.count() <= 0)
    throw std::invalid_argument(
        "TCP server idle_timeout is " +
        std::to_string(options.idle_timeout.count()) +
        " ms; give a positive timeout, e.g. 60000 ms");
  if (options.max_frames_in_flight == 0)
    throw std::invalid_argument(
        "TCP server max_frames_in_flight is 0; allow at least 1 frame being "
        "stored per connection");
  if (options.error_linger.count() < 0)
    throw std::invalid_argument(
        "TCP server error_linger is negative; give 0 ms or more");
  protocol::validate(options.limits);
}

class Connection;

class TcpServer::Impl {
 public:
  Impl(MessageSink& sink, TcpServerOptions options)
      : sink_(sink),
        options_(std::move(options)),
        log_(acquisition_logger()),
        acceptor_(io_),
        accept_retry_(io_) {
    validate(options_);
  }

  void start();
  void stop();
  void run_network_thread();
  void do_accept();
  void on_accept(const error_code& ec, asio_tcp::socket socket);
  void close_all(const char* why);
  void remove(const std::shared_ptr<Connection>& connection, bool counted);
  // Frames handed to the sink whose completion has not come yet (all
  // connections); stop() waits for them.
  bool frame_started();  // false once stopping
  void frame_finished();

  MessageSink& sink_;
  const TcpServerOptions options_;
  std::shared_ptr<spdlog::logger> log_;
  asio::io_context io_;
  asio_tcp::acceptor acceptor_;
  asio::steady_timer accept_retry_;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<uint16_t> port_{0};
  std::string listen_text_;

  // Network thread only.
  std::unordered_set<std::shared_ptr<Connection>> connections_;
  size_t served_open_ = 0;  // connections counted against max_connections
  uint64_t next_id_ = 0;

  std::mutex error_mutex_;
  std::exception_ptr thread_error_;

  std::mutex frames_mutex_;
  std::condition_variable frames_cv_;
  size_t frames_in_sink_ = 0;

  struct Counters {
    std::atomic<uint64_t> accepted{0}, open{0}, stored{0}, refused{0},
        protocol_errors{0}, partial_dropped{0}, bytes_received{0};
  } counters_;
};

// One client connection; lives (shared_ptr) in Impl::connections_ and in the
// handlers of its pending operations. Everything runs on the network thread.
class Connection : public std::enable_shared_from_this<Connection> {
 public:
  Connection(TcpServer::Impl& server, asio_tcp::socket socket, uint64_t id,
             bool counted)
      : server_(server),
        log_(server.log_),
        socket_(std::move(socket)),
        timer_(server.io_),
        decoder_(server.options_.limits),
        read_buf_(kReadChunkBytes),
        counted_(counted) {
    info_.id = id;
    error_code ec;
    const auto peer = socket_.remote_endpoint(ec);
    info_.peer = ec ? std::string("unknown peer")
                    : endpoint_text(peer.address().to_string(), peer.port());
    socket_.set_option(asio_tcp::no_delay(true), ec);  // ACKs go out at once
  }

  const ConnectionInfo& info() const { return info_; }

  void start() {
    log_->info("connection {} from {} opened", info_.id, info_.peer);
    do_read();
  }

  // ERROR with `reason`, then close (a connection over max_connections).
  void refuse(const std::string& reason, bool retry) { fail(reason, retry); }

  // Closes at once, without an ERROR (server stopping, socket failure).
  void close_now(const std::string& why) {
    if (closed_) return;
    closed_ = true;
    error_code ec;
    timer_.cancel();
    socket_.shutdown(asio_tcp::socket::shutdown_both, ec);
    socket_.close(ec);
    log_->info("connection {} from {} closed: {}", info_.id, info_.peer, why);
    try {
      server_.sink_.on_disconnect(info_);
    } catch (const std::exception& e) {
      log_->error("sink on_disconnect for connection {} threw: {}", info_.id,
                  e.what());
    }
    server_.remove(shared_from_this(), counted_);
  }

 private:
  enum class State { awaiting_header, in_scan };

  void do_read() {
    reading_ = true;
    if (!failing_) arm_timer(server_.options_.idle_timeout);
    socket_.async_read_some(
        asio::buffer(read_buf_),
        [self = shared_from_this()](const error_code& ec, size_t n) {
          self->on_read(ec, n);
        });
  }

  // Frames the sink is storing, or a SCAN_HEADER / END_OF_SCAN waiting for
  // them: the connection stops decoding (and reading) until they are done.
  bool busy_storing() const {
    return held_.has_value() || frames_in_flight_ >= server_.options_.max_frames_in_flight;
  }

  void maybe_read() {
    if (reading_ || failing_ || closed_ || busy_storing()) return;
    if (pending_.size() + writing_.size() >= kMaxPendingWriteBytes) return;
    do_read();
  }

  void on_read(const error_code& ec, size_t n) {
    reading_ = false;
    if (closed_) return;
    if (failing_) {
      // ERROR queued or sent: input is discarded until the peer closes.
      if (ec) {
        close_now("closed after ERROR");
      } else if (lingering_) {
        do_read();
      }
      return;
    }
    if (ec) {
      peer_closed(ec);
      return;
    }
    server_.counters_.bytes_received += n;
    decoder_.feed(read_buf_.data(), n);
    if (!process()) return;
    maybe_read();
  }

  void peer_closed(const error_code& ec) {
    if (decoder_.has_partial()) {
      ++server_.counters_.partial_dropped;
      log_->warn(
          "connection {} from {} lost mid-message ({}): dropping {} bytes of "
          "a partial message, which was not acknowledged",
          info_.id, info_.peer,
          ec == asio::error::eof ? "closed by peer" : ec.message(),
          decoder_.buffered_bytes());
    }
    close_now(ec == asio::error::eof ? "closed by peer" : ec.message());
  }

  // Decodes and handles every whole message buffered; false once the
  // connection is failing.
  bool process() {
    for (;;) {
      if (server_.stopping_) return false;
      if (busy_storing()) return true;
      std::error_code pec;
      std::optional<Message> message = decoder_.next(pec);
      if (pec) {
        ++server_.counters_.protocol_errors;
        fail(decoder_.error() ? decoder_.error()->what() : pec.message());
        return false;
      }
      if (!message) return true;
      const MessageType type = protocol::message_type(*message);
      if ((type == MessageType::scan_header || type == MessageType::end_of_scan) && frames_in_flight_ > 0) {
        held_ = std::move(message);  // after the frames before it
        return true;
      }
      if (!handle(*message)) return false;
    }
  }

  bool handle(const Message& message) {
    const MessageType type = protocol::message_type(message);
    if (type == MessageType::ack || type == MessageType::error) {
      std::string reason = protocol::to_string(type) +
                           " is sent by the server, not by a client";
      if (const auto* e = std::get_if<protocol::ErrorMessage>(&message))
        reason += " (the client said: " + e->reason + ")";
      return refuse_message(reason);
    }
    if (type == MessageType::scan_header) {
      if (state_ == State::in_scan)
        return refuse_message(
            "SCAN_HEADER again before END_OF_SCAN; send END_OF_SCAN to end "
            "the scan, or reconnect to start over");
    } else if (state_ == State::awaiting_header) {
      return refuse_message(
          describe(message) +
          " before SCAN_HEADER; send SCAN_HEADER first on every connection");
    }

    if (const auto* frame = std::get_if<protocol::FrameMessage>(&message)) return store_frame(*frame);
    SinkResult result = SinkResult::refused({});
    try {
      result = std::visit(
          [&](const auto& m) -> SinkResult {
            using T = std::decay_t<decltype(m)>;
            if constexpr (std::is_same_v<T, protocol::ScanHeaderMessage>)
              return server_.sink_.on_scan_header(info_, m);
            else if constexpr (std::is_same_v<T, protocol::EndOfScanMessage>)
              return server_.sink_.on_end_of_scan(info_, m);
            else
              return SinkResult::refused("unexpected message");
          },
          message);
    } catch (const std::exception& e) {
      log_->error("sink failed on {} from connection {}: {}",
                  describe(message), info_.id, e.what());
      result = SinkResult::refused(describe(message) +
                                   " could not be stored: " + e.what());
    }
    return acknowledge(result, protocol::AckMessage{type, 0}, describe(message));
  }

  // Hands a frame to the sink. A sink that stores it at once (on this
  // thread) is answered here, as a sink call always was; a completion from
  // another thread comes back through the network thread (frame_stored).
  // False once the connection is failing.
  bool store_frame(const protocol::FrameMessage& frame) {
    TcpServer::Impl* server = &server_;
    const protocol::AckMessage ack = protocol::ack_for(frame);
    std::string what = log_->should_log(spdlog::level::debug) ? describe(protocol::Message(frame))
                                                              : protocol::to_string(ack.acked) + " " +
                                                                    std::to_string(ack.index);
    auto at_once = std::make_shared<std::optional<SinkResult>>();
    auto called = std::make_shared<std::atomic<bool>>(false);
    auto in_call = std::make_shared<std::atomic<bool>>(true);
    auto self = shared_from_this();
    auto done = [self, server, ack, what, at_once, called, in_call](SinkResult result) mutable {
      if (called->exchange(true)) return;  // once (or after the sink threw)
      if (*in_call && std::this_thread::get_id() == server->thread_.get_id()) {
        *at_once = std::move(result);  // within on_frame_async, on the network thread
      } else {
        // The handler holds the connection; this callable keeps nothing of
        // the server's once frame_finished() lets stop() go on.
        asio::post(server->io_, [self = std::move(self), ack, what = std::move(what), result = std::move(result)] {
          self->frame_stored(result, ack, what);
        });
      }
      server->frame_finished();
    };
    self.reset();
    if (!server_.frame_started()) return false;  // stopping: not stored, not acknowledged
    ++frames_in_flight_;
    try {
      server_.sink_.on_frame_async(info_, frame, std::move(done));
    } catch (...) {
      // Answered as a refusal (unless done came after all).
      std::string why = "unknown error";
      try {
        throw;
      } catch (const std::exception& e) {
        why = e.what();
      } catch (...) {
      }
      log_->error("sink failed on {} from connection {}: {}", what, info_.id, why);
      if (!called->exchange(true)) {
        server_.frame_finished();
        *at_once = SinkResult::refused(what + " could not be stored: " + why);
      }
    }
    *in_call = false;
    if (!at_once->has_value()) return true;
    --frames_in_flight_;
    return acknowledge(**at_once, ack, what);
  }

  void frame_stored(const SinkResult& result, const protocol::AckMessage& ack, const std::string& what) {
    --frames_in_flight_;
    if (closed_ || failing_) return;  // the sender resends what it missed
    if (!acknowledge(result, ack, what)) return;
    if (held_ && frames_in_flight_ == 0) {
      const Message message = std::move(*held_);
      held_.reset();
      if (!handle(message)) return;
    }
    if (!process()) return;
    maybe_read();
  }

  // ACK for a stored message; ERROR (and false) for a refused one.
  bool acknowledge(const SinkResult& result, const protocol::AckMessage& ack, const std::string& what) {
    if (!result.is_stored())
      return refuse_message(result.reason().empty() ? what + " was refused by the server's store"
                                                    : result.reason(),
                            result.retry());
    if (server_.stopping_) {
      log_->debug("connection {}: {} stored, not acknowledged: stopping", info_.id, what);
      return false;
    }
    const MessageType type = ack.acked;
    if (type == MessageType::scan_header) state_ = State::in_scan;
    if (type == MessageType::end_of_scan) state_ = State::awaiting_header;
    ++server_.counters_.stored;
    if (type == MessageType::dark || type == MessageType::flat || type == MessageType::projection) {
      log_->debug("connection {}: stored {}", info_.id, what);
    } else {
      log_->info("connection {}: stored {}", info_.id, what);
    }
    queue(protocol::encode(ack));
    return true;
  }

  bool refuse_message(const std::string& reason, bool retry = false) {
    ++server_.counters_.refused;
    fail(reason, retry);
    return false;
  }

  // Sends ERROR with `reason` (retry: with its retry flag), stops serving,
  // closes after the peer has had the chance to read it.
  void fail(const std::string& reason, bool retry = false) {
    if (failing_ || closed_) return;
    failing_ = true;
    log_->warn("connection {} from {}: refused: {}; closing", info_.id,
               info_.peer, reason);
    queue(encode_error_message(reason, retry));
    // Bounded even when the ERROR waits behind writes a peer that reads
    // nothing never lets finish (its written ERROR arms the linger instead).
    arm_timer(server_.options_.idle_timeout);
  }

  void queue(std::vector<uint8_t> bytes) {
    pending_.insert(pending_.end(), bytes.begin(), bytes.end());
    flush();
  }

  void flush() {
    if (writing_active_ || pending_.empty() || closed_) return;
    std::swap(pending_, writing_);
    writing_active_ = true;
    asio::async_write(
        socket_, asio::buffer(writing_),
        [self = shared_from_this()](const error_code& ec, size_t) {
          self->on_write(ec);
        });
  }

  void on_write(const error_code& ec) {
    writing_active_ = false;
    writing_.clear();
    if (closed_) return;
    if (ec) {
      if (decoder_.has_partial() && !failing_) peer_closed(ec);
      else close_now("write failed: " + ec.message());
      return;
    }
    if (!pending_.empty()) {
      flush();
      return;
    }
    if (failing_) {
      linger_after_error();
      return;
    }
    maybe_read();
  }

  // The ERROR is written: half-close and wait (bounded) for the peer to
  // close, discarding its input, so that our close does not reset the
  // connection before the peer has read the ERROR.
  void linger_after_error() {
    if (lingering_) return;
    lingering_ = true;
    error_code ec;
    socket_.shutdown(asio_tcp::socket::shutdown_send, ec);
    arm_timer(server_.options_.error_linger);
    if (!reading_) do_read();
  }

  void arm_timer(std::chrono::milliseconds after) {
    timer_.expires_after(after);
    timer_.async_wait([self = shared_from_this()](const error_code& ec) {
      self->on_timer(ec);
    });
  }

  void on_timer(const error_code& ec) {
    if (ec == asio::error::operation_aborted || closed_) return;
    if (timer_.expiry() > asio::steady_timer::clock_type::now()) return;
    if (lingering_) {
      close_now("closed after ERROR (peer did not close)");
    } else if (failing_) {
      close_now("closed: the peer read nothing for " + std::to_string(server_.options_.idle_timeout.count()) +
                " ms, so its ERROR could not be written");
    } else if (frames_in_flight_ > 0 || held_) {
      arm_timer(server_.options_.idle_timeout);  // storing, not idle
    } else if (!failing_) {
      fail("no data for " +
           std::to_string(server_.options_.idle_timeout.count()) +
           " ms: closing an idle connection; reconnect to resume the scan",
           true);
    }
  }

  TcpServer::Impl& server_;
  std::shared_ptr<spdlog::logger> log_;
  asio_tcp::socket socket_;
  asio::steady_timer timer_;  // idle timeout, then the linger after ERROR
  ConnectionInfo info_;
  protocol::Decoder decoder_;
  std::vector<uint8_t> read_buf_;
  std::vector<uint8_t> pending_;  // encoded ACK/ERROR not yet being written
  std::vector<uint8_t> writing_;  // the buffer of the write in flight
  State state_ = State::awaiting_header;
  size_t frames_in_flight_ = 0;   // handed to the sink, not done
  std::optional<Message> held_;   // SCAN_HEADER / END_OF_SCAN after them
  const bool counted_;
  bool reading_ = false;
  bool writing_active_ = false;
  bool failing_ = false;    // ERROR queued: no more messages handled
  bool lingering_ = false;  // ERROR written, waiting for the peer to close
  bool closed_ = false;
};

void TcpServer::Impl::start() {
  if (thread_.joinable())
    throw std::logic_error("TcpServer::start() called twice; stop() first");
  const std::string where = endpoint_text(options_.host, options_.port);
  error_code ec;
  asio_tcp::resolver resolver(io_);
  const auto endpoints =
      resolver.resolve(options_.host, std::to_string(options_.port),
                       asio_tcp::resolver::passive |
                           asio_tcp::resolver::numeric_service,
                       ec);
  if (ec || endpoints.empty())
    throw std::runtime_error("cannot listen on " + where + ": host '" +
                             options_.host + "' does not resolve (" +
                             ec.message() +
                             "); give an IP address such as 127.0.0.1");
  const asio_tcp::endpoint endpoint = endpoints.begin()->endpoint();
  const auto fail = [&](const char* step) {
    error_code ignored;
    acceptor_.close(ignored);
    std::string hint;
    if (ec == asio::error::address_in_use)
      hint = "; another process listens there: stop it or choose another "
             "port (0 picks a free one)";
    else if (ec == asio::error::access_denied)
      hint = "; ports below 1024 need privileges: choose a port >= 1024";
    else if (ec == boost::system::errc::address_not_available)
      hint = "; the address is not one of this machine's: use 127.0.0.1 or "
             "a local interface's address";
    throw std::runtime_error("cannot listen on " + where + ": " + step +
                             " failed: " + ec.message() + hint);
  };
  acceptor_.open(endpoint.protocol(), ec);
  if (ec) fail("open");
  acceptor_.set_option(asio_tcp::acceptor::reuse_address(true), ec);
  if (ec) fail("setting SO_REUSEADDR");
  acceptor_.bind(endpoint, ec);
  if (ec) fail("bind");
  acceptor_.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) fail("listen");
  const auto local = acceptor_.local_endpoint(ec);
  if (ec) fail("reading the bound port");
  port_ = local.port();
  listen_text_ = endpoint_text(local.address().to_string(), local.port());

  stopping_ = false;
  {
    std::lock_guard<std::mutex> lock(error_mutex_);
    thread_error_ = nullptr;
  }
  io_.restart();
  do_accept();
  log_->info("listening on {}", listen_text_);
  thread_ = std::thread([this] { run_network_thread(); });
}

void TcpServer::Impl::run_network_thread() {
  for (;;) {
    try {
      io_.run();
      return;
    } catch (...) {
      // Not expected (handlers catch what they call): keep the first error
      // for stop(), shut everything down and let the handlers drain.
      {
        std::lock_guard<std::mutex> lock(error_mutex_);
        if (!thread_error_) thread_error_ = std::current_exception();
      }
      try {
        std::rethrow_exception(std::current_exception());
      } catch (const std::exception& e) {
        log_->error("network thread failed: {}; stopping the server",
                    e.what());
      } catch (...) {
        log_->error("network thread failed; stopping the server");
      }
      stopping_ = true;
      close_all("server failed");
    }
  }
}

void TcpServer::Impl::do_accept() {
  acceptor_.async_accept(
      [this](const error_code& ec, asio_tcp::socket socket) {
        on_accept(ec, std::move(socket));
      });
}

void TcpServer::Impl::on_accept(const error_code& ec,
                                asio_tcp::socket socket) {
  if (stopping_ || !acceptor_.is_open()) return;
  if (ec) {
    // E.g. out of file descriptors: try again shortly rather than spin.
    log_->warn("accept on {} failed: {}; retrying", listen_text_,
               ec.message());
    accept_retry_.expires_after(std::chrono::milliseconds(100));
    accept_retry_.async_wait([this](const error_code& wait_ec) {
      if (!wait_ec && !stopping_) do_accept();
    });
    return;
  }
  ++counters_.accepted;
  const bool busy = served_open_ >= options_.max_connections;
  auto connection = std::make_shared<Connection>(*this, std::move(socket),
                                                 ++next_id_, !busy);
  connections_.insert(connection);
  counters_.open = connections_.size();
  if (busy) {
    connection->refuse(
        "server busy: already serving " + std::to_string(served_open_) +
        " connections (max_connections " +
        std::to_string(options_.max_connections) +
        "); retry later or raise the limit",
        true);
  } else {
    ++served_open_;
    connection->start();
  }
  do_accept();
}

void TcpServer::Impl::remove(const std::shared_ptr<Connection>& connection,
                             bool counted) {
  if (connections_.erase(connection) && counted) --served_open_;
  counters_.open = connections_.size();
}

bool TcpServer::Impl::frame_started() {
  std::lock_guard<std::mutex> lock(frames_mutex_);
  if (stopping_) return false;
  ++frames_in_sink_;
  return true;
}

void TcpServer::Impl::frame_finished() {
  std::lock_guard<std::mutex> lock(frames_mutex_);
  --frames_in_sink_;
  frames_cv_.notify_all();
}

void TcpServer::Impl::close_all(const char* why) {
  error_code ec;
  acceptor_.close(ec);
  accept_retry_.cancel();
  const auto open = connections_;  // close_now() erases from the set
  for (const auto& connection : open) connection->close_now(why);
}

void TcpServer::Impl::stop() {
  if (thread_.joinable()) {
    {
      // No new frame goes to the sink; those being stored finish (their
      // completions post to io_, which still runs).
      std::unique_lock<std::mutex> lock(frames_mutex_);
      stopping_ = true;
      frames_cv_.wait(lock, [this] { return frames_in_sink_ == 0; });
    }
    asio::post(io_, [this] { close_all("server stopping"); });
    thread_.join();
    log_->info("stopped listening on {}", listen_text_);
  }
  std::exception_ptr error;
  {
    std::lock_guard<std::mutex> lock(error_mutex_);
    std::swap(error, thread_error_);
  }
  if (error) std::rethrow_exception(error);
}

TcpServer::TcpServer(MessageSink& sink, TcpServerOptions options)
    : impl_(std::make_unique<Impl>(sink, std::move(options))) {}

TcpServer::~TcpServer() {
  try {
    stop();
  } catch (const std::exception& e) {
    impl_->log_->error("TCP server stopped after an error: {}", e.what());
  } catch (...) {
  }
}

void TcpServer::start() { impl_->start(); }
void TcpServer::stop() { impl_->stop(); }
bool TcpServer::running() const {
  return impl_->thread_.joinable() && !impl_->stopping_;
}
uint16_t TcpServer::port() const { return impl_->port_; }
const TcpServerOptions& TcpServer::options() const { return impl_->options_; }

TcpServerStats TcpServer::stats() const {
  const auto& c = impl_->counters_;
  TcpServerStats s;
  s.connections_accepted = c.accepted;
  s.connections_open = c.open;
  s.messages_stored = c.stored;
  s.messages_refused = c.refused;
  s.protocol_errors = c.protocol_errors;
  s.partial_messages_dropped = c.partial_dropped;
  s.bytes_received = c.bytes_received;
  return s;
}

}  // namespace dxct::acquisition::tcp
