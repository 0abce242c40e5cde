#include <unistd.h>

#include <random>
#include <string>

#include <spdlog/spdlog.h>

#include "acquisition/replay/scan_messages.h"
#include "acquisition/tcp/tcp_sender.h"
#include "apps/dxct/commands.h"

namespace dxct::apps {

namespace {

std::filesystem::path unique_temp_folder(const char* prefix) {
  std::random_device device;
  return std::filesystem::temp_directory_path() /
         (std::string(prefix) + std::to_string(::getpid()) + "_" + std::to_string(device()));
}

void check_retry_for(double seconds) {
  if (!(seconds >= 0) || seconds > 1e6) {
    throw std::invalid_argument("--retry-for " + std::to_string(seconds) +
                                " is not a number of seconds in [0, 1e6]; give e.g. 120 (0: give up after a few attempts)");
  }
}

}  // namespace

void run_scanner(const ScannerCommand& c) {
  parse_endpoint(c.to, false);
  check_retry_for(c.retry_for_s);
  // Render into a private scan folder, then stream it as a replay would.
  const std::filesystem::path folder = unique_temp_folder("dxct_scanner_");
  struct Cleanup {
    std::filesystem::path path;
    ~Cleanup() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  } cleanup{folder};
  SimulateCommand sim;
  sim.like = c.like;
  sim.phantom = c.phantom;
  sim.out = folder;
  sim.photons = c.photons;
  sim.seed = c.seed;
  run_simulate(sim);
  ReplayCommand replay;
  replay.scan = folder;
  replay.to = c.to;
  replay.fps = c.fps;
  replay.retry_for_s = c.retry_for_s;
  run_replay(replay);
}

void run_replay(const ReplayCommand& c) {
  const auto [host, port] = parse_endpoint(c.to, false);
  if (c.fps && !(*c.fps > 0)) throw std::invalid_argument("--fps must be > 0");
  check_retry_for(c.retry_for_s);
  const auto messages = acquisition::scan_folder_messages(c.scan);
  acquisition::tcp::TcpSenderOptions options;
  options.retry_for = std::chrono::milliseconds(static_cast<int64_t>(c.retry_for_s * 1000.0));
  acquisition::tcp::TcpSender sender(host, port, options);
  const auto report = sender.send_all(
      messages,
      [](const acquisition::tcp::SendProgress& p) {
        spdlog::debug("acknowledged {}/{}", p.acknowledged, p.total);
      },
      c.fps);
  spdlog::info("replayed {} messages to {}:{} ({} connection(s), {} resent, {:.2f} s)", report.messages, host,
               port, report.connections, report.resent, report.elapsed.count());
}

}  // namespace dxct::apps
