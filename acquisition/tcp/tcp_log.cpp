#include "acquisition/tcp/tcp_log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

namespace dxct::acquisition::tcp {

std::shared_ptr<spdlog::logger> acquisition_logger() {
  if (auto logger = spdlog::get("acquisition")) return logger;
  try {
    return spdlog::stderr_color_mt("acquisition");
  } catch (const spdlog::spdlog_ex&) {
    // Registered by another thread in between.
    return spdlog::get("acquisition");
  }
}

}  // namespace dxct::acquisition::tcp
