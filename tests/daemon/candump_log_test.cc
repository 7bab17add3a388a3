#include "snake/daemon/candump_log.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

namespace snake::daemon {
namespace {

CanLogFrame Frame(std::int64_t time_us, std::uint32_t id, std::initializer_list<std::uint8_t> data,
                  bool extended = false) {
  CanLogFrame f;
  f.time_us = time_us;
  f.id = id;
  f.extended = extended;
  f.len = static_cast<std::uint8_t>(data.size());
  std::size_t i = 0;
  for (std::uint8_t b : data) f.data[i++] = b;
  return f;
}

TEST(CandumpLogTest, GoldenLines) {
  EXPECT_EQ(FormatCandumpLine(Frame(1702900000123456, 0x123, {0xDE, 0xAD, 0xBE, 0xEF}), "can0"),
            "(1702900000.123456) can0 123#DEADBEEF\n");
  // Extended IDs have 8 digits; data is upper-case hex without separators.
  EXPECT_EQ(FormatCandumpLine(Frame(1702900000000001, 0x1ABCDEF0, {0x01, 0x0a}, true), "vcan1"),
            "(1702900000.000001) vcan1 1ABCDEF0#010A\n");
  EXPECT_EQ(FormatCandumpLine(Frame(5, 0x7, {}, true), "can0"), "(0000000000.000005) can0 00000007#\n");
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x000, {}), "can0"), "(0000000000.000000) can0 000#\n");
  EXPECT_EQ(FormatCandumpLine(Frame(1, 0x7FF, {0, 1, 2, 3, 4, 5, 6, 0xFF}), "can0"),
            "(0000000000.000001) can0 7FF#00010203040506FF\n");
  // Remote frames: 'R', then the DLC when it is not 0 (can-utils lib.c).
  CanLogFrame rtr = Frame(1702900000500000, 0x701, {});
  rtr.rtr = true;
  EXPECT_EQ(FormatCandumpLine(rtr, "can0"), "(1702900000.500000) can0 701#R\n");
  rtr.len = 8;
  EXPECT_EQ(FormatCandumpLine(rtr, "can0"), "(1702900000.500000) can0 701#R8\n");
}

TEST(CandumpLogTest, InvalidFramesAreNotFormatted) {
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x800, {}), "can0"), "");  // 11-bit overflow
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x20000000, {}, true), "can0"), "");
  CanLogFrame too_long = Frame(0, 0x1, {});
  too_long.len = 9;
  EXPECT_EQ(FormatCandumpLine(too_long, "can0"), "");
  EXPECT_EQ(FormatCandumpLine(Frame(-1, 0x1, {}), "can0"), "");
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x1, {}), ""), "");
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x1, {}), "can 0"), "");
  EXPECT_EQ(FormatCandumpLine(Frame(0, 0x1, {}), "a_very_long_ifname"), "");
}

void ExpectSame(const CanLogFrame& a, const CanLogFrame& b) {
  EXPECT_EQ(a.time_us, b.time_us);
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(a.extended, b.extended);
  EXPECT_EQ(a.rtr, b.rtr);
  EXPECT_EQ(a.len, b.len);
  if (!a.rtr) {
    for (std::size_t i = 0; i < a.len; ++i) EXPECT_EQ(a.data[i], b.data[i]) << "byte " << i;
  }
}

TEST(CandumpLogTest, ParseRoundTrip) {
  std::vector<CanLogFrame> frames = {
      Frame(1702900000123456, 0x123, {0xDE, 0xAD, 0xBE, 0xEF}),
      Frame(1702900000000001, 0x1ABCDEF0, {0x01, 0x0a}, true),
      Frame(0, 0x000, {}),
      Frame(99, 0x7FF, {0, 1, 2, 3, 4, 5, 6, 0xFF}),
      Frame(1, 0x1FFFFFFF, {0x80}, true),
  };
  CanLogFrame rtr = Frame(1702900000500000, 0x701, {});
  rtr.rtr = true;
  rtr.len = 3;
  frames.push_back(rtr);
  for (const CanLogFrame& f : frames) {
    const std::string line = FormatCandumpLine(f, "can0");
    const CandumpParse p = ParseCandumpLine(line);
    ASSERT_TRUE(p.ok) << line << ": " << p.error;
    EXPECT_EQ(p.interface, "can0");
    ExpectSame(p.frame, f);
    EXPECT_EQ(FormatCandumpLine(p.frame, p.interface), line);
  }
}

