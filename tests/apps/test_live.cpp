// End to end over loopback: dxct live --once records a replayed scan,
// publishes refinement rounds while it arrives and reconstructs it as well as
// an offline run of the same scan; a `dxct live` killed with SIGKILL mid-scan
// and restarted on the same --out resumes and loses nothing.
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/commands.h"
#include "storage/scan_folder.h"
#include "storage/tiff_io.h"
#include "tests/apps/simulated_scan_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

// `dxct live --once` on an ephemeral loopback port in a thread of its own.
class LiveServer {
 public:
  LiveServer(const fs::path& out, const fs::path& config, std::optional<fs::path> truth = {},
             double timeout_s = 120) {
    command_.truth = truth;
    command_.listen = "127.0.0.1:0";
    command_.out = out;
    command_.once = true;
    command_.timeout_s = timeout_s;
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

class Live : public SimulatedScanTest {
 protected:
  // `dxct reconstruct SCAN --config CONFIG --out dir_/offline`: its summary.
  nlohmann::json reconstruct_offline(const fs::path& scan, const fs::path& config) {
    ReconstructCommand offline;
    offline.scan = scan;
    offline.out = dir_ / "offline";
    offline.config = config;
    offline.progress = false;
    run_reconstruct(offline);
    return read_json(dir_ / "offline" / "summary.json");
  }
};

std::string round_folder(int round) {
  char name[16];
  std::snprintf(name, sizeof name, "%04d", round);
  return name;
}

TEST_F(Live, ReplayedIntensityScanIsRecordedRefinedAndReconstructed) {
  const fs::path recorded = make_scan(2, "parallel2d", 5e4, "recorded");
  fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"categorical": {"iterations": 500},
                               "live": {"round_iterations": 40, "final_iterations": 1000}})";

  LiveServer server(dir_ / "live", config, dir_ / "phantom" / "labels.tif");
  ReplayCommand replay;
  replay.scan = recorded;
  replay.to = server.endpoint();
  // 24 frames over 1.2 s: rounds while the scan arrives even when the
  // machine is busy (at 40 fps this failed once under a parallel ctest).
  replay.fps = 20;
  EXPECT_NO_THROW(run_replay(replay));
  server.join();

  // The recorded scan is a scan folder with the same data.
  const storage::Scan original = storage::read_scan_folder(recorded);
  const storage::Scan stored = storage::read_scan_folder(dir_ / "live" / "scan");
  ASSERT_EQ(stored.tau.size(), original.tau.size());
  for (size_t i = 0; i < stored.tau.size(); ++i) ASSERT_NEAR(stored.tau[i], original.tau[i], 1e-5);

  // Interim rounds were published while the scan arrived, each a complete
  // result, numbered from 0001, the last one the final.
  std::vector<nlohmann::json> rounds;
  for (int r = 1; fs::exists(dir_ / "live" / "rounds" / round_folder(r)); ++r) {
    const fs::path folder = dir_ / "live" / "rounds" / round_folder(r);
    ASSERT_TRUE(fs::exists(folder / "labels.tif"));
    ASSERT_TRUE(fs::exists(folder / "confidence.tif"));
    rounds.push_back(read_json(folder / "summary.json"));
    EXPECT_EQ(rounds.back()["round"], r);
    EXPECT_TRUE(rounds.back().contains("changed_voxels"));
    EXPECT_TRUE(rounds.back().contains("residual"));
    EXPECT_TRUE(rounds.back().contains("accuracy"));
  }
  ASSERT_GE(rounds.size(), 3u);
  EXPECT_LT(rounds.front()["projections"].get<int>(), 24);
  EXPECT_TRUE(rounds.back()["final"].get<bool>());
  EXPECT_EQ(rounds.back()["projections"], 24);
  // The final round's warm run came first, as a round of its own.
  const auto& warm = rounds[rounds.size() - 2];
  EXPECT_FALSE(warm["final"].get<bool>());
  EXPECT_EQ(warm["projections"], 24);
  EXPECT_FALSE(warm.contains("final_kept"));
  if (rounds.back()["final_kept"] == "warm") {
    EXPECT_EQ(rounds.back()["changed_voxels"], 0);
  }
  const auto live_summary = read_json(dir_ / "live" / "final" / "summary.json");
  EXPECT_EQ(live_summary, rounds.back());

