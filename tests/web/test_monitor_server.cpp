// Tests of web/monitor_server.cpp: every route read with a Beast client, the
// limits (404, 405, 431, 503), a client that never reads, and stop() with
// connections open.
#include "web/monitor_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace dxct::web {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using asio_tcp = boost::asio::ip::tcp;
using boost::system::error_code;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

using Response = http::response<http::string_body>;

asio_tcp::endpoint server_endpoint(uint16_t port) {
  return {asio::ip::make_address("127.0.0.1"), port};
}

// One request on a fresh connection, answered within `timeout` (else throws).
Response request(uint16_t port, http::verb verb, const std::string& target,
                 std::chrono::milliseconds timeout = 5s) {
  asio::io_context io;
  beast::tcp_stream stream(io);
  beast::flat_buffer buffer;
  http::request<http::string_body> req(verb, target, 11);
  req.set(http::field::host, "127.0.0.1");
  req.keep_alive(false);
  Response response;
  error_code result;
  stream.expires_after(timeout);
  stream.async_connect(server_endpoint(port), [&](const error_code& ec) {
    if (ec) {
      result = ec;
      return;
    }
    http::async_write(stream, req, [&](const error_code& ec, size_t) {
      if (ec) {
        result = ec;
        return;
      }
      http::async_read(stream, buffer, response,
                       [&](const error_code& ec, size_t) { result = ec; });
    });
  });
  io.run();
  if (result)
    throw std::runtime_error("GET " + target + " failed: " + result.message());
  return response;
}

Response get(uint16_t port, const std::string& target) {
  return request(port, http::verb::get, target);
}

struct SseEvent {
  std::string name;
  std::string data;
};

// A /events client: connects, sends the request and collects what arrives.
class EventClient {
 public:
  explicit EventClient(uint16_t port) : stream_(io_) {
    stream_.expires_after(5s);
    stream_.connect(server_endpoint(port));
    const std::string req =
        "GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: text/event-stream\r\n\r\n";
    asio::write(stream_.socket(), asio::buffer(req));
  }

  // Reads until `done(events())` or `timeout`; returns whether done.
  bool read_until(const std::function<bool(const std::vector<SseEvent>&)>& done,
                  std::chrono::milliseconds timeout = 5s) {
    const auto deadline = Clock::now() + timeout;
    while (!done(events())) {
      if (Clock::now() >= deadline || closed_) return false;
      std::array<char, 4096> chunk;
      error_code result;
      size_t n = 0;
      stream_.expires_at(deadline);
      stream_.async_read_some(asio::buffer(chunk), [&](const error_code& ec, size_t got) {
        result = ec;
        n = got;
      });
      io_.restart();
      io_.run();
      received_.append(chunk.data(), n);
      if (result) closed_ = true;
    }
    return true;
  }

  // Waits for the server to close the stream.
  bool closed_within(std::chrono::milliseconds timeout) {
    read_until([](const auto&) { return false; }, timeout);
    return closed_;
  }

  std::string header() const { return received_.substr(0, received_.find("\r\n\r\n")); }

  std::vector<SseEvent> events() const {
    std::vector<SseEvent> out;
    const auto body_start = received_.find("\r\n\r\n");
    if (body_start == std::string::npos) return out;
    size_t pos = body_start + 4;
    while (true) {
      const auto end = received_.find("\n\n", pos);
      if (end == std::string::npos) break;
      std::istringstream block(received_.substr(pos, end - pos));
      SseEvent event;
      for (std::string line; std::getline(block, line);) {
        if (line.rfind("event: ", 0) == 0) event.name = line.substr(7);
        if (line.rfind("data: ", 0) == 0) event.data = line.substr(6);
      }
      if (!event.name.empty()) out.push_back(event);
      pos = end + 2;
    }
    return out;
  }

 private:
  asio::io_context io_;
  beast::tcp_stream stream_;
  std::string received_;
  bool closed_ = false;
};

std::vector<json> rounds_in(const std::vector<SseEvent>& events) {
  std::vector<json> out;
  for (const auto& e : events)
    if (e.name == "round") out.push_back(json::parse(e.data));
  return out;
}

