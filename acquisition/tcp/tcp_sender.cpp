#include "acquisition/tcp/tcp_sender.h"

#include <algorithm>
#include <exception>
#include <thread>
#include <unordered_map>
#include <utility>
#include <variant>

#include <boost/asio.hpp>

#include "acquisition/protocol/decoder.h"
#include "acquisition/tcp/tcp_log.h"

namespace dxct::acquisition::tcp {

namespace asio = boost::asio;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using protocol::describe;
using protocol::Message;
using protocol::MessageType;
using Clock = std::chrono::steady_clock;

void validate(const TcpSenderOptions& options) {
  const auto positive = [](std::chrono::milliseconds value, const char* name,
                           const char* example) {
    if (value.count() <= 0)
      throw std::invalid_argument(std::string("TCP sender ") + name + " is " +
                                  std::to_string(value.count()) +
                                  " ms; give a positive time, e.g. " +
                                  example);
  };
  if (options.max_attempts == 0)
    throw std::invalid_argument(
        "TCP sender max_attempts is 0; allow at least 1 connection attempt");
  positive(options.initial_backoff, "initial_backoff", "100 ms");
  positive(options.max_backoff, "max_backoff", "2000 ms");
  positive(options.connect_timeout, "connect_timeout", "5000 ms");
  positive(options.ack_timeout, "ack_timeout", "10000 ms");
  if (options.retry_for.count() < 0)
    throw std::invalid_argument("TCP sender retry_for is " + std::to_string(options.retry_for.count()) +
                                " ms; give 0 (max_attempts alone) or more");
  if (options.max_backoff < options.initial_backoff)
    throw std::invalid_argument(
        "TCP sender max_backoff (" +
        std::to_string(options.max_backoff.count()) +
        " ms) is below initial_backoff (" +
        std::to_string(options.initial_backoff.count()) +
        " ms); give max_backoff >= initial_backoff");
  if (options.max_unacked_bytes == 0)
    throw std::invalid_argument(
        "TCP sender max_unacked_bytes is 0; give a positive window, e.g. "
        "64 MiB");
}

namespace {

uint64_t ack_key(MessageType type, uint32_t index) {
  return (uint64_t{static_cast<uint16_t>(type)} << 32) | index;
}

uint64_t message_key(const Message& message) {
  if (const auto* frame = std::get_if<protocol::FrameMessage>(&message))
    return ack_key(protocol::message_type(frame->kind), frame->index);
  return ack_key(protocol::message_type(message), 0);
}

bool is_frame(const Message& message) {
  return std::holds_alternative<protocol::FrameMessage>(message);
}

}  // namespace

class TcpSender::Impl {
 public:
  Impl(const std::string& host, uint16_t port, TcpSenderOptions options)
      : host_(host),
        port_(port),
        where_(host + ":" + std::to_string(port)),
        options_(options),
        log_(acquisition_logger()),
        socket_(io_),
        ack_timer_(io_),
        pace_timer_(io_) {
    validate(options_);
  }

  SendReport send_all(const std::vector<Message>& messages,
                      const ProgressCallback& progress,
                      std::optional<double> frames_per_second);

 private:
  enum class Outcome { done, lost, server_error, protocol_violation };

  struct Item {
    const Message* message = nullptr;
    bool acked = false;
    size_t writes = 0;
  };

  void prepare(const std::vector<Message>& messages);
  bool connect(std::string& why);
  Outcome run_connection(std::string& why);
  void pump();
  void on_write(const error_code& ec, size_t pos);
  void do_read();
  void on_read(const error_code& ec, size_t n);
  void on_ack(const protocol::AckMessage& ack);
  void arm_ack_timer();
  void finish(Outcome outcome, std::string why);

  const std::string host_;
  const uint16_t port_;
  const std::string where_;
  const TcpSenderOptions options_;
  std::shared_ptr<spdlog::logger> log_;
  asio::io_context io_;
  asio_tcp::socket socket_;
  asio::steady_timer ack_timer_;
  asio::steady_timer pace_timer_;

  // One send_all.
  std::vector<Item> items_;
  std::unordered_map<uint64_t, size_t> by_key_;
  size_t acked_count_ = 0;
  const ProgressCallback* progress_ = nullptr;
  std::optional<Clock::duration> frame_period_;
  Clock::time_point next_frame_time_{};
  SendReport report_;
  // Thrown by the progress callback or encode(), rethrown by send_all.
  std::exception_ptr pending_error_;

