#pragma once

#include <cstdint>
#include <string_view>

namespace snake::protocol {

/// Outcome of decoding one frame or message. Codecs never throw; they return one of these.
enum class DecodeStatus : uint8_t {
  kOk = 0,
  kWrongId,       // the frame's identifier is not the one this decoder handles
  kBadLength,     // wrong data length for the frame type
  kOutOfRange,    // a field holds a value outside its documented range
  kUnsupported,   // a well-formed request this implementation does not provide
  kMalformed,     // bytes that do not parse at all
};

std::string_view DecodeStatusName(DecodeStatus s);

}  // namespace snake::protocol
