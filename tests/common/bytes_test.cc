#include "snake/common/bytes.h"

#include <gtest/gtest.h>

namespace snake {
namespace {

TEST(BytesTest, LittleEndianLayout) {
  uint8_t b[8] = {};
  StoreLe16(b, 0x1234);
  EXPECT_EQ(b[0], 0x34);
  EXPECT_EQ(b[1], 0x12);
  StoreLe32(b, 0x89abcdef);
  EXPECT_EQ(b[0], 0xef);
  EXPECT_EQ(b[3], 0x89);
  EXPECT_EQ(LoadLe32(b), 0x89abcdefu);
  StoreLe64(b, 0x0102030405060708ull);
  EXPECT_EQ(b[0], 0x08);
  EXPECT_EQ(b[7], 0x01);
  EXPECT_EQ(LoadLe64(b), 0x0102030405060708ull);
  EXPECT_EQ(LoadLe16(b), 0x0708);
}

TEST(BytesTest, FloatRoundTripIsBitExact) {
  uint8_t b[4] = {};
  StoreLeFloat(b, 0.25f);
  EXPECT_EQ(b[0], 0x00);
  EXPECT_EQ(b[1], 0x00);
  EXPECT_EQ(b[2], 0x80);
  EXPECT_EQ(b[3], 0x3e);
  EXPECT_EQ(LoadLeFloat(b), 0.25f);
}

}  // namespace
}  // namespace snake
