// The live monitor's HTTP server (monitor_server.h, docs/monitor.md).
//
// Routes (GET only; anything else is 405, an unknown path 404):
//   GET /                          the page (web/static/monitor.html, embedded)
//   GET /events                    server-sent events (text/event-stream). On
//                                  connect: `hello` {rounds}, the latest
//                                  `status` (if any) and every `round`
//                                  published so far, oldest first; then each
//                                  new `round` and `status` as published, and
//                                  a `: ping` comment every 15 s.
//   GET /api/state                 {"status": {...}|null, "rounds": [...],
//                                  "latest": {...}|null} as JSON
//   GET /rounds/latest/labels.png  the latest round's labels as a colour PNG,
//       [?slice=axial|coronal|     nearest-neighbour upscaled; in 3D the
//        sagittal]                 central slice of that orientation (axial
//                                  by default)
//   GET /favicon.ico               204 (there is none)
// Round events carry the summary only (no labels); the page reloads the PNG
// with `?v=<version>` on each round. Only the latest round's labels are kept.
//
// Limits: a request header (or body) over max_request_bytes is answered 431
// (413); connections beyond max_connections are answered 503; an idle
// keep-alive connection is closed after 30 s. Each /events client has its own
// queue: a new status replaces a status still waiting there, and a client
// with more than max_queued_events waiting is closed (its browser reconnects
// and gets the history again). publish_* only takes a mutex briefly and posts
// to the network thread; it never waits on a client.
//
// Threading: one io_context on one thread owned by the server; all sockets,
// sessions and the PNG cache live on that thread.
#include "web/monitor_server.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <deque>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_set>
#include <utility>
#include <vector>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "web/monitor_page.h"

