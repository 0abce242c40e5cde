// End to end in a real browser: `dxct live --monitor` serves the page,
// Debian's headless chromium watches it update while `dxct replay` streams a
// scan, and its screenshot at the end shows the final segmentation.
#include <csignal>
#include <future>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "storage/tiff_io.h"
#include "tests/apps/simulated_scan_test.h"
#include "tests/web/headless_browser.h"
#include "web/monitor_server.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

using LiveMonitor = SimulatedScanTest;

TEST_F(LiveMonitor, BrowserSeesRoundsDuringAReplayAndTheFinalSegmentation) {
  test_support::HeadlessBrowser browser;
  ASSERT_TRUE(browser.found()) << browser.missing_message();
  const fs::path recorded = make_scan(2, "parallel2d", 5e4, "recorded");
  const fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"live": {"round_iterations": 40, "final_iterations": 300}})";

  LiveCommand live;
  live.listen = "127.0.0.1:0";
  live.monitor = "127.0.0.1:0";
  live.out = dir_ / "live";
  live.config = config;
  live.truth = dir_ / "phantom" / "labels.tif";
  live.progress = false;
  live.timeout_s = 120;
  std::promise<uint16_t> port, monitor_port;
  live.on_monitor_listening = [&](uint16_t p) { monitor_port.set_value(p); };
  live.on_listening = [&](uint16_t p) { port.set_value(p); };
  std::exception_ptr live_error;
  std::thread server([&] {
    try {
      run_live(live);  // serves until SIGINT (no --once: the page stays up)
    } catch (...) {
      live_error = std::current_exception();
    }
  });
  const uint16_t mport = monitor_port.get_future().get();
  const uint16_t lport = port.get_future().get();

  browser.start();
  auto page = browser.open("http://127.0.0.1:" + std::to_string(mport) + "/");
  std::thread sender([&] {
    ReplayCommand replay;
    replay.scan = recorded;
    replay.to = "127.0.0.1:" + std::to_string(lport);
    replay.fps = 8;  // about 3.5 s for 26 frames
    run_replay(replay);
  });
  auto number = [&](const char* id) {
    return page.evaluate(std::string("Number(document.getElementById('") + id + "').textContent)").get<double>();
  };
  // An interim round arrives while frames are still coming in.
  EXPECT_TRUE(page.wait_for("Number(document.getElementById('round').textContent) > 0 && "
                            "document.getElementById('final').textContent == 'no' && "
                            "document.getElementById('scan-ended').textContent == 'no'",
                            20000ms))
      << page.dom();
  const double first_round = number("round");
  ASSERT_TRUE(page.wait_for("document.getElementById('final').textContent == 'yes'", 60000ms)) << page.dom();
  sender.join();
  EXPECT_GT(number("round"), first_round);
  EXPECT_EQ(page.evaluate("document.getElementById('frames').textContent").get<std::string>(), "24 / 24");
  ASSERT_TRUE(page.wait_for("document.getElementById('labels-img').complete && "
                            "document.getElementById('labels-img').naturalWidth > 0",
                            10000ms));
  std::this_thread::sleep_for(300ms);  // the image is painted

  // The screenshot shows every material of the final segmentation in its
  // colour, in about its share of the image.
  const storage::LabelVolume final_labels = storage::read_label_tiff(live.out / "final" / "labels.tif");
  const cv::Mat shot = cv::imdecode(page.screenshot(), cv::IMREAD_COLOR);
  ASSERT_FALSE(shot.empty());
  std::vector<int64_t> in_labels(3, 0), in_shot(3, 0);
  for (uint8_t l : final_labels.labels) ++in_labels[l];
  for (int i = 0; i < shot.rows; ++i)
    for (int j = 0; j < shot.cols; ++j) {
      const cv::Vec3b bgr = shot.at<cv::Vec3b>(i, j);
      for (int k = 1; k < 3; ++k) {  // label 0 is black, like text
        const auto rgb = web::label_colour(k);
        if (bgr[2] == rgb[0] && bgr[1] == rgb[1] && bgr[0] == rgb[2]) ++in_shot[k];
      }
    }
  const double scale = static_cast<double>(in_shot[1] + in_shot[2]) / static_cast<double>(in_labels[1] + in_labels[2]);
  for (int k = 1; k < 3; ++k) {
    ASSERT_GT(in_labels[k], 0);
    EXPECT_NEAR(static_cast<double>(in_shot[k]) / scale, static_cast<double>(in_labels[k]), 0.1 * in_labels[k])
        << "label " << k;
  }
  EXPECT_GT(scale, 4.0);  // upscaled for the operator

  std::raise(SIGINT);  // what an operator's Ctrl-C does
  server.join();
  if (live_error) std::rethrow_exception(live_error);
}

}  // namespace
}  // namespace dxct::apps
