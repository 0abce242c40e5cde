// End to end over loopback: dxct live --once records a replayed scan and
// reconstructs it as well as an offline run of the same scan.
#include <filesystem>
#include <fstream>
#include <future>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/commands.h"
#include "storage/scan_folder.h"
#include "tests/apps/simulated_scan_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

// `dxct live --once` on an ephemeral loopback port in a thread of its own.
class LiveServer {
 public:
  LiveServer(const fs::path& out, const fs::path& config) {
    command_.listen = "127.0.0.1:0";
    command_.out = out;
    command_.once = true;
    command_.timeout_s = 120;
    command_.progress = false;
    command_.config = config;
    command_.on_listening = [this](uint16_t p) { port_.set_value(p); };
    thread_ = std::thread([this] {
      try {
        run_live(command_);
      } catch (...) {
        failure_ = std::current_exception();
        try {
          port_.set_value(0);
        } catch (...) {
        }
      }
    });
    port_number_ = port_.get_future().get();
  }
  ~LiveServer() {
    if (thread_.joinable()) thread_.join();
  }
  std::string endpoint() const { return "127.0.0.1:" + std::to_string(port_number_); }
  // Waits for the server to finish; rethrows what it threw.
  void join() {
    thread_.join();
    if (failure_) std::rethrow_exception(failure_);
  }

 private:
  LiveCommand command_;
  std::promise<uint16_t> port_;
  uint16_t port_number_ = 0;
  std::exception_ptr failure_;
  std::thread thread_;
};

using Live = SimulatedScanTest;

TEST_F(Live, ReplayedIntensityScanIsRecordedAndReconstructed) {
  const fs::path recorded = make_scan(2, "parallel2d", 5e4, "recorded");
  fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"categorical": {"iterations": 300}})";

  LiveServer server(dir_ / "live", config);
  ReplayCommand replay;
  replay.scan = recorded;
  replay.to = server.endpoint();
  EXPECT_NO_THROW(run_replay(replay));
  server.join();

  // The recorded scan is a scan folder with the same data.
  const storage::Scan original = storage::read_scan_folder(recorded);
  const storage::Scan stored = storage::read_scan_folder(dir_ / "live" / "scan");
  ASSERT_EQ(stored.tau.size(), original.tau.size());
  for (size_t i = 0; i < stored.tau.size(); ++i) ASSERT_NEAR(stored.tau[i], original.tau[i], 1e-5);

  ReconstructCommand offline;
  offline.scan = recorded;
  offline.out = dir_ / "offline";
  offline.config = config;
  offline.progress = false;
  run_reconstruct(offline);
  const auto live_summary = read_json(dir_ / "live" / "final" / "summary.json");
  const auto offline_summary = read_json(dir_ / "offline" / "summary.json");
  ASSERT_TRUE(fs::exists(dir_ / "live" / "final" / "labels.tif"));
  // No truth travels over the wire: compare the labels instead.
  EXPECT_NEAR(live_summary["residual"].get<double>(), offline_summary["residual"].get<double>(),
              1e-6 * (1 + offline_summary["residual"].get<double>()));
}

TEST_F(Live, VirtualScannerStreamsAPhantom) {
  make_scan(2, "parallel2d", std::nullopt, "recorded");  // writes the phantom and its template
  fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"categorical": {"iterations": 200}})";
  LiveServer server(dir_ / "live", config);
  ScannerCommand scanner;
  scanner.like = dir_ / "phantom";
  scanner.phantom = dir_ / "phantom" / "labels.tif";
  scanner.to = server.endpoint();
  scanner.fps = 200;
  scanner.photons = 2e4;
  EXPECT_NO_THROW(run_scanner(scanner));
  server.join();
  EXPECT_EQ(storage::read_scan_folder(dir_ / "live" / "scan").header.geometry.projection_count(), 24);
  EXPECT_TRUE(fs::exists(dir_ / "live" / "final" / "labels.tif"));
}

TEST_F(Live, EndpointsAreChecked) {
  EXPECT_THROW(parse_endpoint("localhost", true), std::invalid_argument);
  EXPECT_THROW(parse_endpoint("127.0.0.1:99999", true), std::invalid_argument);
  EXPECT_THROW(parse_endpoint("127.0.0.1:0", false), std::invalid_argument);
  EXPECT_EQ(parse_endpoint("127.0.0.1:5530", false).second, 5530);
}

}  // namespace
}  // namespace dxct::apps