namespace dxct::web {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using nlohmann::json;

namespace {

constexpr auto kIdleTimeout = std::chrono::seconds(30);
constexpr auto kLingerTimeout = std::chrono::seconds(2);
constexpr auto kHeartbeat = std::chrono::seconds(15);
constexpr int kMaxImageSide = 512;

// The "web" logger: the one already registered (by the application), else a
// new stderr logger.
std::shared_ptr<spdlog::logger> web_logger() {
  if (auto logger = spdlog::get("web")) return logger;
  try {
    return spdlog::stderr_color_mt("web");
  } catch (const spdlog::spdlog_ex&) {
    return spdlog::get("web");  // registered by another thread in between
  }
}

std::string endpoint_text(const std::string& host, uint16_t port) {
  return host + ":" + std::to_string(port);
}

json status_json(const MonitorStatus& s) {
  return {{"frames_received", s.frames_received},
          {"frames_expected", s.frames_expected},
          {"darks", s.darks},
          {"flats", s.flats},
          {"scan_ended", s.scan_ended},
          {"invalid_pixels", s.invalid_pixels},
          {"frames_deferred", s.frames_deferred},
          {"store_ms", s.store_ms},
          {"preprocess_ms", s.preprocess_ms},
          {"queue_ms", s.queue_ms},
          {"round_ms", s.round_ms}};
}

json round_json(const MonitorRound& r, uint64_t version) {
  return {{"round", r.round},
          {"final", r.final},
          {"projections", r.projections},
          {"iterations", r.iterations},
          {"residual", r.residual},
          {"mean_confidence", r.mean_confidence},
          {"changed_voxels", r.changed_voxels},
          {"uncertain_voxels", r.uncertain_voxels},
          {"stable", r.stable},
          {"stable_since_projections", r.stable_since_projections},
          {"latency_s", r.latency_s},
          {"accuracy", r.accuracy ? json(*r.accuracy) : json(nullptr)},
          {"seconds", r.seconds},
          {"grid_refinement", r.grid_refinement},
          {"shape", r.shape},
          {"materials", r.materials},
          {"has_labels", !r.labels.empty()},
          {"version", version}};
}

std::string sse_event(std::string_view name, const json& data) {
  // dump() escapes newlines inside strings, so the data is one line.
  std::string text = "event: ";
  text.append(name);
  text += "\ndata: ";
  text += data.dump();
  text += "\n\n";
  return text;
}

enum class Slice { axial, coronal, sagittal };

// The central slice of `slice`'s orientation as a label image (CV_8U):
// axial z = nz/2 (rows y, columns x), coronal y = ny/2 (rows z, columns x),
// sagittal x = nx/2 (rows z, columns y).
cv::Mat label_slice(const MonitorRound& r, Slice slice) {
  const int64_t nz = r.shape[0], ny = r.shape[1], nx = r.shape[2];
  const auto at = [&](int64_t z, int64_t y, int64_t x) {
    return r.labels[static_cast<size_t>((z * ny + y) * nx + x)];
  };
  cv::Mat image;
  switch (slice) {
    case Slice::axial: {
      image.create(static_cast<int>(ny), static_cast<int>(nx), CV_8U);
      const int64_t z = nz / 2;
      for (int64_t y = 0; y < ny; ++y)
        for (int64_t x = 0; x < nx; ++x) image.at<uint8_t>(y, x) = at(z, y, x);
      break;
    }
    case Slice::coronal: {
      image.create(static_cast<int>(nz), static_cast<int>(nx), CV_8U);
      const int64_t y = ny / 2;
      for (int64_t z = 0; z < nz; ++z)
        for (int64_t x = 0; x < nx; ++x) image.at<uint8_t>(z, x) = at(z, y, x);
      break;
    }
    case Slice::sagittal: {
      image.create(static_cast<int>(nz), static_cast<int>(ny), CV_8U);
      const int64_t x = nx / 2;
      for (int64_t z = 0; z < nz; ++z)
        for (int64_t y = 0; y < ny; ++y) image.at<uint8_t>(z, y) = at(z, y, x);
      break;
    }
  }
  return image;
}

// Labels -> BGR through the palette, upscaled, encoded as PNG.
std::string render_png(const MonitorRound& r, Slice slice) {
  const cv::Mat labels = label_slice(r, slice);
  cv::Mat lut(1, 256, CV_8UC3);
  for (int k = 0; k < 256; ++k) {
    const auto rgb = label_colour(k);
    lut.at<cv::Vec3b>(0, k) = cv::Vec3b(rgb[2], rgb[1], rgb[0]);
  }
  cv::Mat labels3, colour;
  cv::cvtColor(labels, labels3, cv::COLOR_GRAY2BGR);
  cv::LUT(labels3, lut, colour);
  const int scale = label_image_scale(labels.rows, labels.cols);
  cv::Mat scaled;
  if (scale > 1)
    cv::resize(colour, scaled, cv::Size(), scale, scale, cv::INTER_NEAREST);
  else
    scaled = colour;
  std::vector<uint8_t> png;
  if (!cv::imencode(".png", scaled, png))
    throw std::runtime_error("OpenCV could not encode the labels as PNG");
  return std::string(png.begin(), png.end());
}

struct Target {
  std::string path;
  std::map<std::string, std::string> query;
};

// "/a/b?x=1&y" -> {"/a/b", {x: 1, y: ""}}; no percent-decoding (the routes'
// values are plain words).
Target parse_target(std::string_view target) {
  Target out;
  const auto q = target.find('?');
  out.path = std::string(target.substr(0, q));
  if (q == std::string_view::npos) return out;
  std::string_view rest = target.substr(q + 1);
  while (!rest.empty()) {
    const auto amp = rest.find('&');
    const std::string_view item = rest.substr(0, amp);
    const auto eq = item.find('=');
    if (!item.empty())
      out.query[std::string(item.substr(0, eq))] =
          eq == std::string_view::npos ? std::string() : std::string(item.substr(eq + 1));
    if (amp == std::string_view::npos) break;
    rest = rest.substr(amp + 1);
  }
  return out;
}

enum class EventKind { status, round, other };

struct Event {
  EventKind kind;
  std::shared_ptr<const std::string> text;
};

class Session;

// Everything the server owns; MonitorServer::Impl holds one.
class ServerCore {
 public:
  explicit ServerCore(MonitorOptions options)
      : options_(std::move(options)),
        log_(web_logger()),
        acceptor_(io_),
        heartbeat_(io_),
        accept_retry_(io_) {
    validate(options_);
  }