  const auto offline_summary = reconstruct_offline(recorded, config);
  ASSERT_TRUE(fs::exists(dir_ / "live" / "final" / "labels.tif"));
  // Within a point (23 voxels of 48^2): the final round keeps the warm or
  // the offline run by their fit, not by accuracy, and the warm start depends
  // on how many frames each round took in.
  EXPECT_GE(live_summary["accuracy"].get<double>(), offline_summary["accuracy"].get<double>() - 0.01);
  // The final round also made the offline run and kept the better fit of
  // the two, so its residual is at most the offline run's.
  EXPECT_TRUE(live_summary["final_kept"] == "warm" || live_summary["final_kept"] == "offline");
  EXPECT_LE(live_summary["residual"].get<double>(), offline_summary["residual"].get<double>() * (1 + 1e-3) + 1e-6);
}

// An object finer than the grid: the final round refines the grid as
// `dxct reconstruct` (grid_refinement "auto") does, and so gives its result,
// where the rounds on the scan's grid cannot.
TEST_F(Live, TheFinalRoundRefinesTheGridAsReconstructDoes) {
  PhantomCommand p;  // 64^2 rings twice as fine as the grid, 30 fan views
  p.out = dir_ / "phantom";
  p.kind = "rings";
  p.size = 64;
  p.materials = 4;
  p.supersample = 2;
  p.geometry = "fan2d";
  p.views = 30;
  p.seed = 3;
  run_phantom(p);
  const fs::path recorded = simulate(p.out, "recorded");
  fs::path config = dir_ / "config.json";
  // No convergence checks: live and offline run the same fine steps (a check
  // near its threshold could end one of them 250 steps before the other).
  std::ofstream(config) << R"({"categorical": {"iterations": 1000},
                               "refinement": {"iterations": 500, "check_iterations": 0}})";
  LiveServer server(dir_ / "live", config, recorded / "truth.tif");
  ReplayCommand replay;
  replay.scan = recorded;
  replay.to = server.endpoint();
  EXPECT_NO_THROW(run_replay(replay));
  server.join();
  const auto live_summary = read_json(dir_ / "live" / "final" / "summary.json");
  const auto offline_summary = reconstruct_offline(recorded, config);
  ASSERT_EQ(offline_summary["grid_refinement"], 2);
  EXPECT_EQ(live_summary["final_kept"], "offline");
  EXPECT_EQ(live_summary["grid_refinement"], 2);
  ASSERT_TRUE(live_summary.contains("refinement_test"));
  EXPECT_TRUE(live_summary["refinement_test"]["kept"].get<bool>());
  EXPECT_EQ(live_summary["iterations"], offline_summary["iterations"]);
  // The same run on the same data; the projectors differ in summation order
  // only, so a voxel or two may fall the other way.
  EXPECT_NEAR(live_summary["accuracy"].get<double>(), offline_summary["accuracy"].get<double>(), 2.0 / (64 * 64));
  EXPECT_NEAR(live_summary["residual"].get<double>(), offline_summary["residual"].get<double>(),
              1e-3 * offline_summary["residual"].get<double>() + 1e-6);
  // The warm run before it, on the scan's grid, is worse.
  const int final_round = live_summary["round"].get<int>();
  const auto warm = read_json(dir_ / "live" / "rounds" / round_folder(final_round - 1) / "summary.json");
  EXPECT_FALSE(warm["final"].get<bool>());
  EXPECT_EQ(warm["projections"], live_summary["projections"]);
  EXPECT_GT(live_summary["accuracy"].get<double>(), warm["accuracy"].get<double>() + 0.01);
}

TEST_F(Live, VirtualScannerStreamsAPhantom) {
  make_scan(2, "parallel2d", std::nullopt, "recorded");  // writes the phantom and its template
  fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"categorical": {"iterations": 200}})";
  // A truth of another scene (labels beyond the scan's materials) leaves the
  // rounds unscored and the scan running.
  storage::LabelVolume other = storage::read_label_tiff(dir_ / "phantom" / "labels.tif");
  for (auto& l : other.labels) l = static_cast<uint8_t>(l + 10);
  storage::write_label_tiff(dir_ / "other_truth.tif", other.labels, other.nz, other.ny, other.nx);
  LiveServer server(dir_ / "live", config, dir_ / "other_truth.tif");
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
  EXPECT_FALSE(read_json(dir_ / "live" / "final" / "summary.json").contains("accuracy"));
}

// A free loopback port (bound once, then released for the child to take).
uint16_t free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    throw std::runtime_error("cannot find a free port");
  }
  ::close(fd);
  return ntohs(a.sin_port);
}

