#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <string_view>
#include <type_traits>

namespace snake::protocol {

// Identifier flags, with the values of <linux/can.h> (CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG).
inline constexpr uint32_t kCanEffFlag = 0x80000000u;
inline constexpr uint32_t kCanRtrFlag = 0x40000000u;
inline constexpr uint32_t kCanErrFlag = 0x20000000u;
inline constexpr uint32_t kCanSffMask = 0x000007ffu;
inline constexpr uint32_t kCanEffMask = 0x1fffffffu;
inline constexpr size_t kCanMaxDlen = 8;
inline constexpr size_t kCanFdMaxDlen = 64;

/// A classic CAN frame with exactly the layout of Linux `struct can_frame` (16 bytes), so a
/// SocketCAN read() or a Unix-socket hub can move it with memcpy. tests/protocol checks the
/// layout against <linux/can.h>.
struct CanFrame {
  uint32_t can_id{};  // 11- or 29-bit identifier plus kCan*Flag bits
  uint8_t len{};      // data length, 0..8
  uint8_t pad{};
  uint8_t res0{};
  uint8_t len8_dlc{};  // 9..15 for classic frames with len == 8 (unused here, kept 0)
  alignas(8) std::array<uint8_t, kCanMaxDlen> data{};

  /// The 11- or 29-bit identifier without flags.
  uint32_t id() const { return (can_id & kCanEffFlag) ? (can_id & kCanEffMask) : (can_id & kCanSffMask); }
  bool extended() const { return (can_id & kCanEffFlag) != 0; }
  bool remote() const { return (can_id & kCanRtrFlag) != 0; }
  bool error() const { return (can_id & kCanErrFlag) != 0; }
};
static_assert(sizeof(CanFrame) == 16);
static_assert(std::is_trivially_copyable_v<CanFrame>);
static_assert(offsetof(CanFrame, data) == 8);

/// A CAN FD frame with the layout of Linux `struct canfd_frame` (72 bytes). FD is optional in
/// snaked; no FD mapping is defined yet (see protocol/CAN.md).
struct CanFdFrame {
  uint32_t can_id{};
  uint8_t len{};  // 0..64 (only the FD lengths 0-8, 12, 16, 20, 24, 32, 48, 64 are valid)
  uint8_t flags{};
  uint8_t res0{};
  uint8_t res1{};
  alignas(8) std::array<uint8_t, kCanFdMaxDlen> data{};
};
static_assert(sizeof(CanFdFrame) == 72);

/// Builds a standard (11-bit) data frame. Bytes beyond 8 are a programming error (abort).
CanFrame MakeCanFrame(uint32_t id11, std::initializer_list<uint8_t> bytes);

/// cansend/candump compact text: "601#4018100100000000" (3 hex digits for 11-bit ids, 8 for
/// 29-bit ids, "R" for remote frames). Lower-case hex.
std::string FormatCanFrame(const CanFrame& frame);

/// Parses the cansend syntax "ID#HEX", "ID#R" (upper or lower case, '.' separators allowed).
/// @throws std::invalid_argument naming the text and what is wrong with it.
CanFrame ParseCanFrame(std::string_view text);

bool operator==(const CanFrame& a, const CanFrame& b);

}  // namespace snake::protocol