  void start();
  void stop();
  uint16_t port() const { return port_; }
  MonitorStats stats() const;
  void publish_round(const MonitorRound& round);
  void publish_status(const MonitorStatus& status);

  // Network thread only.
  void remove(const std::shared_ptr<Session>& session);
  void add_stream(const std::shared_ptr<Session>& session);
  // Header and history of a new /events client, as one string.
  std::string event_stream_start() const;
  std::string state_json() const;
  // The PNG of the latest round's `slice`, or an empty string with `why`.
  std::string latest_png(Slice slice, std::string& why);

  const MonitorOptions options_;
  std::shared_ptr<spdlog::logger> log_;
  asio::io_context io_;

  struct Counters {
    std::atomic<uint64_t> accepted{0}, open{0}, streams{0}, status_dropped{0},
        slow_closed{0}, refused{0};
  } counters_;

 private:
  void do_accept();
  void on_accept(const error_code& ec, asio_tcp::socket socket);
  void arm_heartbeat();
  void broadcast(const Event& event);

  asio_tcp::acceptor acceptor_;
  asio::steady_timer heartbeat_;
  asio::steady_timer accept_retry_;  // after a failed accept (e.g. out of descriptors)
  std::thread thread_;
  std::atomic<uint16_t> port_{0};
  bool started_ = false;  // owning thread
  bool stopped_ = false;
  std::string listen_text_;

  // Published state, guarded by state_mutex_ (publishers and network thread).
  mutable std::mutex state_mutex_;
  bool running_ = false;  // events are posted to the network thread
  std::shared_ptr<const std::string> status_event_;
  std::optional<MonitorStatus> status_;
  std::vector<json> round_summaries_;
  std::vector<std::shared_ptr<const std::string>> round_events_;
  std::shared_ptr<const MonitorRound> latest_;
  uint64_t version_ = 0;  // of latest_

  // Network thread only.
  std::unordered_set<std::shared_ptr<Session>> sessions_;
  std::unordered_set<std::shared_ptr<Session>> streams_;
  struct CachedPng {
    uint64_t version = 0;
    std::string png;
  };
  std::map<Slice, CachedPng> png_cache_;
  uint64_t next_id_ = 0;
};

// One HTTP connection; after GET /events, an event stream. Lives
// (shared_ptr) in ServerCore::sessions_ and in its pending handlers.
class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(ServerCore& server, asio_tcp::socket socket, uint64_t id)
      : server_(server), stream_(std::move(socket)), id_(id) {}

  void start() { do_read(); }

  // Answers 503 and closes (over max_connections).
  void refuse_busy() {
    respond(error_response(http::status::service_unavailable,
                           "The monitor serves at most " +
                               std::to_string(server_.options_.max_connections) +
                               " connections at once; close other tabs and reload.\n",
                           11, false));
  }

  // Closes at once (server stopping, slow client, socket error). Idempotent.
  void close_now() {
    if (closed_) return;
    closed_ = true;
    queue_.clear();
    error_code ec;
    stream_.socket().shutdown(asio_tcp::socket::shutdown_both, ec);
    stream_.close();
    server_.remove(shared_from_this());
  }

