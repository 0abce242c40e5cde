// The monitor page in a real browser (Debian's headless chromium): rounds
// published on a timer reach the page through server-sent events, and a
// screenshot after the final round shows the final segmentation's colours.
// Fails (does not skip) when chromium is missing: install the `chromium`
// package (scripts/setup.sh does).
#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <regex>
#include <string>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "tests/web/headless_browser.h"
#include "web/monitor_server.h"

namespace dxct::web {
namespace {

using namespace std::chrono_literals;
using test_support::HeadlessBrowser;

constexpr int64_t kSide = 32;  // 32 x 32 labels, drawn 16x: 512 x 512 px

// Rounds 1, 2, ... use labels 0-3 in moving stripes; the final round is
// left half 1 (orange), right half 2 (green), no 3 (blue).
MonitorRound stripes_round(int number) {
  MonitorRound r;
  r.round = number;
  r.projections = 8 * number;
  r.iterations = 10;
  r.residual = 1000.0 / number;
  r.mean_confidence = 0.6 + 0.02 * number;
  r.changed_voxels = 500 / number;
  r.accuracy = 0.8 + 0.01 * number;
  r.seconds = 0.1;
  r.shape = {1, kSide, kSide};
  r.materials = 4;
  r.labels.resize(kSide * kSide);
  for (int64_t y = 0; y < kSide; ++y)
    for (int64_t x = 0; x < kSide; ++x)
      r.labels[y * kSide + x] = static_cast<uint8_t>(((x + y) / 4 + number) % 4);
  return r;
}

MonitorRound final_round(int number) {
  MonitorRound r = stripes_round(number);
  r.final = true;
  r.grid_refinement = 2;
  for (int64_t y = 0; y < kSide; ++y)
    for (int64_t x = 0; x < kSide; ++x) r.labels[y * kSide + x] = x < kSide / 2 ? 1 : 2;
  return r;
}

// Publishes round 1, 2, ... every `period` on its own thread until stopped.
class RoundPublisher {
 public:
  RoundPublisher(MonitorServer& server, std::chrono::milliseconds period)
      : server_(server), thread_([this, period] { run(period); }) {}
  ~RoundPublisher() { stop(); }

  // Stops and joins; returns the last round published.
  int stop() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
    return last_;
  }
  int last() const { return last_; }

 private:
  void run(std::chrono::milliseconds period) {
    std::unique_lock lock(mutex_);
    for (int number = 1; !stopping_; ++number) {
      server_.publish_round(stripes_round(number));
      MonitorStatus status;
      status.frames_received = 8 * number;
      status.darks = 4;
      status.flats = 6;
      status.store_ms = 0.5;
      server_.publish_status(status);
      last_ = number;
      wake_.wait_for(lock, period, [this] { return stopping_; });
    }
  }

  MonitorServer& server_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::atomic<int> last_{0};
  std::thread thread_;  // last: started once the rest is initialised
};

// The text of the element with `id` in a dumped DOM ("" if absent).
std::string element_text(const std::string& dom, const std::string& id) {
  const std::regex pattern("id=\"" + id + "\"[^>]*>([^<]*)<");
  std::smatch match;
  return std::regex_search(dom, match, pattern) ? match[1].str() : std::string();
}

int round_shown(const std::string& dom) {
  const std::string text = element_text(dom, "round");
  return text.empty() ? -1 : std::stoi(text);
}

// The page's round number as a JavaScript expression.
const std::string kRoundJs = "Number(document.getElementById('round').textContent)";

class MonitorBrowserTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(browser_.found()) << browser_.missing_message();
    browser_.start({1280, 900});
    server_.start();
    url_ = "http://127.0.0.1:" + std::to_string(server_.port()) + "/";
  }
  HeadlessBrowser browser_;
  MonitorServer server_{MonitorOptions{}};
  std::string url_;
};

