#include "acquisition/tcp/tcp_error_message.h"

#include <stdexcept>

#include "acquisition/protocol/messages.h"

namespace dxct::acquisition::tcp {

namespace {
// The default DecoderLimits::max_error_bytes is 64 KiB; stay well below it.
constexpr size_t kMaxReasonBytes = 60 << 10;
}  // namespace

std::vector<uint8_t> encode_error_message(const std::string& reason, bool retry) {
  std::string text = reason.empty() ? "refused by the server" : reason;
  if (text.size() > kMaxReasonBytes) {
    size_t cut = kMaxReasonBytes;
    // Do not split a UTF-8 sequence: back up over continuation bytes.
    while (cut > 0 && (static_cast<unsigned char>(text[cut]) & 0xC0) == 0x80)
      --cut;
    text.resize(cut);
    text += " [...]";
  }
  try {
    return protocol::encode(protocol::ErrorMessage{text, retry});
  } catch (const std::invalid_argument&) {
    for (char& c : text)
      if (static_cast<unsigned char>(c) >= 0x80) c = '?';
    return protocol::encode(protocol::ErrorMessage{text, retry});
  }
}

}  // namespace dxct::acquisition::tcp