TEST(CandumpLogTest, ParsesWhatCandumpAndCanplayerAccept) {
  // Lower-case hex and '.' between bytes are accepted by can-utils' parse_canframe.
  CandumpParse p = ParseCandumpLine("(1702900000.123456) can0 12a#de.ad.be.ef\r\n");
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.frame.id, 0x12Au);
  EXPECT_EQ(p.frame.len, 4);
  EXPECT_EQ(p.frame.data[3], 0xEF);
  p = ParseCandumpLine("(1702900000.123456)   can0   123#R");
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_TRUE(p.frame.rtr);
  EXPECT_EQ(p.frame.len, 0);
}

TEST(CandumpLogTest, BadLinesAreRejectedWithAReason) {
  const std::pair<const char*, const char*> cases[] = {
      {"", "expected '(' and a timestamp at the start"},
      {"1702900000.123456 can0 123#00", "expected '(' and a timestamp at the start"},
      {"(.123456) can0 123#00", "timestamp has no seconds"},
      {"(1702900000) can0 123#00", "expected '.' between the timestamp's seconds and microseconds"},
      {"(1702900000.1234) can0 123#00", "timestamp microseconds must have 6 digits"},
      // Found by fuzz_daemon_text: 40 digits overflowed the accumulator before the count was checked.
      {"(170000.1234544444444444444444444444444444444444) can0 123#00", "timestamp microseconds must have 6 digits"},
      {"(1702900000.123456 can0 123#00", "expected ')' after the timestamp"},
      {"(1702900000.123456)can0 123#00", "expected a space after the timestamp"},
      {"(1702900000.123456) can0", "missing frame after the interface name"},
      {"(1702900000.123456) can0 12300", "frame '12300' has no '#'"},
      {"(1702900000.123456) can0 1234#00", "CAN ID '1234' must have 3 (standard) or 8 (extended) hex digits"},
      {"(1702900000.123456) can0 12G#00", "CAN ID '12G' is not hexadecimal"},
      {"(1702900000.123456) can0 800#00", "standard CAN ID '800' exceeds 7FF"},
      {"(1702900000.123456) can0 40000000#00", "extended CAN ID '40000000' exceeds 1FFFFFFF"},
      {"(1702900000.123456) can0 20000004#0000080000000000", "error frames are not supported"},
      {"(1702900000.123456) can0 123##1DEAD", "CAN FD frames are not supported"},
      {"(1702900000.123456) can0 123#DEA", "data 'DEA' has an odd number of hex digits"},
      {"(1702900000.123456) can0 123#XY", "data 'XY' is not hexadecimal"},
      {"(1702900000.123456) can0 123#000102030405060708", "data '000102030405060708' is longer than 8 bytes"},
      {"(1702900000.123456) can0 123#R9", "remote frame DLC '9' is not 0..8"},
      {"(1702900000.123456) can0 123#R12", "remote frame 'R12' has trailing characters"},
      {"(1702900000.123456) can0 123#00 T", "data '00 T' is not hexadecimal"},
  };
  for (const auto& [line, reason] : cases) {
    const CandumpParse p = ParseCandumpLine(line);
    EXPECT_FALSE(p.ok) << line;
    EXPECT_EQ(p.error, reason) << line;
  }
}

