// The "acquisition" logger shared by the TCP transport (spdlog, stderr).
// Internal to acquisition/tcp/: the public headers do not include spdlog.
#pragma once

#include <memory>

#include <spdlog/spdlog.h>

namespace dxct::acquisition::tcp {

// The logger named "acquisition": the one already registered (e.g. by the
// application, with its own sinks and level), else a new stderr logger.
std::shared_ptr<spdlog::logger> acquisition_logger();

}  // namespace dxct::acquisition::tcp
