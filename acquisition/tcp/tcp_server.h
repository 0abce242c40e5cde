// The TCP server of `dxct live` (docs/protocol.md): accepts scanner
// connections, decodes their messages and hands them to a MessageSink
// (frame_sink.h), answering ACK once the sink has stored a message or ERROR
// (then closing that connection) when it is refused.
//
//   MemorySink sink;                       // or the scan store
//   TcpServer server(sink, {/*host*/ "127.0.0.1", /*port*/ 0});
//   server.start();                        // binds; throws naming host:port
//   connect_to(server.port());
//   ...
//   server.stop();                         // also done by the destructor
//
// Per connection: the first message must be SCAN_HEADER; then DARK, FLAT and
// PROJECTION frames in any order and END_OF_SCAN (after which a new
// SCAN_HEADER may start another scan on the same connection). Each is passed
// to the sink and acknowledged when stored. Refused, with an ERROR naming the
// reason and the connection closed (other connections are not affected):
// bytes the decoder rejects (ProtocolError: bad magic, over a DecoderLimits
// limit, CRC mismatch...), a frame or END_OF_SCAN before SCAN_HEADER, an ACK
// or ERROR sent by a client, a message the sink refuses, a connection beyond
// max_connections, and a connection silent for idle_timeout. A peer that
// disconnects mid-message loses only that partial message (logged); it was
// never acknowledged.
//
// Threading: start() runs one io_context on one thread owned by the server;
// all network work and every sink call happen there. start(), stop() and the
// destructor are called from the owning thread, not concurrently; port() and
// stats() from any thread. stop() closes the listening socket and every
// connection and joins the thread; it waits for a sink call in progress, and
// no ACK is sent once stop() has begun.
//
// Tests: tests/acquisition/test_tcp_server.cpp.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include "acquisition/protocol/decoder.h"
#include "acquisition/tcp/frame_sink.h"

namespace dxct::acquisition::tcp {

struct TcpServerOptions {
  // Address to listen on: loopback unless told otherwise ("0.0.0.0" or a
  // NIC's address to accept scanners from the network).
  std::string host = "127.0.0.1";
  uint16_t port = 0;  // 0: an ephemeral port, see TcpServer::port()
  protocol::DecoderLimits limits;
  // Connections served at once; more are answered ERROR and closed.
  size_t max_connections = 8;
  // A connection that sends nothing for this long is closed with ERROR.
  std::chrono::milliseconds idle_timeout{60'000};
  // After an ERROR, how long the server waits for the peer to close before
  // closing itself (so the peer can read the ERROR before a reset).
  std::chrono::milliseconds error_linger{1'000};
  // Frames of one connection handed to the sink and not yet stored: the
  // server reads on while a sink stores frames on other threads
  // (MessageSink::on_frame_async) and pauses the connection at this many.
  size_t max_frames_in_flight = 16;
};
// Throws std::invalid_argument naming a bad option and the fix.
void validate(const TcpServerOptions& options);

// Counters since start(), for logs, the monitor and tests.
struct TcpServerStats {
  uint64_t connections_accepted = 0;  // including those refused as busy
  uint64_t connections_open = 0;
  uint64_t messages_stored = 0;       // acknowledged (duplicates included)
  uint64_t messages_refused = 0;      // by the sink or as out of place
  uint64_t protocol_errors = 0;       // connections closed for bad bytes
  uint64_t partial_messages_dropped = 0;  // disconnects mid-message
  uint64_t bytes_received = 0;
};

class TcpServer {
 public:
  // `sink` must outlive the server.
  TcpServer(MessageSink& sink, TcpServerOptions options);
  ~TcpServer();  // stop()
  TcpServer(const TcpServer&) = delete;
  TcpServer& operator=(const TcpServer&) = delete;

  // Binds host:port, listens and starts the network thread. Throws
  // std::runtime_error naming host:port and the system's reason when the
  // address cannot be bound (in use, not local...), std::logic_error when
  // already started.
  void start();
  // Closes the listener and every connection and joins the thread. Idempotent.
  // Rethrows an exception that escaped the network thread (none is expected:
  // sink exceptions are caught and turned into ERRORs).
  void stop();

  bool running() const;
  // The bound port (the ephemeral one when options.port was 0); 0 before
  // start().
  uint16_t port() const;
  const TcpServerOptions& options() const;
  TcpServerStats stats() const;

 private:
  class Impl;
  friend class Connection;  // tcp_server.cpp: one client connection
  std::unique_ptr<Impl> impl_;
};

}  // namespace dxct::acquisition::tcp
