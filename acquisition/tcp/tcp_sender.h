// The client side of the live-scan protocol (docs/protocol.md), used by
// `dxct replay` and the virtual scanner: sends a scan's messages to a
// `dxct live` server and returns once every one is acknowledged.
//
//   TcpSender sender("127.0.0.1", 5555);
//   SendReport report = sender.send_all(messages, [](const SendProgress& p) {
//     log("{}/{} acknowledged", p.acknowledged, p.total);
//   }, /*frames_per_second=*/10.0);
//
// `messages` is one scan: SCAN_HEADER first, then DARK, FLAT and PROJECTION
// frames (each kind and index at most once) and at most one END_OF_SCAN,
// sent in this order. Frames are pipelined (sent without waiting for their
// ACKs, up to max_unacked_bytes ahead) and each ACK marks its message done.
// When the connection is lost (closed, reset, or no ACK for ack_timeout),
// the sender reconnects, sends SCAN_HEADER again and resends, in order,
// every message not yet acknowledged; the server stores duplicates once.
// So a server crash loses nothing: what it acknowledged was stored, the rest
// is sent again.
//
// send_all throws SendError when the server answers ERROR (the reason is the
// server's, e.g. a malformed frame or a full disk: resending would not help;
// an ERROR with the retry flag, e.g. an idle connection closed or the server
// busy, is a lost connection instead) or when max_attempts connections in a
// row fail without any message newly acknowledged (server down, unreachable,
// or not answering) and, once a connection was made, retry_for has passed
// since the last new ACK. It throws
// std::invalid_argument for messages that do not form a scan as above
// (before connecting) and for a message that encode() refuses (when its turn
// to be sent comes: messages are encoded one at a time, not all up front).
// An exception thrown by the progress callback ends send_all and propagates.
//
// Synchronous: send_all runs in the calling thread (a private io_context,
// no thread of its own). One send_all at a time per sender.
//
// Tests: tests/acquisition/test_tcp_sender.cpp.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "acquisition/protocol/messages.h"

namespace dxct::acquisition::tcp {

struct TcpSenderOptions {
  // Connections in a row that may fail (refused, timed out, lost) before a
  // new ACK arrives; then send_all gives up. A new ACK resets the count.
  size_t max_attempts = 10;
  // Once a connection has been made, the server going away is likely a
  // restart (`dxct live` resuming its --out re-reads the stored frames
  // before it listens): send_all then goes on reconnecting until retry_for
  // has passed without a new ACK, however many attempts that takes.
  std::chrono::milliseconds retry_for{120'000};
  // Wait before reconnecting: initial_backoff, doubling per failed attempt
  // up to max_backoff.
  std::chrono::milliseconds initial_backoff{100};
  std::chrono::milliseconds max_backoff{2'000};
  std::chrono::milliseconds connect_timeout{5'000};
  // A connection with messages sent and none acknowledged for this long is
  // considered lost (the server hung or the network dropped).
  std::chrono::milliseconds ack_timeout{10'000};
  // Bytes sent ahead of their ACKs on one connection (at least one message
  // is always in flight).
  size_t max_unacked_bytes = size_t{64} << 20;
};
// Throws std::invalid_argument naming a bad option and the fix.
void validate(const TcpSenderOptions& options);

struct SendProgress {
  size_t acknowledged = 0;  // messages acknowledged so far
  size_t total = 0;         // messages given to send_all
  const protocol::Message* last = nullptr;  // the one just acknowledged
};
using ProgressCallback = std::function<void(const SendProgress&)>;

struct SendReport {
  size_t messages = 0;      // given to send_all, all acknowledged
  size_t connections = 0;   // successful connections used (1 = no reconnect)
  size_t writes = 0;        // messages written, SCAN_HEADER resends included
  size_t resent = 0;        // writes of a message already written before
  uint64_t bytes_sent = 0;
  std::chrono::duration<double> elapsed{0};
};

class SendError : public std::runtime_error {
 public:
  enum class Kind { server_error, unreachable };
  SendError(Kind kind, const std::string& what, std::string server_reason)
      : std::runtime_error(what),
        kind_(kind),
        server_reason_(std::move(server_reason)) {}
  Kind kind() const { return kind_; }
  // The ERROR reason sent by the server (server_error), else empty.
  const std::string& server_reason() const { return server_reason_; }

 private:
  Kind kind_;
  std::string server_reason_;
};

class TcpSender {
 public:
  TcpSender(std::string host, uint16_t port,
            TcpSenderOptions options = TcpSenderOptions{});
  ~TcpSender();
  TcpSender(const TcpSender&) = delete;
  TcpSender& operator=(const TcpSender&) = delete;

  // Sends `messages` until each is acknowledged (see above). frames_per_
  // second, when given (> 0), paces DARK, FLAT and PROJECTION writes to that
  // rate, as a scanner would produce them; otherwise as fast as possible.
  // `progress` is called in this thread after each newly acknowledged
  // message.
  SendReport send_all(const std::vector<protocol::Message>& messages,
                      const ProgressCallback& progress = {},
                      std::optional<double> frames_per_second = std::nullopt);

  const std::string& host() const { return host_; }
  uint16_t port() const { return port_; }

 private:
  class Impl;
  std::string host_;
  uint16_t port_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dxct::acquisition::tcp