  // Event stream only: queues `event` (see the file comment for the policy).
  void push(const Event& event) {
    if (closed_ || !streaming_) return;
    if (event.kind == EventKind::status) {
      // The first entry may be in flight; a later waiting status is replaced.
      const auto first = queue_.begin() + (writing_ ? 1 : 0);
      const auto old = std::find_if(first, queue_.end(), [](const Event& e) {
        return e.kind == EventKind::status;
      });
      if (old != queue_.end()) {
        queue_.erase(old);
        ++server_.counters_.status_dropped;
      }
    }
    if (queue_.size() >= server_.options_.max_queued_events) {
      server_.log_->warn(
          "monitor client {} reads too slowly ({} events waiting); closing it",
          id_, queue_.size());
      close_now();
      ++server_.counters_.slow_closed;  // after: stats never show it closed and open
      return;
    }
    queue_.push_back(event);
    write_next();
  }

  bool idle_stream() const { return streaming_ && queue_.empty(); }

 private:
  using Response = http::response<http::string_body>;

  void do_read() {
    parser_.emplace();
    parser_->header_limit(static_cast<uint32_t>(server_.options_.max_request_bytes));
    parser_->body_limit(server_.options_.max_request_bytes);
    stream_.expires_after(kIdleTimeout);
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](const error_code& ec, size_t) {
                       self->on_read(ec);
                     });
  }

  void on_read(const error_code& ec) {
    if (closed_) return;
    if (ec == http::error::end_of_stream || ec == beast::error::timeout ||
        ec == asio::error::connection_reset || ec == asio::error::eof) {
      close_now();
      return;
    }
    if (ec == http::error::header_limit) {
      respond(error_response(http::status::request_header_fields_too_large,
                             "Request header over " +
                                 std::to_string(server_.options_.max_request_bytes) +
                                 " bytes.\n",
                             11, false));
      return;
    }
    if (ec == http::error::body_limit) {
      respond(error_response(http::status::payload_too_large,
                             "Request body over " +
                                 std::to_string(server_.options_.max_request_bytes) +
                                 " bytes; the monitor takes GET requests only.\n",
                             11, false));
      return;
    }
    if (ec) {
      if (ec == asio::error::operation_aborted) return;
      respond(error_response(http::status::bad_request,
                             "Malformed HTTP request: " + ec.message() + "\n", 11, false));
      return;
    }
    handle(parser_->release());
  }

  void handle(const http::request<http::string_body>& request) {
    const unsigned version = request.version();
    const bool keep_alive = request.keep_alive();
    if (request.method() != http::verb::get) {
      const auto method = request.method_string();
      auto response = error_response(http::status::method_not_allowed,
                                     "Method " + std::string(method.data(), method.size()) +
                                         " not allowed; the monitor answers GET only.\n",
                                     version, keep_alive);
      response.set(http::field::allow, "GET");
      respond(std::move(response));
      return;
    }
    const auto raw_target = request.target();
    const Target target = parse_target(std::string_view(raw_target.data(), raw_target.size()));
    if (target.path == "/" || target.path == "/index.html") {
      respond(ok_response(std::string(monitor_page()), "text/html; charset=utf-8",
                          version, keep_alive));
    } else if (target.path == "/events") {
      start_stream();
    } else if (target.path == "/api/state") {
      respond(ok_response(server_.state_json(), "application/json", version, keep_alive));
    } else if (target.path == "/rounds/latest/labels.png") {
      serve_png(target, version, keep_alive);
    } else if (target.path == "/favicon.ico") {
      Response response(http::status::no_content, version);  // none; keeps logs quiet
      response.keep_alive(keep_alive);
      response.prepare_payload();
      respond(std::move(response));
    } else {
      respond(error_response(http::status::not_found,
                             "No such page: " + target.path +
                                 "\nThe monitor serves /, /events, /api/state and "
                                 "/rounds/latest/labels.png[?slice=axial|coronal|sagittal].\n",
                             version, keep_alive));
    }
  }

  void serve_png(const Target& target, unsigned version, bool keep_alive) {
    Slice slice = Slice::axial;
    if (const auto it = target.query.find("slice"); it != target.query.end()) {
      if (it->second == "axial") {
        slice = Slice::axial;
      } else if (it->second == "coronal") {
        slice = Slice::coronal;
      } else if (it->second == "sagittal") {
        slice = Slice::sagittal;
      } else {
        respond(error_response(http::status::bad_request,
                               "Unknown slice '" + it->second +
                                   "'; use one of: axial, coronal, sagittal.\n",
                               version, keep_alive));
        return;
      }
    }
    std::string why;
    std::string png;
    try {
      png = server_.latest_png(slice, why);
    } catch (const std::exception& e) {
      server_.log_->error("monitor could not render labels.png: {}", e.what());
      respond(error_response(http::status::internal_server_error,
                             std::string(e.what()) + "\n", version, keep_alive));
      return;
    }
    if (png.empty()) {
      respond(error_response(http::status::not_found, why + "\n", version, keep_alive));
      return;
    }
    respond(ok_response(std::move(png), "image/png", version, keep_alive));
  }

  static Response ok_response(std::string body, const char* type, unsigned version,
                              bool keep_alive) {
    Response response(http::status::ok, version);
    response.set(http::field::server, "dxct-monitor");
    response.set(http::field::content_type, type);
    response.set(http::field::cache_control, "no-store");
    response.keep_alive(keep_alive);
    response.body() = std::move(body);
    response.prepare_payload();
    return response;
  }

  Response error_response(http::status status, std::string body, unsigned version,
                          bool keep_alive) {
    ++server_.counters_.refused;
    Response response(status, version);
    response.set(http::field::server, "dxct-monitor");
    response.set(http::field::content_type, "text/plain; charset=utf-8");
    response.keep_alive(keep_alive);
    response.body() = std::move(body);
    response.prepare_payload();
    return response;
  }

  void respond(Response response) {
    response_ = std::make_shared<Response>(std::move(response));
    stream_.expires_after(kIdleTimeout);
    http::async_write(stream_, *response_,
                      [self = shared_from_this()](const error_code& ec, size_t) {
                        self->on_written(ec);
                      });
  }

  void on_written(const error_code& ec) {
    if (closed_) return;
    const bool keep_alive = response_->keep_alive();
    response_.reset();
    if (ec) {
      close_now();
    } else if (keep_alive) {
      do_read();
    } else {
      linger();
    }
  }

  // After a response with "Connection: close": stop sending, then read and
  // discard until the peer closes (or kLingerTimeout), so unread request
  // bytes do not turn the close into a reset that loses the response.
  void linger() {
    error_code ec;
    stream_.socket().shutdown(asio_tcp::socket::shutdown_send, ec);
    stream_.expires_after(kLingerTimeout);
    discard();
  }

  // Reads and drops input until the peer closes or errs (then closes).
  void discard() {
    stream_.async_read_some(asio::buffer(discard_),
                            [self = shared_from_this()](const error_code& ec, size_t) {
                              if (self->closed_) return;
                              if (ec)
                                self->close_now();
                              else
                                self->discard();
                            });
  }

  void start_stream() {
    streaming_ = true;
    stream_.expires_never();
    server_.log_->debug("monitor client {} opened the event stream", id_);
    // The header and the history go out as one write.
    queue_.push_back({EventKind::other,
                      std::make_shared<const std::string>(server_.event_stream_start())});
    server_.add_stream(shared_from_this());
    write_next();
    // Reading only notices the browser going away; input is discarded.
    discard();
  }

  void write_next() {
    if (writing_ || closed_ || queue_.empty()) return;
    writing_ = true;
    const auto text = queue_.front().text;
    asio::async_write(stream_, asio::buffer(*text),
                      [self = shared_from_this(), text](const error_code& ec, size_t) {
                        self->on_event_written(ec);
                      });
  }

  void on_event_written(const error_code& ec) {
    writing_ = false;
    if (closed_) return;
    if (ec) {
      close_now();
      return;
    }
    queue_.pop_front();
    write_next();
  }

  ServerCore& server_;
  beast::tcp_stream stream_;
  const uint64_t id_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::shared_ptr<Response> response_;
  std::array<char, 1024> discard_{};
  std::deque<Event> queue_;
  bool streaming_ = false;
  bool writing_ = false;
  bool closed_ = false;
};