TEST_F(MonitorBrowserTest, PageReceivesRoundsThroughServerSentEvents) {
  RoundPublisher publisher(server_, 300ms);
  auto page = browser_.open(url_);
  ASSERT_TRUE(page.wait_for(kRoundJs + " > 0", 10s)) << page.dom().substr(0, 3000);
  const std::string first = page.dom();
  const int first_round = round_shown(first);
  EXPECT_GT(first_round, 0);
  EXPECT_GT(std::stoi(element_text(first, "rounds-received")), 0);
  EXPECT_EQ(element_text(first, "connection"), "connected");
  EXPECT_EQ(element_text(first, "darks-flats"), "4 / 6");

  // The same page moves on as rounds are pushed.
  ASSERT_TRUE(page.wait_for(kRoundJs + " > " + std::to_string(first_round), 5s));
  EXPECT_EQ(element_text(page.dom(), "final"), "no");
  EXPECT_EQ(element_text(page.dom(), "found-on"), "scan's grid");

  // A page opened later gets the history, then the final round.
  auto late = browser_.open(url_);
  ASSERT_TRUE(late.wait_for(kRoundJs + " > " + std::to_string(first_round), 5s));
  const int last = publisher.stop();
  EXPECT_GT(last, first_round);
  server_.publish_round(final_round(last + 1));
  MonitorStatus status;
  status.frames_received = 90;
  status.frames_expected = 90;
  status.scan_ended = true;
  status.invalid_pixels = 17;
  status.frames_deferred = 4;
  server_.publish_status(status);
  ASSERT_TRUE(late.wait_for("document.getElementById('final').textContent == 'yes' && "
                            "document.getElementById('scan-ended').textContent == 'yes'",
                            5s))
      << late.dom().substr(0, 3000);
  const std::string done = late.dom();
  EXPECT_EQ(round_shown(done), last + 1);
  EXPECT_EQ(element_text(done, "frames"), "90 / 90");
  EXPECT_EQ(element_text(done, "found-on"), "2× finer grid (block majority)");
  EXPECT_EQ(element_text(done, "invalid-pixels"), "17");
  EXPECT_EQ(element_text(done, "frames-deferred"), "4");
  EXPECT_EQ(element_text(done, "rounds-received"), std::to_string(last + 1));
  EXPECT_NE(done.find("/rounds/latest/labels.png?slice=axial"), std::string::npos);
  // The first page saw the final round too.
  EXPECT_TRUE(page.wait_for(kRoundJs + " == " + std::to_string(last + 1), 5s));
}

// Pixels of `image` (BGR) within `tolerance` of `rgb` in every channel.
int count_colour(const cv::Mat& image, std::array<uint8_t, 3> rgb, int tolerance = 10) {
  const cv::Scalar bgr(rgb[2], rgb[1], rgb[0]);
  cv::Mat mask;
  cv::inRange(image, bgr - cv::Scalar::all(tolerance), bgr + cv::Scalar::all(tolerance), mask);
  return cv::countNonZero(mask);
}

TEST_F(MonitorBrowserTest, ScreenshotShowsTheFinalSegmentation) {
  int final_number = 0;
  {
    RoundPublisher publisher(server_, 300ms);
    std::this_thread::sleep_for(700ms);
    final_number = publisher.stop() + 1;
    server_.publish_round(final_round(final_number));
  }
  auto page = browser_.open(url_);
  // Final round shown and its image decoded.
  ASSERT_TRUE(page.wait_for(kRoundJs + " == " + std::to_string(final_number) +
                                " && document.getElementById('labels-img').complete && "
                                "document.getElementById('labels-img').naturalWidth == 512",
                            10s))
      << page.dom().substr(0, 3000);
  const std::vector<uint8_t> png = page.screenshot();
  const cv::Mat image = cv::imdecode(png, cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty()) << "the screenshot is not a PNG (" << png.size() << " bytes)";
  EXPECT_EQ(image.cols, 1280);
  EXPECT_EQ(image.rows, 900);

  // 512 x 512 px image: each half 256 x 512 px.
  const int half = 256 * 512;
  const int orange = count_colour(image, label_colour(1));
  const int green = count_colour(image, label_colour(2));
  const int blue = count_colour(image, label_colour(3));
  EXPECT_GT(orange, half * 95 / 100) << "final label 1 (orange) pixels";
  EXPECT_LT(orange, half * 105 / 100);
  EXPECT_GT(green, half * 95 / 100) << "final label 2 (green) pixels";
  EXPECT_LT(green, half * 105 / 100);
  EXPECT_LT(blue, 200) << "label 3 (blue) is in earlier rounds only: the image is stale";
}

// A final round 1 of a 3D grid nz x ny x nx, all label 1.
MonitorRound uniform_3d_round(int64_t nz, int64_t ny, int64_t nx, int materials) {
  MonitorRound r;
  r.round = 1;
  r.final = true;
  r.shape = {nz, ny, nx};
  r.materials = materials;
  r.labels.assign(static_cast<size_t>(nz * ny * nx), 1);
  return r;
}

