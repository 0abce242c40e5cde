// The monitor's page (web/static/monitor.html), embedded into the binary at
// build time by web/embed_file.cmake, so an installed binary does not need
// the source tree. Internal to web/.
#pragma once

#include <string_view>

namespace dxct::web {

// The HTML of GET /: one self-contained page (inline CSS and JS, no network
// resources other than this server's routes).
std::string_view monitor_page();

}  // namespace dxct::web