void ServerCore::start() {
  if (started_) throw std::logic_error("MonitorServer::start() called twice");
  started_ = true;
  listen_text_ = endpoint_text(options_.host, options_.port);
  error_code ec;
  const auto address = asio::ip::make_address(options_.host, ec);
  if (ec)
    throw std::runtime_error("monitor cannot listen on " + listen_text_ + ": '" +
                             options_.host + "' is not an IP address (" + ec.message() +
                             "); give e.g. 127.0.0.1 or 0.0.0.0");
  const asio_tcp::endpoint endpoint(address, options_.port);
  const auto fail = [&](const char* what) {
    throw std::runtime_error("monitor cannot listen on " + listen_text_ + ": " + what +
                             " failed: " + ec.message());
  };
  if (acceptor_.open(endpoint.protocol(), ec); ec) fail("open");
  if (acceptor_.set_option(asio::socket_base::reuse_address(true), ec); ec) fail("SO_REUSEADDR");
  if (acceptor_.bind(endpoint, ec); ec) fail("bind");
  if (acceptor_.listen(asio::socket_base::max_listen_connections, ec); ec) fail("listen");
  port_ = acceptor_.local_endpoint().port();
  listen_text_ = endpoint_text(options_.host, port_);
  {
    std::lock_guard lock(state_mutex_);
    running_ = true;
  }
  do_accept();
  arm_heartbeat();
  thread_ = std::thread([this] {
    try {
      io_.run();
    } catch (const std::exception& e) {
      // Handlers catch what they can throw; this is a bug, logged loudly.
      log_->critical("monitor network thread stopped: {}", e.what());
    }
  });
  log_->info("monitor listening on http://{}/", listen_text_);
}