MonitorRound make_round(int number, std::array<int64_t, 3> shape, int materials = 3) {
  MonitorRound r;
  r.round = number;
  r.projections = 10 * number;
  r.iterations = 5;
  r.residual = 100.0 / number;
  r.mean_confidence = 0.5 + 0.01 * number;
  r.changed_voxels = 40 - number;
  r.seconds = 0.25;
  r.shape = shape;
  r.materials = materials;
  r.labels.assign(static_cast<size_t>(shape[0] * shape[1] * shape[2]), 0);
  for (size_t i = 0; i < r.labels.size(); ++i)
    r.labels[i] = static_cast<uint8_t>((i + static_cast<size_t>(number)) % materials);
  return r;
}

class MonitorServerTest : public ::testing::Test {
 protected:
  void SetUp() override { server_.start(); }
  MonitorServer server_{MonitorOptions{}};
};

TEST_F(MonitorServerTest, ServesTheEmbeddedPage) {
  const auto response = get(server_.port(), "/");
  EXPECT_EQ(response.result(), http::status::ok);
  EXPECT_EQ(response[http::field::content_type], "text/html; charset=utf-8");
  // The embedded copy is the source file, byte for byte.
  const char* source = std::getenv("DXCT_SOURCE_DIR");
  ASSERT_NE(source, nullptr) << "DXCT_SOURCE_DIR is set by ctest; run the test through ctest";
  std::ifstream file(std::string(source) + "/web/static/monitor.html", std::ios::binary);
  ASSERT_TRUE(file) << "cannot read web/static/monitor.html under " << source;
  const std::string expected((std::istreambuf_iterator<char>(file)), {});
  EXPECT_EQ(response.body(), expected);
  for (const char* id : {"id=\"round\"", "id=\"frames\"", "id=\"final\"", "id=\"labels-img\""})
    EXPECT_NE(response.body().find(id), std::string::npos) << id;
  // Self-contained: nothing fetched from elsewhere.
  for (const char* external : {"http://", "https://", "src=\"//", "href=\"//"})
    EXPECT_EQ(response.body().find(external), std::string::npos) << external;
}

TEST_F(MonitorServerTest, EventsSendTheHistoryThenNewRounds) {
  MonitorStatus status;
  status.frames_received = 12;
  status.frames_expected = 90;
  status.darks = 2;
  status.flats = 3;
  server_.publish_status(status);
  server_.publish_round(make_round(1, {1, 8, 8}));
  server_.publish_round(make_round(2, {1, 8, 8}));

  EventClient client(server_.port());
  ASSERT_TRUE(client.read_until([](const auto& e) { return rounds_in(e).size() == 2; }));
  EXPECT_NE(client.header().find("Content-Type: text/event-stream"), std::string::npos)
      << client.header();
  const auto history = client.events();
  ASSERT_GE(history.size(), 4u);
  EXPECT_EQ(history[0].name, "hello");
  EXPECT_EQ(json::parse(history[0].data)["rounds"], 2);
  EXPECT_EQ(history[1].name, "status");
  EXPECT_EQ(json::parse(history[1].data)["frames_received"], 12);
  EXPECT_EQ(json::parse(history[1].data)["frames_expected"], 90);
  auto rounds = rounds_in(history);
  EXPECT_EQ(rounds[0]["round"], 1);
  EXPECT_EQ(rounds[1]["round"], 2);
  EXPECT_EQ(rounds[1]["projections"], 20);
  EXPECT_FALSE(rounds[1].contains("labels"));  // summaries only

  auto last = make_round(3, {1, 8, 8});
  last.final = true;
  last.grid_refinement = 2;  // dxct live's final round kept the 2x grid
  server_.publish_round(last);
  ASSERT_TRUE(client.read_until([](const auto& e) { return rounds_in(e).size() == 3; }));
  rounds = rounds_in(client.events());
  EXPECT_EQ(rounds[2]["round"], 3);
  EXPECT_EQ(rounds[2]["final"], true);
  EXPECT_EQ(rounds[2]["grid_refinement"], 2);
  EXPECT_EQ(rounds[1]["grid_refinement"], 1);

  status.scan_ended = true;
  server_.publish_status(status);
  ASSERT_TRUE(client.read_until([](const auto& e) {
    return !e.empty() && e.back().name == "status" &&
           json::parse(e.back().data)["scan_ended"] == true;
  }));
  EXPECT_EQ(server_.stats().event_streams_open, 1u);
}

