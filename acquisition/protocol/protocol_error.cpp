#include "acquisition/protocol/protocol_error.h"

namespace dxct::acquisition::protocol {

const char* to_string(ProtocolErrorCode code) {
  switch (code) {
    case ProtocolErrorCode::bad_magic:
      return "bad_magic";
    case ProtocolErrorCode::unsupported_version:
      return "unsupported_version";
    case ProtocolErrorCode::header_crc_mismatch:
      return "header_crc_mismatch";
    case ProtocolErrorCode::unknown_type:
      return "unknown_type";
    case ProtocolErrorCode::unknown_flags:
      return "unknown_flags";
    case ProtocolErrorCode::payload_too_large:
      return "payload_too_large";
    case ProtocolErrorCode::payload_crc_mismatch:
      return "payload_crc_mismatch";
    case ProtocolErrorCode::payload_size_mismatch:
      return "payload_size_mismatch";
    case ProtocolErrorCode::invalid_field:
      return "invalid_field";
    case ProtocolErrorCode::invalid_json:
      return "invalid_json";
    case ProtocolErrorCode::invalid_utf8:
      return "invalid_utf8";
  }
  return "unknown protocol error";
}

namespace {

class ProtocolCategory : public std::error_category {
 public:
  const char* name() const noexcept override { return "dxct.protocol"; }
  std::string message(int value) const override {
    return to_string(static_cast<ProtocolErrorCode>(value));
  }
};

}  // namespace

const std::error_category& protocol_category() {
  static const ProtocolCategory category;
  return category;
}

std::error_code make_error_code(ProtocolErrorCode code) {
  return {static_cast<int>(code), protocol_category()};
}

}  // namespace dxct::acquisition::protocol