void ServerCore::stop() {
  if (!thread_.joinable() || stopped_) return;
  stopped_ = true;
  {
    std::lock_guard lock(state_mutex_);
    running_ = false;
  }
  asio::post(io_, [this] {
    error_code ec;
    acceptor_.close(ec);
    heartbeat_.cancel();
    accept_retry_.cancel();
    const auto sessions = sessions_;  // close_now() erases
    for (const auto& session : sessions) session->close_now();
  });
  thread_.join();
  log_->info("monitor on {} stopped", listen_text_);
}

MonitorStats ServerCore::stats() const {
  MonitorStats s;
  s.connections_accepted = counters_.accepted;
  s.connections_open = counters_.open;
  s.event_streams_open = counters_.streams;
  s.status_events_dropped = counters_.status_dropped;
  s.slow_clients_closed = counters_.slow_closed;
  s.requests_refused = counters_.refused;
  return s;
}

void ServerCore::do_accept() {
  acceptor_.async_accept(io_, [this](const error_code& ec, asio_tcp::socket socket) {
    on_accept(ec, std::move(socket));
  });
}

void ServerCore::on_accept(const error_code& ec, asio_tcp::socket socket) {
  if (!acceptor_.is_open()) return;
  if (ec) {
    // EMFILE and the like: the connection stays queued, so accepting again
    // at once fails at once. Try again shortly rather than spin.
    log_->warn("monitor accept on {} failed: {}; retrying", listen_text_, ec.message());
    accept_retry_.expires_after(std::chrono::milliseconds(100));
    accept_retry_.async_wait([this](const error_code& wait_ec) {
      if (!wait_ec && acceptor_.is_open()) do_accept();
    });
    return;
  }
  ++counters_.accepted;
  ++counters_.open;
  const bool busy = sessions_.size() >= options_.max_connections;
  auto session = std::make_shared<Session>(*this, std::move(socket), ++next_id_);
  sessions_.insert(session);
  if (busy) {
    log_->warn("monitor refused a connection: {} open", sessions_.size() - 1);
    session->refuse_busy();
  } else {
    session->start();
  }
  do_accept();
}

