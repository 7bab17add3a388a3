#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "snake/v1/meta.pb.h"

// Encoding, decoding and validation of the meta-message (protocol/proto/snake/v1/meta.proto).
//
// Pure: bytes in, typed values out. Encoding writes into the caller's buffer; decoding into the
// caller's message, which protobuf reuses (sub-messages are kept across Clear()), so decoding
// the same kind of message again does not allocate. Validation never allocates either: it
// reports the first bad field by a static path and reason.
namespace snake::protocol {

/// Largest meta-message on UDP and serial links (fits one Ethernet frame).
inline constexpr size_t kMaxMetaBytes = 1024;
/// The current major protocol version; a header naming another one is rejected.
inline constexpr uint32_t kProtocolVersion = 1;

enum class MetaStatus : uint8_t {
  kOk = 0,
  kTooLarge,            // over the size limit (encode or decode)
  kBufferTooSmall,      // encode: the output buffer is smaller than the message
  kMalformed,           // decode: not a protobuf encoding of MetaMessage
  kUnsupportedVersion,  // header.protocol_version is not kProtocolVersion
  kOutOfRange,          // a field outside its valid range; `field` names it
};
const char* MetaStatusName(MetaStatus s);

struct MetaResult {
  MetaStatus status = MetaStatus::kOk;
  size_t size = 0;          // encode: bytes written; decode: bytes read
  const char* field = "";   // e.g. "command.gains.torque.kp"
  const char* reason = "";  // e.g. "must be finite and in [0, 1000]"
  double value = 0;         // the offending value, when numeric

  bool ok() const { return status == MetaStatus::kOk; }
  /// One line for logs and rejections, e.g.
  /// "out of range: command.gains.torque.kp = -1 (must be finite and in [0, 1000])".
  std::string ToString() const;
};

/// Validates, then serializes `message` into `out`. Never allocates.
MetaResult EncodeMeta(const v1::MetaMessage& message, std::span<uint8_t> out,
                      size_t max_bytes = kMaxMetaBytes);
/// Parses `in` into `*message` (cleared first), then validates it.
MetaResult DecodeMeta(std::span<const uint8_t> in, v1::MetaMessage* message,
                      size_t max_bytes = kMaxMetaBytes);
/// Checks every present field against the documented ranges (protocol/README.md).
MetaResult ValidateMeta(const v1::MetaMessage& message);

/// Protobuf text format of `message` (for tools and logs).
std::string FormatMetaText(const v1::MetaMessage& message);
/// Parses protobuf text format.
/// @throws std::invalid_argument "<line>:<col>: <protobuf's message>" on a syntax error.
v1::MetaMessage ParseMetaText(std::string_view text);

}  // namespace snake::protocol