  // One connection.
  std::vector<size_t> queue_;  // positions to write, in order
  size_t next_ = 0;            // queue_[next_] is written next
  std::unordered_map<size_t, size_t> in_flight_;  // position -> bytes
  size_t in_flight_bytes_ = 0;
  std::vector<uint8_t> write_buf_;
  std::vector<uint8_t> read_buf_ = std::vector<uint8_t>(64 << 10);
  std::optional<protocol::Decoder> decoder_;
  bool writing_ = false;
  bool pacing_ = false;
  bool finished_ = false;
  Outcome outcome_ = Outcome::lost;
  std::string why_;
};

void TcpSender::Impl::prepare(const std::vector<Message>& messages) {
  if (messages.empty())
    throw std::invalid_argument(
        "send_all: no messages; give a scan: SCAN_HEADER, frames, "
        "END_OF_SCAN");
  if (!std::holds_alternative<protocol::ScanHeaderMessage>(messages[0]))
    throw std::invalid_argument(
        "send_all: the first message is " + describe(messages[0]) +
        "; a scan starts with SCAN_HEADER (it is resent on every connection)");
  items_.assign(messages.size(), Item{});
  by_key_.clear();
  bool seen_end = false;
  for (size_t i = 0; i < messages.size(); ++i) {
    const Message& m = messages[i];
    const MessageType type = protocol::message_type(m);
    if (type == MessageType::ack || type == MessageType::error)
      throw std::invalid_argument("send_all: message " + std::to_string(i) +
                                  " is " + describe(m) +
                                  ", which only a server sends; give scan "
                                  "messages only");
    if (i > 0 && type == MessageType::scan_header)
      throw std::invalid_argument(
          "send_all: message " + std::to_string(i) +
          " is a second SCAN_HEADER; send one scan per send_all");
    if (type == MessageType::end_of_scan) {
      if (seen_end)
        throw std::invalid_argument(
            "send_all: message " + std::to_string(i) +
            " is a second END_OF_SCAN; a scan has one");
      seen_end = true;
    }
    if (!by_key_.emplace(message_key(m), i).second)
      throw std::invalid_argument(
          "send_all: message " + std::to_string(i) + " (" + describe(m) +
          ") repeats the kind and index of message " +
          std::to_string(by_key_[message_key(m)]) +
          "; ACKs could not tell them apart: give each frame its own index");
    items_[i].message = &m;
  }
  acked_count_ = 0;
}

SendReport TcpSender::Impl::send_all(const std::vector<Message>& messages,
                                     const ProgressCallback& progress,
                                     std::optional<double> frames_per_second) {
  if (frames_per_second && !(*frames_per_second > 0))
    throw std::invalid_argument(
        "send_all: frames_per_second is " +
        std::to_string(*frames_per_second) +
        "; give a positive rate or none for as fast as possible");
  prepare(messages);
  const auto start = Clock::now();
  report_ = SendReport{};
  report_.messages = messages.size();
  progress_ = &progress;
  pending_error_ = nullptr;
  frame_period_.reset();
  if (frames_per_second)
    frame_period_ = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(1.0 / *frames_per_second));
  next_frame_time_ = Clock::now();
  log_->info("sending {} messages to {}", messages.size(), where_);

  size_t failures = 0;
  auto backoff = options_.initial_backoff;
  auto last_progress = start;
  for (;;) {
    std::string why;
    if (connect(why)) {
      ++report_.connections;
      const size_t acked_before = acked_count_;
      const Outcome outcome = run_connection(why);
      if (acked_count_ > acked_before) last_progress = Clock::now();
      if (pending_error_) std::rethrow_exception(pending_error_);
      if (outcome == Outcome::done) {
        report_.elapsed = Clock::now() - start;
        log_->info("all {} messages acknowledged by {} ({} connection(s), "
                   "{} resent)",
                   messages.size(), where_, report_.connections,
                   report_.resent);
        return report_;
      }
      const std::string acked = std::to_string(acked_count_) + " of " +
                                std::to_string(items_.size()) +
                                " messages acknowledged";
      if (outcome == Outcome::server_error)
        throw SendError(SendError::Kind::server_error,
                        "server " + where_ + " refused the scan (" + acked +
                            "): " + why,
                        why);
      if (outcome == Outcome::protocol_violation)
        throw SendError(SendError::Kind::server_error,
                        "server " + where_ +
                            " broke the protocol (" + acked + "): " + why +
                            "; is a dxct live server listening there?",
                        {});
      if (acked_count_ > acked_before) {
        failures = 0;
        backoff = options_.initial_backoff;
      }
      log_->warn("connection to {} lost ({}) with {}; reconnecting", where_,
                 why, acked);
    } else {
      log_->warn("cannot connect to {}: {}", where_, why);
    }
    const bool within_retry_window =
        report_.connections > 0 && Clock::now() - last_progress < options_.retry_for;
    if (++failures >= options_.max_attempts && !within_retry_window)
      throw SendError(
          SendError::Kind::unreachable,
          "could not deliver the scan to " + where_ + ": " +
              std::to_string(failures) +
              " connection attempts in a row failed without a new ACK (last: " +
              why + "; " + std::to_string(acked_count_) + " of " +
              std::to_string(items_.size()) +
              " messages acknowledged); is dxct live running and listening "
              "there?",
          {});
    std::this_thread::sleep_for(backoff);
    backoff = std::min(backoff * 2, options_.max_backoff);
  }
}

