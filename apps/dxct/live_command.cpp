#include <atomic>
#include <csignal>
#include <stdexcept>
#include <thread>

#include <spdlog/spdlog.h>

#include "acquisition/tcp/tcp_server.h"
#include "apps/dxct/commands.h"
#include "pipeline/store_sink.h"

namespace dxct::apps {

namespace {

std::atomic<bool> g_stop{false};

extern "C" void on_stop_signal(int) { g_stop = true; }

}  // namespace

std::pair<std::string, uint16_t> parse_endpoint(const std::string& text, bool allow_port_zero) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    throw std::invalid_argument("'" + text + "' is not HOST:PORT (for example 127.0.0.1:5530)");
  }
  const std::string host = text.substr(0, colon), port_text = text.substr(colon + 1);
  size_t used = 0;
  long port = -1;
  try {
    port = std::stol(port_text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != port_text.size() || port < (allow_port_zero ? 0 : 1) || port > 65535) {
    throw std::invalid_argument("port '" + port_text + "' in '" + text + "' is not a number in [" +
                                (allow_port_zero ? "0" : "1") + ", 65535]");
  }
  return {host, static_cast<uint16_t>(port)};
}

void run_live(const LiveCommand& c) {
  const auto [host, port] = parse_endpoint(c.listen, true);
  if (c.out.empty()) throw std::invalid_argument("--out is required");
  std::error_code ec;
  std::filesystem::create_directories(c.out, ec);
  if (ec) {
    throw std::runtime_error("cannot create --out '" + c.out.string() + "': " + ec.message());
  }
  pipeline::ScanStoreSink sink(c.out / "scan");
  acquisition::tcp::TcpServerOptions options;
  options.host = host;
  options.port = port;
  acquisition::tcp::TcpServer server(sink, options);
  server.start();
  spdlog::info("listening on {}:{}; recording into {}", host, server.port(), (c.out / "scan").string());
  if (c.on_listening) c.on_listening(server.port());

  g_stop = false;
  auto previous_int = std::signal(SIGINT, on_stop_signal);
  auto previous_term = std::signal(SIGTERM, on_stop_signal);
  bool reconstructed = false;
  const auto started = std::chrono::steady_clock::now();
  try {
    while (!g_stop) {
      if (!reconstructed && c.timeout_s &&
          std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count() > *c.timeout_s) {
        throw std::runtime_error("no scan ended within --timeout " + std::to_string(*c.timeout_s) +
                                 " s; what arrived is kept in " + (c.out / "scan").string());
      }
      if (!reconstructed && sink.wait_for_end(std::chrono::milliseconds(200))) {
        spdlog::info("scan ended with {} projections; reconstructing", sink.projections_stored());
        ReconstructCommand rc;
        rc.scan = c.out / "scan";
        rc.out = c.out / "final";
        rc.config = c.config;
        rc.progress = c.progress;
        run_reconstruct(rc);
        reconstructed = true;
        if (c.once) break;
      } else if (reconstructed) {
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
    }
  } catch (...) {
    server.stop();
    std::signal(SIGINT, previous_int);
    std::signal(SIGTERM, previous_term);
    throw;
  }
  server.stop();
  std::signal(SIGINT, previous_int);
  std::signal(SIGTERM, previous_term);
  if (g_stop) spdlog::info("stopped by signal");
}

}  // namespace dxct::apps
