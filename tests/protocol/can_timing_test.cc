#include "snake/protocol/can_timing.h"

#include <random>

#include <gtest/gtest.h>

namespace snake::protocol {
namespace {

// ISO 11898-1 frame lengths, including the 3-bit intermission: 47 + 8n unstuffed bits for a
// standard frame, plus floor((34 + 8n - 1) / 4) stuff bits in the worst case.
TEST(CanTimingTest, WorstCaseMatchesTheFormula) {
  EXPECT_EQ(UnstuffedFrameBits(0, false), 47);
  EXPECT_EQ(UnstuffedFrameBits(8, false), 111);
  EXPECT_EQ(WorstCaseFrameBits(0, false), 47 + 8);    // (34 - 1) / 4 = 8
  EXPECT_EQ(WorstCaseFrameBits(7, false), 103 + 22);  // (90 - 1) / 4 = 22
  EXPECT_EQ(WorstCaseFrameBits(8, false), 135);       // the textbook 135 bits
  EXPECT_EQ(UnstuffedFrameBits(8, true), 131);
  EXPECT_EQ(WorstCaseFrameBits(8, true), 160);        // the textbook 160 bits
  for (int n = 0; n <= 8; ++n) {
    EXPECT_EQ(WorstCaseFrameBits(n, false), 47 + 8 * n + (34 + 8 * n - 1) / 4);
  }
}

// CRC-15/CAN check value: the CRC of the ASCII bytes "123456789" is 0x059e.
TEST(CanTimingTest, Crc15CheckValue) {
  uint8_t bits[72];
  const char* text = "123456789";
  for (int i = 0; i < 9; ++i) {
    for (int b = 0; b < 8; ++b) bits[i * 8 + b] = (static_cast<uint8_t>(text[i]) >> (7 - b)) & 1u;
  }
  EXPECT_EQ(CanCrc15(bits, 72), 0x059e);
}

// All-dominant frame: id 0x000, DLC 0. SOF, identifier, RTR, IDE, r0 and DLC are 19 zero bits
// and the CRC of zeros is zero, so the stuffed region is 34 zeros: one stuff bit after every
// five zeros (each stuff bit is recessive and starts a new run), i.e. floor(34 / 5) = 6.
TEST(CanTimingTest, ExactStuffingOfAnAllZeroFrame) {
  const CanFrame f = MakeCanFrame(0x000, {});
  EXPECT_EQ(ExactFrameBits(f), 34 + 6 + 13);
}

// Random frames (seeded): the exact count always lies between the two bounds.
TEST(CanTimingTest, ExactBitsLieBetweenTheBounds) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 2000; ++trial) {
    CanFrame f;
    const bool ext = trial % 3 == 0;
    f.can_id = ext ? ((static_cast<uint32_t>(rng()) & kCanEffMask) | kCanEffFlag)
                   : (static_cast<uint32_t>(rng()) & kCanSffMask);
    f.len = static_cast<uint8_t>(rng() % 9);
    for (auto& b : f.data) b = static_cast<uint8_t>(rng());
    const int bits = ExactFrameBits(f);
    EXPECT_GE(bits, UnstuffedFrameBits(f.len, ext));
    EXPECT_LE(bits, WorstCaseFrameBits(f.len, ext));
  }
}

// A frame of alternating bits needs no stuffing at all.
TEST(CanTimingTest, AlternatingPatternNeedsFewStuffBits) {
  const CanFrame f = MakeCanFrame(0x555, {0x55, 0x55, 0x55, 0x55});
  const int bits = ExactFrameBits(f);
  // Only the CRC (and the RTR/IDE/r0 run "000" next to DLC 0100) can produce runs of five.
  EXPECT_LE(bits, UnstuffedFrameBits(4, false) + 3);
}

TEST(CanTimingTest, RemoteFramesCarryNoDataBits) {
  CanFrame f = MakeCanFrame(0x701, {});
  f.can_id |= kCanRtrFlag;
  f.len = 8;  // a remote frame requests 8 bytes but carries none
  EXPECT_LE(ExactFrameBits(f), WorstCaseFrameBits(0, false));
}

}  // namespace
}  // namespace snake::protocol
