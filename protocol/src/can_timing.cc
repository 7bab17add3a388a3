#include "snake/protocol/can_timing.h"

#include <array>

namespace snake::protocol {
namespace {

constexpr int kFixedTailBits = 1 + 2 + 7 + 3;  // CRC delimiter, ACK slot+delimiter, EOF, IFS

int StuffedRegionBits(int data_bytes, bool extended) {
  return (extended ? 54 : 34) + 8 * data_bytes;
}

int ClampDataBytes(int n) { return n < 0 ? 0 : (n > 8 ? 8 : n); }

}  // namespace

int UnstuffedFrameBits(int data_bytes, bool extended) {
  return StuffedRegionBits(ClampDataBytes(data_bytes), extended) + kFixedTailBits;
}

int WorstCaseFrameBits(int data_bytes, bool extended) {
  const int stuffed = StuffedRegionBits(ClampDataBytes(data_bytes), extended);
  return stuffed + (stuffed - 1) / 4 + kFixedTailBits;
}

uint16_t CanCrc15(const uint8_t* bits, int num_bits) {
  uint16_t crc = 0;
  for (int i = 0; i < num_bits; ++i) {
    const bool next = ((crc >> 14) & 1u) ^ (bits[i] & 1u);
    crc = static_cast<uint16_t>((crc << 1) & 0x7fff);
    if (next) crc ^= 0x4599;
  }
  return crc;
}

int ExactFrameBits(const CanFrame& frame) {
  // Maximum stuffed region: 54 + 64 = 118 bits plus 15 CRC bits.
  std::array<uint8_t, 160> bits{};
  int n = 0;
  const auto push = [&](uint32_t value, int width) {
    for (int i = width - 1; i >= 0; --i) bits[static_cast<size_t>(n++)] = (value >> i) & 1u;
  };
  const bool rtr = frame.remote();
  const int len = frame.len > 8 ? 8 : frame.len;
  push(0, 1);  // SOF (dominant)
  if (frame.extended()) {
    const uint32_t id = frame.id();
    push(id >> 18, 11);  // base identifier
    push(1, 1);          // SRR (recessive)
    push(1, 1);          // IDE (recessive: extended)
    push(id & 0x3ffff, 18);
    push(rtr ? 1 : 0, 1);
    push(0, 2);  // r1, r0
  } else {
    push(frame.id(), 11);
    push(rtr ? 1 : 0, 1);
    push(0, 2);  // IDE (dominant), r0
  }
  push(static_cast<uint32_t>(len), 4);
  if (!rtr) {
    for (int i = 0; i < len; ++i) push(frame.data[static_cast<size_t>(i)], 8);
  }
  push(CanCrc15(bits.data(), n), 15);

  // Count stuff bits: after 5 equal bits the transmitter inserts one complementary bit, which
  // itself starts the next run.
  int stuff = 0;
  int run = 1;
  uint8_t last = bits[0];
  for (int i = 1; i < n; ++i) {
    if (bits[static_cast<size_t>(i)] == last) {
      if (++run == 5) {
        ++stuff;
        last = static_cast<uint8_t>(!last);  // the stuff bit
        run = 1;
      }
    } else {
      last = bits[static_cast<size_t>(i)];
      run = 1;
    }
  }
  return n + stuff + kFixedTailBits;
}

}  // namespace snake::protocol