TEST_F(MonitorServerTest, ApiStateIsTheSameAsJson) {
  auto state = json::parse(get(server_.port(), "/api/state").body());
  EXPECT_TRUE(state["status"].is_null());
  EXPECT_TRUE(state["latest"].is_null());
  EXPECT_TRUE(state["rounds"].empty());

  MonitorStatus status;
  status.frames_received = 5;
  status.store_ms = 1.5;
  server_.publish_status(status);
  auto first = make_round(1, {2, 3, 4});
  server_.publish_round(first);
  auto second = make_round(2, {2, 3, 4});
  second.accuracy = 0.875;
  server_.publish_round(second);

  const auto response = get(server_.port(), "/api/state");
  EXPECT_EQ(response[http::field::content_type], "application/json");
  state = json::parse(response.body());
  EXPECT_EQ(state["status"]["frames_received"], 5);
  EXPECT_DOUBLE_EQ(state["status"]["store_ms"].get<double>(), 1.5);
  ASSERT_EQ(state["rounds"].size(), 2u);
  EXPECT_TRUE(state["rounds"][0]["accuracy"].is_null());
  EXPECT_DOUBLE_EQ(state["rounds"][1]["accuracy"].get<double>(), 0.875);
  EXPECT_EQ(state["latest"]["round"], 2);
  EXPECT_EQ(state["latest"]["shape"], json::array({2, 3, 4}));
  EXPECT_DOUBLE_EQ(state["latest"]["residual"].get<double>(), 50.0);
  EXPECT_EQ(state["latest"]["changed_voxels"], 38);
}

cv::Mat get_png(uint16_t port, const std::string& target) {
  const auto response = get(port, target);
  EXPECT_EQ(response.result(), http::status::ok) << target << ": " << response.body();
  EXPECT_EQ(response[http::field::content_type], "image/png");
  const std::vector<uint8_t> bytes(response.body().begin(), response.body().end());
  return cv::imdecode(bytes, cv::IMREAD_COLOR);  // BGR
}

cv::Vec3b bgr_of_label(int label) {
  const auto rgb = label_colour(label);
  return {rgb[2], rgb[1], rgb[0]};
}

TEST_F(MonitorServerTest, LabelsPngHasOneColourPerLabelUpscaled) {
  // 2D, 3 x 4: label = (y * 4 + x) % 3.
  MonitorRound r = make_round(1, {1, 3, 4});
  for (int i = 0; i < 12; ++i) r.labels[i] = static_cast<uint8_t>(i % 3);
  server_.publish_round(r);
  const int s = label_image_scale(3, 4);
  EXPECT_EQ(s, 128);
  const cv::Mat image = get_png(server_.port(), "/rounds/latest/labels.png");
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.rows, 3 * s);
  EXPECT_EQ(image.cols, 4 * s);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 4; ++x) {
      const cv::Vec3b expected = bgr_of_label((y * 4 + x) % 3);
      // Every corner and the centre of the upscaled cell.
      for (const auto& [py, px] : {std::pair{y * s, x * s}, std::pair{y * s + s - 1, x * s + s - 1},
                                   std::pair{y * s + s / 2, x * s + s / 2}})
        EXPECT_EQ(image.at<cv::Vec3b>(py, px), expected) << "cell y=" << y << " x=" << x;
    }
  // The colours are distinct.
  for (int a = 0; a < 16; ++a)
    for (int b = a + 1; b < 16; ++b) EXPECT_NE(label_colour(a), label_colour(b));
}