TEST(CandumpLogTest, WriterAppendsLinesToAFile) {
  const std::string path = ::testing::TempDir() + "candump_writer_" + std::to_string(::getpid()) + ".log";
  std::remove(path.c_str());
  {
    CandumpLogWriter dut(path, "can1");
    EXPECT_TRUE(dut.Write(Frame(1702900000123456, 0x123, {0xDE, 0xAD, 0xBE, 0xEF})));
    EXPECT_FALSE(dut.Write(Frame(0, 0x800, {})));  // invalid: nothing written
    EXPECT_TRUE(dut.Write(Frame(1702900000123457, 0x1ABCDEF0, {}, true)));
    EXPECT_EQ(dut.lines_written(), 2u);
  }
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(),
            "(1702900000.123456) can1 123#DEADBEEF\n"
            "(1702900000.123457) can1 1ABCDEF0#\n");
  std::remove(path.c_str());
  EXPECT_THROW(CandumpLogWriter("/nonexistent-dir/x.log", "can0"), std::runtime_error);
  EXPECT_THROW(CandumpLogWriter(path, ""), std::invalid_argument);
}

// Several CAN chains: each frame's line names the interface of the bus it was on.
TEST(CandumpLogTest, WriterNamesEachFramesBus) {
  const std::string path = ::testing::TempDir() + "candump_buses_" + std::to_string(::getpid()) + ".log";
  std::remove(path.c_str());
  {
    CandumpLogWriter dut(path, std::vector<std::string>{"can0", "can1"});
    CanLogFrame a = Frame(1702900000000001, 0x181, {0x01});
    CanLogFrame b = Frame(1702900000000002, 0x181, {0x02});
    b.bus = 1;
    CanLogFrame c = Frame(1702900000000003, 0x181, {0x03});
    c.bus = 2;  // no such bus: refused, nothing written
    EXPECT_TRUE(dut.Write(a));
    EXPECT_TRUE(dut.Write(b));
    EXPECT_FALSE(dut.Write(c));
  }
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(),
            "(1702900000.000001) can0 181#01\n"
            "(1702900000.000002) can1 181#02\n");
  std::remove(path.c_str());
  EXPECT_THROW(CandumpLogWriter(path, std::vector<std::string>{}), std::invalid_argument);
  EXPECT_THROW(CandumpLogWriter(path, std::vector<std::string>{"can0", "can0"}), std::invalid_argument);
}

// can-utils itself reads what the writer wrote: log2long parses a candump -l file with the same
// lib.c parse_canframe() that canplayer uses (canplayer itself needs AF_CAN, which this kernel
// lacks). Skipped when can-utils is not installed.
TEST(CandumpLogTest, CanUtilsLog2longParsesTheWritersFile) {
  if (::access("/usr/bin/log2long", X_OK) != 0) GTEST_SKIP() << "can-utils' log2long is not installed";
  const std::string path = ::testing::TempDir() + "candump_log2long_" + std::to_string(::getpid()) + ".log";
  std::remove(path.c_str());
  {
    CandumpLogWriter dut(path, "can0");
    ASSERT_TRUE(dut.Write(Frame(1702900000123456, 0x123, {0xDE, 0xAD, 0xBE, 0xEF})));
    ASSERT_TRUE(dut.Write(Frame(1702900000123457, 0x1ABCDEF0, {0x01, 0x0A}, true)));
    CanLogFrame rtr = Frame(1702900000500000, 0x701, {});
    rtr.rtr = true;
    ASSERT_TRUE(dut.Write(rtr));
    rtr.len = 8;
    ASSERT_TRUE(dut.Write(rtr));
    ASSERT_TRUE(dut.Write(Frame(1, 0x7FF, {})));
  }
  const std::string command = "/usr/bin/log2long < '" + path + "'";
  std::FILE* pipe = ::popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  char buf[256];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) output += buf;
  EXPECT_EQ(::pclose(pipe), 0);
  std::remove(path.c_str());
  EXPECT_EQ(output,
            "(1702900000.123456)  can0       123   [4]  DE AD BE EF               '....'\n"
            "(1702900000.123457)  can0  1ABCDEF0   [2]  01 0A                     '..'\n"
            "(1702900000.500000)  can0       701   [0]  remote request\n"
            "(1702900000.500000)  can0       701   [8]  remote request\n"
            "(0000000000.000001)  can0       7FF   [0]                            ''\n");
}

}  // namespace
}  // namespace snake::daemon