bool TcpSender::Impl::connect(std::string& why) {
  error_code ec;
  asio_tcp::resolver resolver(io_);
  const auto endpoints = resolver.resolve(
      host_, std::to_string(port_), asio_tcp::resolver::numeric_service, ec);
  if (ec) {
    why = "host '" + host_ + "' does not resolve: " + ec.message();
    return false;
  }
  error_code connect_ec = asio::error::would_block;
  bool timed_out = false;
  io_.restart();
  asio::async_connect(socket_, endpoints,
                      [&](const error_code& e, const asio_tcp::endpoint&) {
                        connect_ec = e;
                        ack_timer_.cancel();
                      });
  ack_timer_.expires_after(options_.connect_timeout);
  ack_timer_.async_wait([&](const error_code& e) {
    if (e) return;
    timed_out = true;
    error_code ignored;
    socket_.close(ignored);
  });
  io_.run();
  if (timed_out) {
    why = "no answer within " +
          std::to_string(options_.connect_timeout.count()) + " ms";
    socket_.close(ec);
    return false;
  }
  if (connect_ec) {
    why = connect_ec.message();
    socket_.close(ec);
    return false;
  }
  socket_.set_option(asio_tcp::no_delay(true), ec);
  log_->info("connected to {}", where_);
  return true;
}

TcpSender::Impl::Outcome TcpSender::Impl::run_connection(std::string& why) {
  queue_.clear();
  queue_.push_back(0);  // SCAN_HEADER first on every connection
  for (size_t i = 1; i < items_.size(); ++i)
    if (!items_[i].acked) queue_.push_back(i);
  next_ = 0;
  in_flight_.clear();
  in_flight_bytes_ = 0;
  decoder_.emplace();
  writing_ = pacing_ = finished_ = false;
  outcome_ = Outcome::lost;
  why_.clear();

  io_.restart();
  do_read();
  pump();
  io_.run();

  error_code ec;
  socket_.close(ec);
  write_buf_.clear();
  write_buf_.shrink_to_fit();
  why = why_;
  return outcome_;
}

void TcpSender::Impl::pump() {
  while (!finished_ && !writing_ && !pacing_ && next_ < queue_.size()) {
    if (!in_flight_.empty() && in_flight_bytes_ >= options_.max_unacked_bytes)
      return;  // window full: on_ack() pumps again
    const size_t pos = queue_[next_];
    Item& item = items_[pos];
    if (item.acked && pos != 0) {  // acknowledged meanwhile
      ++next_;
      continue;
    }
    if (frame_period_ && is_frame(*item.message)) {
      const auto now = Clock::now();
      if (now < next_frame_time_) {
        pacing_ = true;
        pace_timer_.expires_at(next_frame_time_);
        pace_timer_.async_wait([this](const error_code& ec) {
          pacing_ = false;
          if (!ec) pump();
        });
        return;
      }
      next_frame_time_ = std::max(now - *frame_period_, next_frame_time_) +
                         *frame_period_;
    }
    try {
      write_buf_ = protocol::encode(*item.message);
    } catch (...) {  // std::invalid_argument: the caller's message is invalid
      pending_error_ = std::current_exception();
      finish(Outcome::lost, "message " + std::to_string(pos) + " is invalid");
      return;
    }
    if (in_flight_.empty()) arm_ack_timer();
    in_flight_[pos] = write_buf_.size();
    in_flight_bytes_ += write_buf_.size();
    if (item.writes++ > 0) ++report_.resent;
    ++report_.writes;
    ++next_;
    writing_ = true;
    asio::async_write(socket_, asio::buffer(write_buf_),
                      [this, pos](const error_code& ec, size_t n) {
                        report_.bytes_sent += n;
                        on_write(ec, pos);
                      });
  }
}