TEST_F(MonitorServerTest, LabelsPngOfA3dRoundHasThreeCentralSlices) {
  const int64_t nz = 4, ny = 5, nx = 6;
  MonitorRound r = make_round(1, {nz, ny, nx}, 8);
  // label(z, y, x): z where y and x are central, else y on the axial slice...
  // simply z + y + x mod 8, checked at each slice's own coordinates.
  const auto label = [](int64_t z, int64_t y, int64_t x) { return (z + 2 * y + 3 * x) % 8; };
  for (int64_t z = 0; z < nz; ++z)
    for (int64_t y = 0; y < ny; ++y)
      for (int64_t x = 0; x < nx; ++x)
        r.labels[static_cast<size_t>((z * ny + y) * nx + x)] = static_cast<uint8_t>(label(z, y, x));
  server_.publish_round(r);

  struct Case {
    const char* slice;
    int64_t rows, cols;
    std::function<int64_t(int64_t, int64_t)> at;
  };
  const Case cases[] = {
      {"axial", ny, nx, [&](int64_t row, int64_t col) { return label(nz / 2, row, col); }},
      {"coronal", nz, nx, [&](int64_t row, int64_t col) { return label(row, ny / 2, col); }},
      {"sagittal", nz, ny, [&](int64_t row, int64_t col) { return label(row, col, nx / 2); }},
  };
  for (const auto& c : cases) {
    const cv::Mat image =
        get_png(server_.port(), std::string("/rounds/latest/labels.png?slice=") + c.slice + "&v=1");
    ASSERT_FALSE(image.empty()) << c.slice;
    const int s = label_image_scale(c.rows, c.cols);
    EXPECT_EQ(image.rows, c.rows * s) << c.slice;
    EXPECT_EQ(image.cols, c.cols * s) << c.slice;
    for (int64_t row = 0; row < c.rows; ++row)
      for (int64_t col = 0; col < c.cols; ++col)
        EXPECT_EQ(image.at<cv::Vec3b>(static_cast<int>(row * s + s / 2),
                                      static_cast<int>(col * s + s / 2)),
                  bgr_of_label(static_cast<int>(c.at(row, col))))
            << c.slice << " row " << row << " col " << col;
  }
  // No slice: the axial one.
  const cv::Mat plain = get_png(server_.port(), "/rounds/latest/labels.png");
  EXPECT_EQ(plain.rows, ny * label_image_scale(ny, nx));
}

TEST_F(MonitorServerTest, UnknownPathsAndMissingImagesAre404WithAReason) {
  auto response = get(server_.port(), "/rounds/latest/labels.png");
  EXPECT_EQ(response.result(), http::status::not_found);
  EXPECT_NE(response.body().find("No round published yet"), std::string::npos);

  response = get(server_.port(), "/nothing/here");
  EXPECT_EQ(response.result(), http::status::not_found);
  EXPECT_NE(response.body().find("/nothing/here"), std::string::npos) << response.body();
  EXPECT_NE(response.body().find("/api/state"), std::string::npos) << response.body();

  server_.publish_round(make_round(1, {1, 4, 4}));
  response = get(server_.port(), "/rounds/latest/labels.png?slice=oblique");
  EXPECT_EQ(response.result(), http::status::bad_request);
  EXPECT_NE(response.body().find("axial, coronal, sagittal"), std::string::npos);
}

TEST_F(MonitorServerTest, NonGetIs405) {
  for (const auto verb : {http::verb::post, http::verb::put, http::verb::delete_}) {
    const auto response = request(server_.port(), verb, "/");
    EXPECT_EQ(response.result(), http::status::method_not_allowed);
    EXPECT_EQ(response[http::field::allow], "GET");
    EXPECT_NE(response.body().find("GET only"), std::string::npos);
  }
}

// Sends `text` on a raw connection and returns all that comes back until the
// server closes (or 5 s).
std::string raw_exchange(uint16_t port, const std::string& text) {
  asio::io_context io;
  beast::tcp_stream stream(io);
  stream.expires_after(5s);
  stream.connect(server_endpoint(port));
  std::string received;
  std::array<char, 4096> chunk;
  std::function<void()> read_more = [&] {
    stream.async_read_some(asio::buffer(chunk), [&](const error_code& ec, size_t n) {
      received.append(chunk.data(), n);
      if (!ec) read_more();
    });
  };
  asio::async_write(stream, asio::buffer(text), [&](const error_code&, size_t) {});
  read_more();
  io.run();
  return received;
}

TEST_F(MonitorServerTest, OversizedRequestIsRefused) {
  const std::string big_header = "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Padding: " +
                                 std::string(64 << 10, 'a') + "\r\n\r\n";
  const std::string answer = raw_exchange(server_.port(), big_header);
  EXPECT_EQ(answer.rfind("HTTP/1.1 431", 0), 0u) << answer.substr(0, 200);

  const std::string big_body = "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100000\r\n\r\n" +
                               std::string(100000, 'b');
  EXPECT_EQ(raw_exchange(server_.port(), big_body).rfind("HTTP/1.1 413", 0), 0u);

  const std::string garbage = "this is not HTTP\r\n\r\n";
  EXPECT_EQ(raw_exchange(server_.port(), garbage).rfind("HTTP/1.1 400", 0), 0u);
  // The server still answers.
  EXPECT_EQ(get(server_.port(), "/api/state").result(), http::status::ok);
}

