#include "snake/protocol/can_frame.h"

#include <linux/can.h>

#include <cstddef>
#include <cstring>
#include <stdexcept>

#include <gtest/gtest.h>

namespace snake::protocol {
namespace {

// The whole point of CanFrame: the same bytes as the kernel's struct, so SocketCAN and the
// Unix-socket hub can move frames with memcpy.
static_assert(sizeof(CanFrame) == sizeof(struct can_frame));
static_assert(offsetof(CanFrame, can_id) == offsetof(struct can_frame, can_id));
static_assert(offsetof(CanFrame, len) == offsetof(struct can_frame, len));
static_assert(offsetof(CanFrame, data) == offsetof(struct can_frame, data));
static_assert(alignof(CanFrame) == alignof(struct can_frame));
static_assert(sizeof(CanFdFrame) == sizeof(struct canfd_frame));
static_assert(offsetof(CanFdFrame, data) == offsetof(struct canfd_frame, data));
static_assert(kCanEffFlag == CAN_EFF_FLAG && kCanRtrFlag == CAN_RTR_FLAG &&
              kCanErrFlag == CAN_ERR_FLAG && kCanSffMask == CAN_SFF_MASK &&
              kCanEffMask == CAN_EFF_MASK);

TEST(CanFrameTest, SameBytesAsTheKernelStruct) {
  struct can_frame k {};
  k.can_id = 0x601;
  k.len = 8;
  const uint8_t payload[8] = {0x40, 0x18, 0x10, 0x01, 0, 0, 0, 0};
  std::memcpy(k.data, payload, 8);
  CanFrame f;
  std::memcpy(static_cast<void*>(&f), &k, sizeof f);
  EXPECT_EQ(f.id(), 0x601u);
  EXPECT_EQ(f.len, 8);
  EXPECT_EQ(f.data[1], 0x18);
  EXPECT_FALSE(f.extended());
}

TEST(CanFrameTest, FormatsInCansendSyntax) {
  EXPECT_EQ(FormatCanFrame(MakeCanFrame(0x601, {0x40, 0x18, 0x10, 0x01, 0, 0, 0, 0})),
            "601#4018100100000000");
  EXPECT_EQ(FormatCanFrame(MakeCanFrame(0x080, {})), "080#");
  CanFrame ext;
  ext.can_id = 0x12345678 | kCanEffFlag;
  ext.len = 1;
  ext.data[0] = 0xab;
  EXPECT_EQ(FormatCanFrame(ext), "12345678#ab");
  CanFrame rtr;
  rtr.can_id = 0x701 | kCanRtrFlag;
  EXPECT_EQ(FormatCanFrame(rtr), "701#R");
}

TEST(CanFrameTest, ParseRoundTrips) {
  for (const char* text : {"601#4018100100000000", "080#", "12345678#ab", "701#R", "7e5#5100"}) {
    EXPECT_EQ(FormatCanFrame(ParseCanFrame(text)), text);
  }
  EXPECT_EQ(ParseCanFrame("601#40.18.10.01"), MakeCanFrame(0x601, {0x40, 0x18, 0x10, 0x01}));
}

TEST(CanFrameTest, ParseErrorsNameTheProblem) {
  const auto message = [](const char* text) {
    try {
      ParseCanFrame(text);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_EQ(message("601"), "CAN frame '601': expected ID#DATA (e.g. 601#4018100100)");
  EXPECT_EQ(message("6011#00"),
            "CAN frame '6011#00': identifier must have 3 (11-bit) or 8 (29-bit) hex digits");
  EXPECT_EQ(message("801#00"), "CAN frame '801#00': 11-bit identifier above 0x7ff");
  EXPECT_EQ(message("60g#00"), "CAN frame '60g#00': 'g' in the identifier is not a hex digit");
  EXPECT_EQ(message("601#000102030405060708"), "CAN frame '601#000102030405060708': more than 8 data bytes");
  EXPECT_EQ(message("601#0"), "CAN frame '601#0': hex text: odd number of hex digits (1 characters)");
}

TEST(CanFrameTest, EqualityIgnoresBytesBeyondLength) {
  CanFrame a = MakeCanFrame(0x181, {1, 2});
  CanFrame b = a;
  b.data[5] = 0xff;
  EXPECT_EQ(a, b);
  b.data[1] = 3;
  EXPECT_FALSE(a == b);
}

}  // namespace
}  // namespace snake::protocol
