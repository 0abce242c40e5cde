// Errors of the dxct wire protocol (docs/protocol.md).
//
// A ProtocolError is what the decoder raises for bytes that do not form a
// valid message. Its what() names the bad value and the fix, in words fit to
// send back to the peer in an ERROR message before the connection is closed;
// code() classifies it for counting and for error_code based network code.
// Tests: tests/acquisition/test_protocol.cpp.
#pragma once

#include <stdexcept>
#include <string>
#include <system_error>

namespace dxct::acquisition::protocol {

enum class ProtocolErrorCode {
  bad_magic = 1,          // the first 4 bytes of a message are not "DXCT"
  unsupported_version,    // a protocol version this code does not speak
  header_crc_mismatch,    // the 28-byte message header was corrupted
  unknown_type,           // a message type number not in docs/protocol.md
  unknown_flags,          // flags bits that version 1 does not define
  payload_too_large,      // over a DecoderLimits limit (bytes, rows, cols)
  payload_crc_mismatch,   // the payload was corrupted
  payload_size_mismatch,  // length inconsistent with the message's fields
  invalid_field,          // zero rows, unknown dtype, NaN angle, reserved...
  invalid_json,           // SCAN_HEADER is not one complete JSON object
  invalid_utf8,           // ERROR reason is not UTF-8 text
};

// "bad_magic", "payload_crc_mismatch", ...
const char* to_string(ProtocolErrorCode code);

const std::error_category& protocol_category();
std::error_code make_error_code(ProtocolErrorCode code);

class ProtocolError : public std::runtime_error {
 public:
  ProtocolError(ProtocolErrorCode code, const std::string& reason)
      : std::runtime_error(reason), code_(code) {}
  ProtocolErrorCode code() const { return code_; }

 private:
  ProtocolErrorCode code_;
};

}  // namespace dxct::acquisition::protocol

namespace std {
template <>
struct is_error_code_enum<dxct::acquisition::protocol::ProtocolErrorCode>
    : true_type {};
}  // namespace std