TEST(MonitorServer, ConnectionsBeyondTheLimitGet503) {
  MonitorOptions options;
  options.max_connections = 1;
  MonitorServer server(options);
  server.start();
  EventClient first(server.port());
  ASSERT_TRUE(first.read_until([](const auto& e) { return !e.empty(); }));
  const auto response = get(server.port(), "/");
  EXPECT_EQ(response.result(), http::status::service_unavailable);
  EXPECT_NE(response.body().find("at most 1"), std::string::npos);
}

// Out of file descriptors, an accept fails while the connection stays
// queued: the server waits before trying again instead of spinning on the
// failing accept (which took a whole core).
TEST(MonitorServer, AcceptFailuresDoNotSpin) {
  MonitorServer server(MonitorOptions{});
  server.start();
  const uint16_t port = server.port();
  rlimit before{};
  ASSERT_EQ(::getrlimit(RLIMIT_NOFILE, &before), 0);
  size_t open_fds = 0;
  for (const auto& entry : std::filesystem::directory_iterator("/proc/self/fd")) {
    (void)entry;
    ++open_fds;
  }
  rlimit low = before;
  low.rlim_cur = open_fds + 2;  // room for two accepted connections
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &low), 0);
  // The clients live in a child process, whose descriptors do not count here.
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::setrlimit(RLIMIT_NOFILE, &before);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(port);
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    for (int i = 0; i < 8; ++i) {
      const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
      if (fd >= 0) ::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address);
    }
    ::sleep(3);
    ::_exit(0);
  }
  std::this_thread::sleep_for(500ms);  // the accepts have failed by now
  rusage start{}, end{};
  ::getrusage(RUSAGE_SELF, &start);
  std::this_thread::sleep_for(1s);
  ::getrusage(RUSAGE_SELF, &end);
  ::setrlimit(RLIMIT_NOFILE, &before);
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  const auto seconds = [](const timeval& t) { return t.tv_sec + 1e-6 * t.tv_usec; };
  const double cpu = seconds(end.ru_utime) - seconds(start.ru_utime) + seconds(end.ru_stime) -
                     seconds(start.ru_stime);
  EXPECT_LT(cpu, 0.3) << "CPU seconds used in 1 s of failing accepts";
  EXPECT_GE(server.stats().connections_accepted, 1u);
  server.stop();
}

