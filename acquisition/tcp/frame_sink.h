// Where the TCP server (tcp_server.h) hands the messages it decodes: the
// storage side of the live pipeline implements MessageSink (the scan store),
// tests use MemorySink (memory_sink.h).
//
// Contract (docs/protocol.md, "A session"):
// * The server acknowledges a message only after its sink call returned
//   SinkResult::stored(). A sink must therefore have stored the message
//   durably (for a frame: written to the scan store and synced) before it
//   returns stored(); returning early would let a server crash lose a frame
//   that the client has already dropped.
// * SinkResult::refused(reason) makes the server send ERROR with that reason
//   and close the connection; nothing is acknowledged. SinkResult::
//   retry_later(reason) does the same with the ERROR's retry flag set, for a
//   refusal that a resend on a new connection may get past. Use it for a scan
//   header that does not validate, a full or unwritable store ("disk full:
//   /data/scan has 0 bytes free; free space or choose another --out"), ...
//   The reason is sent to the client as is: name the value and the fix.
// * A sink that throws is treated like refused(what()) and logged as an error.
// * Duplicates are normal: after a reconnect a client resends every message
//   that it did not see acknowledged, so the same frame (kind, index) or scan
//   header may arrive again, on another connection. A sink must treat them
//   idempotently (store once, return stored() again).
// * Order: on one connection the sink sees that connection's messages in the
//   order they were sent, SCAN_HEADER first (the server refuses a frame that
//   comes before it). Frames may come in any kind and index order.
//
// * Frames may be stored concurrently: the server hands each frame to
//   on_frame_async, which may store it on another thread and call `done`
//   later; the server goes on reading and handing over further frames (up to
//   TcpServerOptions::max_frames_in_flight per connection), acknowledges each
//   frame when its `done` comes, in whatever order, and hands over a
//   connection's SCAN_HEADER or END_OF_SCAN only once every frame before it
//   on that connection is done. The default on_frame_async stores at once
//   through on_frame.
//
// Threading: every call comes from the server's one network thread, one call
// at a time, so a sink used by a single TcpServer needs no locking of its own
// against the server (work that on_frame_async moves to other threads must
// lock what it shares). Whatever the sink shares with other threads (a queue to
// the preprocessing stage, counters read by a monitor) it must protect
// itself. A slow call delays every connection of that server (the network
// thread waits for it); the sink should not block indefinitely, because
// TcpServer::stop() waits for the running call to return.
//
// Tests: tests/acquisition/test_tcp_server.cpp.
#pragma once

#include <cstdint>
#include <exception>
#include <functional>
#include <string>
#include <utility>

#include "acquisition/protocol/messages.h"

namespace dxct::acquisition::tcp {

// What a sink did with a message.
class SinkResult {
 public:
  // Stored (and synced): the server sends ACK.
  static SinkResult stored() { return SinkResult(true, {}, false); }
  // Not stored: the server sends ERROR with `reason` and closes the
  // connection. An empty reason is replaced by a generic one.
  static SinkResult refused(std::string reason) {
    return SinkResult(false, std::move(reason), false);
  }
  // Not stored for now (e.g. the store is closing): the ERROR carries the
  // retry flag, so the client reconnects and resends.
  static SinkResult retry_later(std::string reason) {
    return SinkResult(false, std::move(reason), true);
  }

  bool is_stored() const { return stored_; }
  bool retry() const { return retry_; }
  const std::string& reason() const { return reason_; }

 private:
  SinkResult(bool stored, std::string reason, bool retry)
      : stored_(stored), retry_(retry), reason_(std::move(reason)) {}
  bool stored_;
  bool retry_;
  std::string reason_;
};

// Which connection a message came from: id counts connections from 1 in
// accept order (per server); peer is "127.0.0.1:53124".
struct ConnectionInfo {
  uint64_t id = 0;
  std::string peer;
};

class MessageSink {
 public:
  virtual ~MessageSink() = default;

  virtual SinkResult on_scan_header(
      const ConnectionInfo& from,
      const protocol::ScanHeaderMessage& header) = 0;
  // DARK, FLAT or PROJECTION (frame.kind).
  virtual SinkResult on_frame(const ConnectionInfo& from,
                              const protocol::FrameMessage& frame) = 0;
  // Stores `frame` now or later: `done` is called exactly once, with what
  // on_frame would have returned, from any thread (the server posts it back
  // to its network thread). A throw before `done` is answered as a refusal
  // (like a throw from on_frame); `done` must then not be called. `frame` is
  // valid during the call only: copy what is kept.
  using Completion = std::function<void(SinkResult)>;
  virtual void on_frame_async(const ConnectionInfo& from, const protocol::FrameMessage& frame,
                              Completion done) {
    done(on_frame(from, frame));
  }
  virtual SinkResult on_end_of_scan(const ConnectionInfo& from,
                                    const protocol::EndOfScanMessage& end) = 0;
  // The connection is gone (closed by the peer, refused, idle, or the server
  // stopping). Nothing to answer; the default does nothing.
  virtual void on_disconnect(const ConnectionInfo& from) { (void)from; }
};

}  // namespace dxct::acquisition::tcp
