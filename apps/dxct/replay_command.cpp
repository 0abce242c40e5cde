#include <spdlog/spdlog.h>

#include "acquisition/replay/scan_messages.h"
#include "acquisition/tcp/tcp_sender.h"
#include "apps/dxct/commands.h"

namespace dxct::apps {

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