TEST_F(MonitorServerTest, AClientThatNeverReadsDoesNotBlockPublishing) {
  // A small receive buffer so the server's writes stall soon.
  asio::io_context io;
  asio_tcp::socket stuck(io);
  stuck.open(asio_tcp::v4());
  stuck.set_option(asio::socket_base::receive_buffer_size(4096));
  stuck.connect(server_endpoint(server_.port()));
  asio::write(stuck, asio::buffer(std::string("GET /events HTTP/1.1\r\nHost: x\r\n\r\n")));
  const auto wait_start = Clock::now();
  while (server_.stats().event_streams_open == 0 && Clock::now() - wait_start < 5s)
    std::this_thread::sleep_for(5ms);
  ASSERT_EQ(server_.stats().event_streams_open, 1u);

  const auto start = Clock::now();
  MonitorStatus status;
  for (int i = 1; i <= 100; ++i) {
    server_.publish_round(make_round(i, {64, 64, 64}));  // 256 KiB of labels each
    for (int k = 0; k < 200; ++k) {
      ++status.frames_received;
      server_.publish_status(status);
    }
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_LT(seconds, 5.0) << "publishing 100 rounds and 20000 statuses took " << seconds << " s";

  // Other clients are still served, with the latest state.
  const auto t0 = Clock::now();
  const auto state = json::parse(get(server_.port(), "/api/state").body());
  EXPECT_LT(Clock::now() - t0, 2s);
  EXPECT_EQ(state["latest"]["round"], 100);
  EXPECT_EQ(state["status"]["frames_received"], 20000);
  EXPECT_EQ(state["rounds"].size(), 100u);
  // The stuck client's waiting statuses were replaced, not piled up.
  EXPECT_GT(server_.stats().status_events_dropped, 0u);
  // A new client gets the whole history at once.
  EventClient late(server_.port());
  EXPECT_TRUE(late.read_until([](const auto& e) { return rounds_in(e).size() == 100; }));
}

TEST(MonitorServer, ASlowClientOverTheQueueBoundIsClosed) {
  MonitorOptions options;
  options.max_queued_events = 4;
  MonitorServer server(options);
  server.start();
  asio::io_context io;
  asio_tcp::socket stuck(io);
  stuck.open(asio_tcp::v4());
  stuck.set_option(asio::socket_base::receive_buffer_size(4096));
  stuck.connect(server_endpoint(server.port()));
  asio::write(stuck, asio::buffer(std::string("GET /events HTTP/1.1\r\nHost: x\r\n\r\n")));
  const auto open_start = Clock::now();
  while (server.stats().event_streams_open == 0 && Clock::now() - open_start < 5s)
    std::this_thread::sleep_for(5ms);
  ASSERT_EQ(server.stats().event_streams_open, 1u);
  // Round events are never dropped; enough of them stall the socket and then
  // overflow the queue.
  const auto start = Clock::now();
  for (int i = 1; i <= 20000 && server.stats().slow_clients_closed == 0; ++i) {
    server.publish_round(make_round(i, {1, 1, 1}, 1));
    if (i % 1000 == 0) std::this_thread::sleep_for(10ms);  // let the network thread work
  }
  EXPECT_LT(Clock::now() - start, 10s);
  const auto wait_start = Clock::now();
  while (server.stats().slow_clients_closed == 0 && Clock::now() - wait_start < 5s)
    std::this_thread::sleep_for(5ms);
  EXPECT_EQ(server.stats().slow_clients_closed, 1u);
  EXPECT_EQ(server.stats().event_streams_open, 0u);
}

TEST(MonitorServer, StopWithOpenConnectionsReturnsPromptly) {
  auto server = std::make_unique<MonitorServer>(MonitorOptions{});
  server->start();
  server->publish_round(make_round(1, {1, 8, 8}));
  EventClient reader(server->port());
  ASSERT_TRUE(reader.read_until([](const auto& e) { return rounds_in(e).size() == 1; }));
  // One client that never reads, one that sent half a request.
  asio::io_context io;
  asio_tcp::socket stuck(io), half(io);
  stuck.connect(server_endpoint(server->port()));
  asio::write(stuck, asio::buffer(std::string("GET /events HTTP/1.1\r\nHost: x\r\n\r\n")));
  half.connect(server_endpoint(server->port()));
  asio::write(half, asio::buffer(std::string("GET / HTTP/1.1\r\nHo")));
  std::this_thread::sleep_for(50ms);

  const auto start = Clock::now();
  server->stop();
  EXPECT_LT(Clock::now() - start, 1s);
  EXPECT_TRUE(reader.closed_within(2s));
  server->stop();  // idempotent
  const auto destroy_start = Clock::now();
  server.reset();
  EXPECT_LT(Clock::now() - destroy_start, 1s);
}

TEST(MonitorServer, ContractViolationsAreRefusedWithTheFix) {
  MonitorServer server(MonitorOptions{});
  MonitorRound r = make_round(1, {1, 4, 4});
  r.labels.resize(15);
  try {
    server.publish_round(r);
    FAIL() << "15 labels for 16 voxels were accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("15 labels for 16 voxels"), std::string::npos) << e.what();
  }
  r = make_round(1, {1, 4, 4}, 2);
  r.labels[3] = 2;
  EXPECT_THROW(server.publish_round(r), std::invalid_argument);
  r.labels.clear();  // a round without labels is fine
  EXPECT_NO_THROW(server.publish_round(r));

  MonitorOptions bad;
  bad.max_connections = 0;
  EXPECT_THROW(MonitorServer{bad}, std::invalid_argument);
  bad = {};
  bad.host = "";
  EXPECT_THROW(validate(bad), std::invalid_argument);
}

TEST(MonitorServer, StartNamesTheAddressItCannotListenOn) {
  MonitorServer first(MonitorOptions{});
  first.start();
  MonitorOptions same;
  same.port = first.port();
  MonitorServer second(same);
  try {
    second.start();
    FAIL() << "two servers listened on one port";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(first.port())),
              std::string::npos)
        << e.what();
  }
  MonitorOptions not_an_address;
  not_an_address.host = "monitor.example";
  EXPECT_THROW(MonitorServer(not_an_address).start(), std::runtime_error);
}

}  // namespace
}  // namespace dxct::web
