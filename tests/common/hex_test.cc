#include "snake/common/hex.h"

#include <stdexcept>

#include <gtest/gtest.h>

namespace snake {
namespace {

TEST(HexTest, FormatsLowerCaseWithoutSeparators) {
  const uint8_t bytes[] = {0x00, 0x01, 0xab, 0xff};
  EXPECT_EQ(ToHex(bytes), "0001abff");
  EXPECT_EQ(ToHex({}), "");
}

TEST(HexTest, ParsesWithSeparators) {
  EXPECT_EQ(ParseHex("00 01:AB.ff"), (std::vector<uint8_t>{0x00, 0x01, 0xab, 0xff}));
  EXPECT_TRUE(ParseHex("").empty());
}

TEST(HexTest, RejectsBadDigitNamingItsOffset) {
  try {
    ParseHex("01zz");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "hex text: 'z' at offset 2 is not a hex digit");
  }
}

TEST(HexTest, RejectsOddLength) {
  EXPECT_THROW(ParseHex("abc"), std::invalid_argument);
}

}  // namespace
}  // namespace snake
