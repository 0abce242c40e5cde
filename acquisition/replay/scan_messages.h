// A recorded scan folder as the protocol messages a scanner would send:
// the scan header, every dark and flat frame, every projection (in the
// folder's order, with its angle when scan.json gives angles_rad, as a
// rotation stage sends them, else with its geometry vector) and the end of
// scan. The replay
// source of `dxct replay`; raw counts travel as recorded (uint16 or float32).
#pragma once

#include <filesystem>
#include <vector>

#include "acquisition/protocol/messages.h"

namespace dxct::acquisition {

// Throws storage::ScanError (a std::runtime_error) naming what is wrong.
std::vector<protocol::Message> scan_folder_messages(const std::filesystem::path& scan);

}  // namespace dxct::acquisition