TEST_F(MonitorBrowserTest, A3dRoundShowsThreeCentralSlices) {
  // A ball of label 2 in a 20 x 24 x 28 grid of label 1: every central slice
  // shows both colours.
  MonitorRound r = uniform_3d_round(20, 24, 28, 3);
  for (int64_t z = 0; z < 20; ++z)
    for (int64_t y = 0; y < 24; ++y)
      for (int64_t x = 0; x < 28; ++x)
        if ((z - 10) * (z - 10) + (y - 12) * (y - 12) + (x - 14) * (x - 14) < 36)
          r.labels[(z * 24 + y) * 28 + x] = 2;
  server_.publish_round(r);
  auto page = browser_.open(url_);
  std::string loaded;
  for (const char* id : {"labels-img", "labels-img-coronal", "labels-img-sagittal"})
    loaded += std::string(loaded.empty() ? "" : " && ") + "document.getElementById('" + id +
              "').complete && document.getElementById('" + id + "').naturalWidth > 0";
  ASSERT_TRUE(page.wait_for(kRoundJs + " == 1 && " + loaded, 10s)) << page.dom().substr(0, 3000);
  const std::string dom = page.dom();
  EXPECT_EQ(element_text(dom, "shape"), "20 × 24 × 28");
  EXPECT_NE(dom.find("labels.png?slice=coronal"), std::string::npos);
  EXPECT_NE(dom.find("labels.png?slice=sagittal"), std::string::npos);
  // Each slice is drawn: the ball's colour appears three times over.
  const cv::Mat image = cv::imdecode(page.screenshot(), cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty());
  EXPECT_GT(count_colour(image, label_colour(2)), 3 * 500);
  EXPECT_GT(count_colour(image, label_colour(1)), 3 * 5000);
}

// A thin 3D grid's slices keep their aspect: a 4 x 64 x 64 grid's coronal
// and sagittal slices are 16 times wider than tall on the page too.
TEST_F(MonitorBrowserTest, ThinSlicesKeepTheirAspect) {
  server_.publish_round(uniform_3d_round(4, 64, 64, 2));
  auto page = browser_.open(url_);
  std::string shown, aspect;
  for (const char* id : {"labels-img", "labels-img-coronal", "labels-img-sagittal"}) {
    const std::string img = std::string("document.getElementById('") + id + "')";
    shown += " && " + img + ".complete && " + img + ".naturalWidth > 0";
    aspect += " && Math.abs(" + img + ".clientWidth * " + img + ".naturalHeight - " + img +
              ".clientHeight * " + img + ".naturalWidth) <= 0.02 * " + img + ".clientHeight * " + img +
              ".naturalWidth";
  }
  ASSERT_TRUE(page.wait_for(kRoundJs + " == 1" + shown, 10s)) << page.dom().substr(0, 3000);
  EXPECT_TRUE(page.wait_for("true" + aspect, 2s))
      << "coronal slice drawn at "
      << page.evaluate("document.getElementById('labels-img-coronal').clientWidth + ' x ' + "
                       "document.getElementById('labels-img-coronal').clientHeight")
             .dump();
}

// A stream answered 503 (the monitor busy) is closed for good by the
// browser; the page opens a new one later and goes on receiving rounds.
TEST_F(MonitorBrowserTest, APageAnsweredBusyConnectsAgainLater) {
  server_.publish_round(stripes_round(1));
  auto page = browser_.open(url_);
  ASSERT_TRUE(page.wait_for(kRoundJs + " == 1", 10s)) << page.dom().substr(0, 3000);
  const uint16_t port = server_.port();
  server_.stop();
  // The same port, its one connection held by an idle client: every request
  // of the page is answered 503.
  MonitorOptions busy_options;
  busy_options.port = port;
  busy_options.max_connections = 1;
  MonitorServer busy(busy_options);
  busy.start();
  boost::asio::io_context io;
  boost::asio::ip::tcp::socket holder(io);
  holder.connect({boost::asio::ip::make_address("127.0.0.1"), port});
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  while (busy.stats().requests_refused == 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_GT(busy.stats().requests_refused, 0u) << "the page did not come back to a busy monitor";
  std::this_thread::sleep_for(1500ms);  // long enough for a second refusal
  holder.close();
  busy.stop();
  MonitorOptions again_options;
  again_options.port = port;
  MonitorServer again(again_options);
  again.start();
  again.publish_round(stripes_round(7));
  EXPECT_TRUE(page.wait_for(kRoundJs + " == 7", 20s))
      << "connection: " << element_text(page.dom(), "connection");
  again.stop();
}

}  // namespace
}  // namespace dxct::web
