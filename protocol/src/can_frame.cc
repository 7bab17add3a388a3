#include "snake/protocol/can_frame.h"

#include <cstring>
#include <stdexcept>

#include "snake/common/assert.h"
#include "snake/common/hex.h"

namespace snake::protocol {

CanFrame MakeCanFrame(uint32_t id11, std::initializer_list<uint8_t> bytes) {
  SNAKE_DEMAND(bytes.size() <= kCanMaxDlen);
  SNAKE_DEMAND(id11 <= kCanSffMask);
  CanFrame f;
  f.can_id = id11;
  f.len = static_cast<uint8_t>(bytes.size());
  size_t i = 0;
  for (uint8_t b : bytes) f.data[i++] = b;
  return f;
}

std::string FormatCanFrame(const CanFrame& frame) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  const int id_digits = frame.extended() ? 8 : 3;
  const uint32_t id = frame.id();
  for (int i = id_digits - 1; i >= 0; --i) out.push_back(kDigits[(id >> (4 * i)) & 0xf]);
  out.push_back('#');
  if (frame.remote()) {
    out.push_back('R');
    return out;
  }
  const size_t len = frame.len <= kCanMaxDlen ? frame.len : kCanMaxDlen;
  out += ToHex(std::span<const uint8_t>(frame.data.data(), len));
  return out;
}

CanFrame ParseCanFrame(std::string_view text) {
  const auto fail = [&](const std::string& why) -> CanFrame {
    throw std::invalid_argument("CAN frame '" + std::string(text) + "': " + why);
  };
  const size_t hash = text.find('#');
  if (hash == std::string_view::npos) return fail("expected ID#DATA (e.g. 601#4018100100)");
  const std::string_view id_text = text.substr(0, hash);
  if (id_text.size() != 3 && id_text.size() != 8) {
    return fail("identifier must have 3 (11-bit) or 8 (29-bit) hex digits");
  }
  uint32_t id = 0;
  for (char c : id_text) {
    int v = -1;
    if (c >= '0' && c <= '9') v = c - '0';
    if (c >= 'a' && c <= 'f') v = c - 'a' + 10;
    if (c >= 'A' && c <= 'F') v = c - 'A' + 10;
    if (v < 0) return fail(std::string("'") + c + "' in the identifier is not a hex digit");
    id = (id << 4) | static_cast<uint32_t>(v);
  }
  CanFrame f;
  if (id_text.size() == 8) {
    if (id > kCanEffMask) return fail("29-bit identifier above 0x1fffffff");
    f.can_id = id | kCanEffFlag;
  } else {
    if (id > kCanSffMask) return fail("11-bit identifier above 0x7ff");
    f.can_id = id;
  }
  const std::string_view data_text = text.substr(hash + 1);
  if (data_text == "R" || data_text == "r") {
    f.can_id |= kCanRtrFlag;
    return f;
  }
  std::vector<uint8_t> bytes;
  try {
    bytes = ParseHex(data_text);
  } catch (const std::invalid_argument& e) {
    return fail(e.what());
  }
  if (bytes.size() > kCanMaxDlen) return fail("more than 8 data bytes");
  f.len = static_cast<uint8_t>(bytes.size());
  if (!bytes.empty()) std::memcpy(f.data.data(), bytes.data(), bytes.size());
  return f;
}

bool operator==(const CanFrame& a, const CanFrame& b) {
  if (a.can_id != b.can_id || a.len != b.len) return false;
  const size_t len = a.len <= kCanMaxDlen ? a.len : kCanMaxDlen;
  return std::memcmp(a.data.data(), b.data.data(), len) == 0;
}

}  // namespace snake::protocol