void ServerCore::remove(const std::shared_ptr<Session>& session) {
  if (sessions_.erase(session) > 0) --counters_.open;
  if (streams_.erase(session) > 0) --counters_.streams;
}

void ServerCore::add_stream(const std::shared_ptr<Session>& session) {
  if (streams_.insert(session).second) ++counters_.streams;
}

void ServerCore::arm_heartbeat() {
  heartbeat_.expires_after(kHeartbeat);
  heartbeat_.async_wait([this](const error_code& ec) {
    if (ec || !acceptor_.is_open()) return;
    static const auto ping = std::make_shared<const std::string>(": ping\n\n");
    const auto streams = streams_;
    for (const auto& session : streams)
      if (session->idle_stream()) session->push({EventKind::other, ping});
    arm_heartbeat();
  });
}

void ServerCore::broadcast(const Event& event) {
  const auto streams = streams_;  // push() may close (and erase) a session
  for (const auto& session : streams) session->push(event);
}

std::string ServerCore::event_stream_start() const {
  std::string text =
      "HTTP/1.1 200 OK\r\n"
      "Server: dxct-monitor\r\n"
      "Content-Type: text/event-stream\r\n"
      "Cache-Control: no-store\r\n"
      "Connection: keep-alive\r\n"
      "X-Accel-Buffering: no\r\n"
      "\r\n"
      "retry: 1000\n\n";
  std::lock_guard lock(state_mutex_);
  text += sse_event("hello", {{"rounds", round_events_.size()}});
  if (status_event_) text += *status_event_;
  for (const auto& event : round_events_) text += *event;
  return text;
}

std::string ServerCore::state_json() const {
  std::lock_guard lock(state_mutex_);
  json state;
  state["status"] = status_ ? status_json(*status_) : json(nullptr);
  state["rounds"] = round_summaries_;
  state["latest"] = round_summaries_.empty() ? json(nullptr) : round_summaries_.back();
  return state.dump();
}

std::string ServerCore::latest_png(Slice slice, std::string& why) {
  std::shared_ptr<const MonitorRound> latest;
  uint64_t version = 0;
  {
    std::lock_guard lock(state_mutex_);
    latest = latest_;
    version = version_;
  }
  if (!latest) {
    why = "No round published yet.";
    return {};
  }
  if (latest->labels.empty()) {
    why = "Round " + std::to_string(latest->round) + " was published without labels.";
    return {};
  }
  auto& cached = png_cache_[slice];
  if (cached.png.empty() || cached.version != version) {
    cached.png = render_png(*latest, slice);
    cached.version = version;
  }
  return cached.png;
}

void ServerCore::publish_round(const MonitorRound& round) {
  const auto& shape = round.shape;
  if (shape[0] < 1 || shape[1] < 1 || shape[2] < 1)
    throw std::invalid_argument("monitor round " + std::to_string(round.round) + " shape " +
                                std::to_string(shape[0]) + "x" + std::to_string(shape[1]) +
                                "x" + std::to_string(shape[2]) +
                                " is not positive; give nz, ny, nx >= 1");
  if (round.materials < 1 || round.materials > 256)
    throw std::invalid_argument("monitor round " + std::to_string(round.round) +
                                " has materials = " + std::to_string(round.materials) +
                                "; give 1 to 256");
  const auto voxels = static_cast<size_t>(shape[0] * shape[1] * shape[2]);
  if (!round.labels.empty()) {
    if (round.labels.size() != voxels)
      throw std::invalid_argument("monitor round " + std::to_string(round.round) + " has " +
                                  std::to_string(round.labels.size()) + " labels for " +
                                  std::to_string(voxels) +
                                  " voxels (nz*ny*nx); give one label per voxel or none");
    const int top = *std::max_element(round.labels.begin(), round.labels.end());
    if (top >= round.materials)
      throw std::invalid_argument("monitor round " + std::to_string(round.round) +
                                  " has label " + std::to_string(top) + " but only " +
                                  std::to_string(round.materials) +
                                  " materials; labels must be below materials");
  }
  auto copy = std::make_shared<const MonitorRound>(round);
  std::lock_guard lock(state_mutex_);
  const uint64_t version = ++version_;
  json summary = round_json(round, version);
  auto event = std::make_shared<const std::string>(sse_event("round", summary));
  // The same round published again (e.g. as final) replaces its entry.
  if (!round_summaries_.empty() && round_summaries_.back()["round"] == round.round) {
    round_summaries_.back() = std::move(summary);
    round_events_.back() = event;
  } else {
    round_summaries_.push_back(std::move(summary));
    round_events_.push_back(event);
  }
  latest_ = std::move(copy);
  if (running_)
    asio::post(io_, [this, event] { broadcast({EventKind::round, event}); });
}

