// The live monitor: an HTTP server (Boost.Beast) that serves one page showing
// the live segmentation (three orthogonal central slices in 3D), plots of
// residual, confidence and label changes per round, frames received, stage
// latencies and accuracy when ground truth is known. The page is updated by
// server-sent events. `dxct live --monitor HOST:PORT` runs one; the live
// pipeline calls publish_* from its own threads.
//
// Thread-safe: publish_* may be called from any thread while the server runs
// on its own thread; a slow or vanished browser never blocks a publisher.
// start(), stop() and the destructor are called from the owning thread;
// port() and stats() from any thread.
//
// Routes (docs/monitor.md): GET / (the page), GET /events (server-sent
// events: history on connect, then `round` and `status`), GET /api/state
// (the same as JSON), GET /rounds/latest/labels.png[?slice=axial|coronal|
// sagittal] (the latest labels as a colour PNG).
//
// Tests: tests/web/test_monitor_server.cpp, tests/web/test_monitor_browser.cpp.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace dxct::web {

// One refinement round's published state (also the final result, final = true).
struct MonitorRound {
  int round = 0;                  // 1-based
  bool final = false;
  int64_t projections = 0;        // projections used by this round
  int iterations = 0;             // solver iterations of this round
  double residual = 0.0;          // sum_r w_r e_r^2 of the round's labels
  double mean_confidence = 0.0;   // mean_i max_k theta_ik
  int64_t changed_voxels = 0;     // labels different from the previous round
  int64_t uncertain_voxels = 0;   // max_k theta < 0.99: could still change
  bool stable = false;            // more views stopped changing the labels...
  int64_t stable_since_projections = 0;  // ...after this many projections
  double latency_s = 0.0;         // stored -> published, worst new view
  std::optional<double> accuracy; // when the scan has a truth
  double seconds = 0.0;           // wall time of the round
  // The final round: the grid its labels were found on, refined this many
  // times per axis (1: the scan's; labels are on the scan's grid either way).
  int grid_refinement = 1;
  std::array<int64_t, 3> shape{1, 1, 1};  // nz, ny, nx
  int materials = 2;
  std::vector<uint8_t> labels;    // nz*ny*nx, label order of the scan's materials
};

// Acquisition and pipeline counters, published whenever they change.
struct MonitorStatus {
  int64_t frames_received = 0;     // projections stored (acknowledged)
  int64_t frames_expected = 0;     // 0 until the end of scan announces it
  int64_t darks = 0, flats = 0;
  bool scan_ended = false;
  int64_t invalid_pixels = 0;      // masked by preprocessing (zero, negative, saturated, NaN)
  int64_t frames_deferred = 0;     // found the queue full: read back from the store
  // Stage latencies in milliseconds (most recent frame / round).
  double store_ms = 0.0;           // receive -> synced to disk
  double preprocess_ms = 0.0;      // dark/flat/-log of one frame
  double queue_ms = 0.0;           // stored -> taken in by a round
  double round_ms = 0.0;           // one refinement round
};

struct MonitorOptions {
  std::string host = "127.0.0.1";
  uint16_t port = 0;  // 0: any free port (see port())
  // Connections served at once; more are answered 503.
  size_t max_connections = 64;
  // A request whose header (or body) is larger is answered 431 (413).
  size_t max_request_bytes = 8 << 10;
  // Events waiting to be written to one /events client. A new status event
  // replaces a status event still waiting (the oldest is dropped); a client
  // with more than this many waiting is closed (its browser reconnects and
  // receives the history again).
  size_t max_queued_events = 1024;
};
// Throws std::invalid_argument naming a bad option and the fix.
void validate(const MonitorOptions& options);

// Counters since start(), for logs and tests.
struct MonitorStats {
  uint64_t connections_accepted = 0;
  uint64_t connections_open = 0;
  uint64_t event_streams_open = 0;      // /events clients connected now
  uint64_t status_events_dropped = 0;   // replaced while waiting (slow client)
  uint64_t slow_clients_closed = 0;     // over max_queued_events
  uint64_t requests_refused = 0;        // 4xx/5xx answers
};

// The colour (R, G, B) label k is drawn with: a fixed palette of 16 distinct
// colours (label 0 black, then orange, green, ...), repeating after 16.
std::array<uint8_t, 3> label_colour(int label);
// The integer factor a height x width slice is upscaled by (nearest
// neighbour) in labels.png: the largest that keeps the longer side within
// 512 px, at least 1.
int label_image_scale(int64_t height, int64_t width);

class MonitorServer {
 public:
  explicit MonitorServer(MonitorOptions options);
  ~MonitorServer();  // stops
  MonitorServer(const MonitorServer&) = delete;
  MonitorServer& operator=(const MonitorServer&) = delete;

  void start();  // throws std::runtime_error naming the address when it cannot listen
  void stop();   // closes every connection, joins the thread
  uint16_t port() const;
  MonitorStats stats() const;

  // Throws std::invalid_argument when labels is neither empty nor
  // nz*ny*nx values below `materials`. May be called before start().
  void publish_round(const MonitorRound& round);
  void publish_status(const MonitorStatus& status);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dxct::web