void TcpSender::Impl::on_write(const error_code& ec, size_t pos) {
  writing_ = false;
  if (finished_) return;
  if (ec) {
    // The server may have closed after an ERROR that is still to be read:
    // stop writing and let the read side report how the connection ended
    // (or the ACK timer, if it never does).
    log_->debug("write of {} to {} failed: {}", describe(*items_[pos].message),
                where_, ec.message());
    error_code ignored;
    socket_.shutdown(asio_tcp::socket::shutdown_send, ignored);
    next_ = queue_.size();
    return;
  }
  if (log_->should_log(spdlog::level::debug))
    log_->debug("sent {}", describe(*items_[pos].message));
  pump();
}

void TcpSender::Impl::do_read() {
  socket_.async_read_some(
      asio::buffer(read_buf_),
      [this](const error_code& ec, size_t n) { on_read(ec, n); });
}

void TcpSender::Impl::on_read(const error_code& ec, size_t n) {
  if (finished_) return;
  if (ec) {
    finish(Outcome::lost, ec == asio::error::eof
                              ? "the server closed the connection"
                              : ec.message());
    return;
  }
  decoder_->feed(read_buf_.data(), n);
  for (;;) {
    std::error_code pec;
    std::optional<Message> message = decoder_->next(pec);
    if (pec) {
      finish(Outcome::protocol_violation,
             std::string("it sent bytes that are not a valid message: ") +
                 (decoder_->error() ? decoder_->error()->what()
                                    : pec.message()));
      return;
    }
    if (!message) break;
    if (const auto* ack = std::get_if<protocol::AckMessage>(&*message)) {
      on_ack(*ack);
    } else if (const auto* e = std::get_if<protocol::ErrorMessage>(&*message)) {
      // With the retry flag the refusal is transient: reconnect and resend.
      if (e->retry) {
        finish(Outcome::lost, "the server asked to reconnect: " + e->reason);
      } else {
        finish(Outcome::server_error, e->reason);
      }
    } else {
      finish(Outcome::protocol_violation,
             "it sent " + describe(*message) + ", which only a client sends");
    }
    if (finished_) return;
  }
  do_read();
  pump();
}

void TcpSender::Impl::on_ack(const protocol::AckMessage& ack) {
  const auto it = by_key_.find(ack_key(ack.acked, ack.index));
  if (it == by_key_.end()) {
    log_->warn("{} acknowledged {} {}, which this scan does not have; "
               "ignored",
               where_, protocol::to_string(ack.acked), ack.index);
    return;
  }
  const size_t pos = it->second;
  const auto flight = in_flight_.find(pos);
  if (flight != in_flight_.end()) {
    in_flight_bytes_ -= flight->second;
    in_flight_.erase(flight);
  }
  if (!in_flight_.empty()) arm_ack_timer();
  Item& item = items_[pos];
  if (item.acked) return;  // SCAN_HEADER on a reconnect, or a duplicate
  item.acked = true;
  ++acked_count_;
  if (*progress_) {
    try {
      (*progress_)(SendProgress{acked_count_, items_.size(), item.message});
    } catch (...) {
      pending_error_ = std::current_exception();
      finish(Outcome::lost, "the progress callback threw");
      return;
    }
  }
  if (acked_count_ == items_.size()) finish(Outcome::done, {});
}

void TcpSender::Impl::arm_ack_timer() {
  ack_timer_.expires_after(options_.ack_timeout);
  ack_timer_.async_wait([this](const error_code& ec) {
    if (ec || finished_ || in_flight_.empty()) return;
    if (ack_timer_.expiry() > Clock::now()) return;  // re-armed
    finish(Outcome::lost,
           "no ACK for " + std::to_string(options_.ack_timeout.count()) +
               " ms with " + std::to_string(in_flight_.size()) +
               " message(s) unacknowledged");
  });
}

void TcpSender::Impl::finish(Outcome outcome, std::string why) {
  if (finished_) return;
  finished_ = true;
  outcome_ = outcome;
  why_ = std::move(why);
  error_code ec;
  if (outcome == Outcome::done)
    socket_.shutdown(asio_tcp::socket::shutdown_both, ec);
  socket_.close(ec);  // pending operations complete with operation_aborted
  ack_timer_.cancel();
  pace_timer_.cancel();
}

TcpSender::TcpSender(std::string host, uint16_t port, TcpSenderOptions options)
    : host_(std::move(host)),
      port_(port),
      impl_(std::make_unique<Impl>(host_, port_, options)) {}

TcpSender::~TcpSender() = default;

SendReport TcpSender::send_all(const std::vector<Message>& messages,
                               const ProgressCallback& progress,
                               std::optional<double> frames_per_second) {
  return impl_->send_all(messages, progress, frames_per_second);
}

}  // namespace dxct::acquisition::tcp
