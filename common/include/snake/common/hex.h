#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace snake {

/// Lower-case hex of `bytes` with no separators, e.g. {0x01, 0xab} -> "01ab".
std::string ToHex(std::span<const uint8_t> bytes);

/// Parses hex digits; spaces, ':' and '.' between byte pairs are ignored.
/// @throws std::invalid_argument naming the offending character and its offset.
std::vector<uint8_t> ParseHex(std::string_view text);

}  // namespace snake