// `dxct live` as a child process, killable with SIGKILL.
class LiveProcess {
 public:
  LiveProcess(const std::vector<std::string>& args, const fs::path& log) {
    pid_ = ::fork();
    if (pid_ == 0) {
      std::FILE* f = std::freopen(log.c_str(), "w", stderr);
      if (f == nullptr) ::_exit(126);
      ::dup2(::fileno(stderr), STDOUT_FILENO);
      std::vector<char*> argv{const_cast<char*>(DXCT_BINARY)};
      for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execv(DXCT_BINARY, argv.data());
      ::_exit(127);
    }
  }
  ~LiveProcess() {
    if (pid_ > 0) kill_hard();
  }
  void kill_hard() {
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  // The exit code, or -1 when it has not exited within the timeout.
  int wait(std::chrono::seconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return -1;
  }

 private:
  pid_t pid_ = -1;
};

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST_F(Live, KilledMidScanResumesFromTheCheckpointAndTheStoredFrames) {
  const fs::path recorded = make_scan(2, "parallel2d", std::nullopt, "recorded");
  const fs::path truth = dir_ / "phantom" / "labels.tif";
  fs::path config = dir_ / "config.json";
  std::ofstream(config) << R"({"categorical": {"iterations": 1000},
                               "live": {"round_iterations": 40, "final_iterations": 1000}})";

  // The reference: the offline reconstruction of the same scan with as
  // many iterations as the final round. Noise-free data: with 5e4 photons
  // the live final on this small scene depends on how the rounds happened to
  // batch the views (ten batchings ended between 96.2% and 100% against the
  // offline 95.9%, and one resumed run under parallel test load at 92.8%),
  // which would hide what this test is about.
  const double reference = reconstruct_offline(recorded, config)["accuracy"];

  const std::string endpoint = "127.0.0.1:" + std::to_string(free_port());
  const fs::path out = dir_ / "live";
  const std::vector<std::string> args{"live", "--listen", endpoint, "--out", out.string(), "--once",
                                      "--no-progress", "--timeout", "120", "--config", config.string(),
                                      "--truth", truth.string()};
  auto first = std::make_unique<LiveProcess>(args, dir_ / "first.log");
  std::exception_ptr replay_error;
  std::thread sender([&] {
    try {
      ReplayCommand replay;
      replay.scan = recorded;
      replay.to = endpoint;
      replay.fps = 8;
      // The sender retries while the server is down (tcp_sender.h).
      for (int attempt = 0; attempt < 50; ++attempt) {
        try {
          run_replay(replay);
          return;
        } catch (const std::exception&) {
          if (attempt == 49) throw;
          std::this_thread::sleep_for(std::chrono::milliseconds(200));
        }
      }
    } catch (...) {
      replay_error = std::current_exception();
    }
  });
  // Kill it once it has stored some frames and checkpointed a round.
  auto stored = [&] {
    std::error_code ec;
    int64_t n = 0;
    for (fs::directory_iterator it(out / "scan" / "projections", ec), end; !ec && it != end; it.increment(ec)) ++n;
    return n;
  };
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while ((stored() < 8 || !fs::exists(out / "checkpoint" / "checkpoint.json")) &&
         std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(stored(), 8) << read_text(dir_ / "first.log");
  first->kill_hard();
  const int64_t at_kill = stored();
  ASSERT_LT(at_kill, 24) << "the scan finished before the kill; slow the replay down";

  LiveProcess second(args, dir_ / "second.log");
  EXPECT_EQ(second.wait(std::chrono::seconds(120)), 0) << read_text(dir_ / "second.log");
  sender.join();
  if (replay_error) std::rethrow_exception(replay_error);

  const std::string log = read_text(dir_ / "second.log");
  EXPECT_NE(log.find("resuming the recording"), std::string::npos) << log;
  EXPECT_NE(log.find("resuming the refinement from the checkpoint"), std::string::npos) << log;
  // Nothing was lost: the stored scan equals the original.
  const storage::Scan original = storage::read_scan_folder(recorded);
  const storage::Scan again = storage::read_scan_folder(out / "scan");
  ASSERT_EQ(again.tau.size(), original.tau.size());
  for (size_t i = 0; i < again.tau.size(); ++i) ASSERT_NEAR(again.tau[i], original.tau[i], 1e-5);
  const auto summary = read_json(out / "final" / "summary.json");
  EXPECT_EQ(summary["projections"], 24);
  EXPECT_GE(summary["accuracy"].get<double>(), reference - 0.01);
}

