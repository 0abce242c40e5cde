// Internal to acquisition/tcp/: an ERROR message for any reason text.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace dxct::acquisition::tcp {

// The encoded ERROR message (docs/protocol.md) carrying `reason`, made valid
// whatever the text: an empty reason becomes "refused by the server", one
// over 64 KiB is cut (at a character boundary), one that is not UTF-8 has its
// non-ASCII bytes replaced by '?'. retry: the header's retry flag (the
// client should reconnect and resend).
std::vector<uint8_t> encode_error_message(const std::string& reason, bool retry = false);

}  // namespace dxct::acquisition::tcp
