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

}  // namespace

void run_scanner(const ScannerCommand& c) {
  parse_endpoint(c.to, false);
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
  run_replay(replay);
}

void run_replay(const ReplayCommand& c) {
  const auto [host, port] = parse_endpoint(c.to, false);
  if (c.fps && !(*c.fps > 0)) throw std::invalid_argument("--fps must be > 0");
  const auto messages = acquisition::scan_folder_messages(c.scan);
  acquisition::tcp::TcpSender sender(host, port);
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