void ServerCore::publish_status(const MonitorStatus& status) {
  auto event = std::make_shared<const std::string>(sse_event("status", status_json(status)));
  std::lock_guard lock(state_mutex_);
  status_ = status;
  status_event_ = event;
  if (running_)
    asio::post(io_, [this, event] { broadcast({EventKind::status, event}); });
}

}  // namespace

void validate(const MonitorOptions& options) {
  if (options.host.empty())
    throw std::invalid_argument(
        "monitor host is empty; give an address to listen on, e.g. 127.0.0.1 "
        "(loopback) or 0.0.0.0 (every interface)");
  if (options.max_connections == 0)
    throw std::invalid_argument("monitor max_connections is 0; allow at least 1");
  if (options.max_request_bytes < 256 || options.max_request_bytes > (1u << 30))
    throw std::invalid_argument("monitor max_request_bytes is " +
                                std::to_string(options.max_request_bytes) +
                                "; give 256 to 2^30 bytes (default 8192)");
  if (options.max_queued_events < 2)
    throw std::invalid_argument("monitor max_queued_events is " +
                                std::to_string(options.max_queued_events) +
                                "; give at least 2 (default 1024)");
}

std::array<uint8_t, 3> label_colour(int label) {
  // Label 0 (usually air) black; the rest distinct, saturated hues.
  static constexpr std::array<std::array<uint8_t, 3>, 16> kPalette{{
      {0, 0, 0},       {255, 127, 14},  {44, 160, 44},   {31, 119, 180},
      {214, 39, 40},   {148, 103, 189}, {255, 0, 255},   {227, 119, 194},
      {188, 189, 34},  {23, 190, 207},  {140, 86, 75},   {255, 215, 0},
      {0, 0, 128},     {128, 0, 0},     {0, 128, 128},   {127, 127, 127},
  }};
  const int k = ((label % 16) + 16) % 16;
  return kPalette[static_cast<size_t>(k)];
}

int label_image_scale(int64_t height, int64_t width) {
  const int64_t side = std::max<int64_t>(1, std::max(height, width));
  return static_cast<int>(std::max<int64_t>(1, kMaxImageSide / side));
}

struct MonitorServer::Impl {
  explicit Impl(MonitorOptions options) : core(std::move(options)) {}
  ServerCore core;
};

MonitorServer::MonitorServer(MonitorOptions options)
    : impl_(std::make_unique<Impl>(std::move(options))) {}

MonitorServer::~MonitorServer() { stop(); }

void MonitorServer::start() { impl_->core.start(); }
void MonitorServer::stop() { impl_->core.stop(); }
uint16_t MonitorServer::port() const { return impl_->core.port(); }
MonitorStats MonitorServer::stats() const { return impl_->core.stats(); }
void MonitorServer::publish_round(const MonitorRound& round) { impl_->core.publish_round(round); }
void MonitorServer::publish_status(const MonitorStatus& status) {
  impl_->core.publish_status(status);
}

}  // namespace dxct::web
