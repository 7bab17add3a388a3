#include "snake/protocol/canopen.h"

#include <gtest/gtest.h>

namespace snake::protocol::canopen {
namespace {

std::string Hex(const CanFrame& f) { return FormatCanFrame(f); }

TEST(CanopenTest, CobIdsOfThePredefinedConnectionSet) {
  EXPECT_EQ(CobId(FunctionCode::kTpdo1, 5), 0x185u);
  EXPECT_EQ(CobId(FunctionCode::kRpdo1, 5), 0x205u);
  EXPECT_EQ(CobId(FunctionCode::kTpdo4, 127), 0x4ffu);
  EXPECT_EQ(CobId(FunctionCode::kSdoTx, 1), 0x581u);
  EXPECT_EQ(CobId(FunctionCode::kSdoRx, 1), 0x601u);
  EXPECT_EQ(CobId(FunctionCode::kHeartbeat, 16), 0x710u);
  EXPECT_EQ(CobId(FunctionCode::kEmcy, 3), 0x083u);
}

TEST(CanopenTest, ClassifiesEveryService) {
  struct Case {
    uint32_t id;
    Service service;
    uint8_t node;
    uint8_t pdo;
  };
  const Case cases[] = {
      {0x000, Service::kNmt, 0, 0},        {0x080, Service::kSync, 0, 0},
      {0x081, Service::kEmcy, 1, 0},       {0x0ff, Service::kEmcy, 127, 0},
      {0x100, Service::kTime, 0, 0},       {0x181, Service::kTpdo, 1, 1},
      {0x205, Service::kRpdo, 5, 1},       {0x290, Service::kTpdo, 16, 2},
      {0x30a, Service::kRpdo, 10, 2},      {0x3b0, Service::kTpdo, 48, 3},
      {0x47f, Service::kRpdo, 127, 3},     {0x4a0, Service::kTpdo, 32, 4},
      {0x501, Service::kRpdo, 1, 4},       {0x585, Service::kSdoTx, 5, 0},
      {0x605, Service::kSdoRx, 5, 0},      {0x705, Service::kHeartbeat, 5, 0},
      {0x7e4, Service::kLssSlave, 0, 0},   {0x7e5, Service::kLssMaster, 0, 0},
      {0x180, Service::kUnknown, 0, 0},    {0x700, Service::kUnknown, 0, 0},
      {0x800, Service::kUnknown, 0, 0},    {0x7e6, Service::kUnknown, 0, 0},
  };
  for (const Case& c : cases) {
    const CobIdInfo info = ClassifyCobId(c.id);
    EXPECT_EQ(info.service, c.service) << std::hex << c.id;
    EXPECT_EQ(info.node_id, c.node) << std::hex << c.id;
    EXPECT_EQ(info.pdo_number, c.pdo) << std::hex << c.id;
  }
}

TEST(CanopenTest, NmtGoldenFrames) {
  EXPECT_EQ(Hex(EncodeNmt(NmtCommand::kStart, 0)), "000#0100");
  EXPECT_EQ(Hex(EncodeNmt(NmtCommand::kStop, 5)), "000#0205");
  EXPECT_EQ(Hex(EncodeNmt(NmtCommand::kEnterPreOperational, 0)), "000#8000");
  EXPECT_EQ(Hex(EncodeNmt(NmtCommand::kResetNode, 127)), "000#817f");
  EXPECT_EQ(Hex(EncodeNmt(NmtCommand::kResetCommunication, 0)), "000#8200");
}

TEST(CanopenTest, NmtDecodeRoundTripAndErrors) {
  for (NmtCommand c : {NmtCommand::kStart, NmtCommand::kStop, NmtCommand::kEnterPreOperational,
                       NmtCommand::kResetNode, NmtCommand::kResetCommunication}) {
    NmtCommand back{};
    uint8_t node = 99;
    ASSERT_EQ(DecodeNmt(EncodeNmt(c, 7), &back, &node), DecodeStatus::kOk);
    EXPECT_EQ(back, c);
    EXPECT_EQ(node, 7);
  }
  NmtCommand c;
  uint8_t node;
  EXPECT_EQ(DecodeNmt(ParseCanFrame("000#01"), &c, &node), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeNmt(ParseCanFrame("000#0300"), &c, &node), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeNmt(ParseCanFrame("000#0180"), &c, &node), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeNmt(ParseCanFrame("001#0100"), &c, &node), DecodeStatus::kWrongId);
}

TEST(CanopenTest, HeartbeatGoldenFramesAndDecode) {
  EXPECT_EQ(Hex(EncodeHeartbeat(5, NmtState::kBootUp)), "705#00");
  EXPECT_EQ(Hex(EncodeHeartbeat(5, NmtState::kOperational)), "705#05");
  EXPECT_EQ(Hex(EncodeHeartbeat(16, NmtState::kPreOperational)), "710#7f");
  EXPECT_EQ(Hex(EncodeHeartbeat(1, NmtState::kStopped)), "701#04");
  uint8_t node = 0;
  NmtState s{};
  ASSERT_EQ(DecodeHeartbeat(ParseCanFrame("710#7f"), &node, &s), DecodeStatus::kOk);
  EXPECT_EQ(node, 16);
  EXPECT_EQ(s, NmtState::kPreOperational);
  // Node guarding toggles bit 7; the state is the low 7 bits.
  ASSERT_EQ(DecodeHeartbeat(ParseCanFrame("710#85"), &node, &s), DecodeStatus::kOk);
  EXPECT_EQ(s, NmtState::kOperational);
  EXPECT_EQ(DecodeHeartbeat(ParseCanFrame("710#06"), &node, &s), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeHeartbeat(ParseCanFrame("710#0500"), &node, &s), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeHeartbeat(ParseCanFrame("700#05"), &node, &s), DecodeStatus::kWrongId);
}

TEST(CanopenTest, SyncGoldenFramesAndDecode) {
  EXPECT_EQ(Hex(EncodeSync()), "080#");
  EXPECT_EQ(Hex(EncodeSync(7)), "080#07");
  std::optional<uint8_t> counter = 3;
  ASSERT_EQ(DecodeSync(ParseCanFrame("080#"), &counter), DecodeStatus::kOk);
  EXPECT_FALSE(counter.has_value());
  ASSERT_EQ(DecodeSync(ParseCanFrame("080#f0"), &counter), DecodeStatus::kOk);
  EXPECT_EQ(counter, 240);
  EXPECT_EQ(DecodeSync(ParseCanFrame("080#00"), &counter), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeSync(ParseCanFrame("080#f1"), &counter), DecodeStatus::kOutOfRange);
  EXPECT_EQ(DecodeSync(ParseCanFrame("080#0102"), &counter), DecodeStatus::kBadLength);
}

// EMCY for over-temperature on node 3 while it is the only active fault:
// 0x4210 (LE 10 42), error register temperature|generic = 0x09, manufacturer [code 1, mask 1].
TEST(CanopenTest, EmcyGoldenFrames) {
  EXPECT_EQ(Hex(EncodeEmcy(3, EmcyForFault(FaultCode::kOverTemperature, 0x1))),
            "083#1042090101000000");
  // Under-voltage with over-temperature still latched: mask 0x11.
  EXPECT_EQ(Hex(EncodeEmcy(3, EmcyForFault(FaultCode::kUnderVoltage, 0x11))),
            "083#2032050511000000");
  // Error reset: all faults cleared.
  EXPECT_EQ(Hex(EncodeEmcy(3, EmcyForFault(FaultCode::kNone, 0))), "083#0000000000000000");
}

TEST(CanopenTest, EmcyRoundTripsEveryFaultCode) {
  for (uint32_t v = 0; v < 64; ++v) {
    if (!IsKnownFaultCode(v)) continue;
    const auto code = static_cast<FaultCode>(v);
    const Emcy e = EmcyForFault(code, FaultMaskBit(code));
    uint8_t node = 0;
    Emcy back;
    ASSERT_EQ(DecodeEmcy(EncodeEmcy(9, e), &node, &back), DecodeStatus::kOk);
    EXPECT_EQ(node, 9);
    EXPECT_EQ(FaultFromEmcy(back), code) << FaultName(code);
  }
}

// A device that is not a snaked module sends plain CiA 301 codes; they map by class.
TEST(CanopenTest, ForeignEmcyMapsByErrorCodeClass) {
  const auto from = [](uint16_t code) {
    Emcy e;
    e.error_code = code;
    return FaultFromEmcy(e);
  };
  EXPECT_EQ(from(0x4310), FaultCode::kOverTemperature);
  EXPECT_EQ(from(0x2310), FaultCode::kOverCurrent);
  EXPECT_EQ(from(0x3220), FaultCode::kUnderVoltage);
  EXPECT_EQ(from(0x3210), FaultCode::kOverVoltage);
  EXPECT_EQ(from(0x7310), FaultCode::kOutputEncoder);
  EXPECT_EQ(from(0x8130), FaultCode::kCommandExpired);
  EXPECT_EQ(from(0x8110), FaultCode::kCommunication);
  EXPECT_EQ(from(0x5000), FaultCode::kInternal);
  EXPECT_EQ(from(0x0000), FaultCode::kNone);
  // A manufacturer byte that disagrees with the error code is not trusted.
  Emcy e;
  e.error_code = 0x2310;
  e.manufacturer[0] = static_cast<uint8_t>(FaultCode::kOverTemperature);
  EXPECT_EQ(FaultFromEmcy(e), FaultCode::kOverCurrent);
}

TEST(CanopenTest, EmcyDecodeErrors) {
  uint8_t node = 0;
  Emcy e;
  EXPECT_EQ(DecodeEmcy(ParseCanFrame("083#104209"), &node, &e), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeEmcy(ParseCanFrame("080#"), &node, &e), DecodeStatus::kWrongId);
}

}  // namespace
}  // namespace snake::protocol::canopen