TEST_F(Live, AFullDiskIsRefusedWithTheReasonAndNothingUnstoredIsAcknowledged) {
  // A file-size limit of 1 KiB (ulimit -f, inherited by the child) makes the
  // first calibration frame's file too large to write, as a full disk would.
  const fs::path recorded = make_scan(3, "cone3d", 5e4, "recorded");
  const std::string endpoint = "127.0.0.1:" + std::to_string(free_port());
  const fs::path out = dir_ / "live";
  const std::string shell = "trap '' XFSZ; ulimit -f 1; exec '" + std::string(DXCT_BINARY) +
                            "' live --listen " + endpoint + " --out '" + out.string() +
                            "' --no-progress --timeout 60";
  pid_t pid = ::fork();
  if (pid == 0) {
    std::FILE* f = std::freopen("/dev/null", "w", stderr);
    (void)f;
    ::execl("/bin/sh", "sh", "-c", shell.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ReplayCommand replay;
  replay.scan = recorded;
  replay.to = endpoint;
  std::string error;
  for (int attempt = 0; attempt < 50 && error.empty(); ++attempt) {
    try {
      run_replay(replay);
      break;
    } catch (const std::exception& e) {
      error = e.what();
      if (error.find("cannot write") == std::string::npos) {
        error.clear();  // not listening yet
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    }
  }
  ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
  // The sender hears why, naming the file and the likely cause.
  EXPECT_NE(error.find("cannot write"), std::string::npos) << error;
  EXPECT_NE(error.find("dark.tif"), std::string::npos) << error;
  EXPECT_NE(error.find("disk full"), std::string::npos) << error;
  EXPECT_NE(error.find("1 of 20 messages acknowledged"), std::string::npos) << error;
  // Nothing but the header got stored, and no half-written file is left.
  EXPECT_TRUE(fs::exists(out / "scan" / "header.json"));
  EXPECT_FALSE(fs::exists(out / "scan" / "dark.tif"));
  EXPECT_FALSE(fs::exists(out / "scan" / "scan.json"));
  for (const auto& e : fs::recursive_directory_iterator(out / "scan")) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
  }
}

TEST_F(Live, EndpointsAreChecked) {
  EXPECT_THROW(parse_endpoint("localhost", true), std::invalid_argument);
  EXPECT_THROW(parse_endpoint("127.0.0.1:99999", true), std::invalid_argument);
  EXPECT_THROW(parse_endpoint("127.0.0.1:0", false), std::invalid_argument);
  EXPECT_EQ(parse_endpoint("127.0.0.1:5530", false).second, 5530);
  // --retry-for is checked before the scan is read or anything connects.
  for (const double bad : {-1.0, std::nan(""), 2e6}) {
    ReplayCommand replay;
    replay.scan = dir_ / "no such scan";
    replay.to = "127.0.0.1:5530";
    replay.retry_for_s = bad;
    try {
      run_replay(replay);
      ADD_FAILURE() << "--retry-for " << bad << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("--retry-for"), std::string::npos) << e.what();
    }
  }
}

TEST_F(Live, NoScanEndingWithinTheTimeoutIsAnErrorThatKeepsTheFolder) {
  const fs::path config = dir_ / "config.json";
  std::ofstream(config) << "{}";
  for (const double bad : {0.0, -1.0, std::nan("")}) {
    LiveCommand c;
    c.listen = "127.0.0.1:0";
    c.out = dir_ / "refused";
    c.config = dir_ / "no such config.json";  // read after the check
    c.timeout_s = bad;
    try {
      run_live(c);
      ADD_FAILURE() << "--timeout " << bad << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("--timeout"), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(dir_ / "refused"));
  }
  // Nothing connects: after the timeout the command fails, names the
  // option, and the folder it listened for stays for a restart to resume.
  const auto t0 = std::chrono::steady_clock::now();
  LiveServer server(dir_ / "live", config, {}, 0.5);
  try {
    server.join();
    ADD_FAILURE() << "dxct live returned without a scan";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no scan ended within --timeout"), std::string::npos) << e.what();
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(seconds, 0.5);
  EXPECT_LT(seconds, 10.0);
  EXPECT_TRUE(fs::is_directory(dir_ / "live"));
  EXPECT_FALSE(fs::exists(dir_ / "live" / "final"));
}

}  // namespace
}  // namespace dxct::apps
