// CheckCanFrame / DescribeCanFrame: every frame the profile's encoders make is well formed, the
// texts of a few golden frames (cansend syntax, as can-utils would send them), and the verdicts
// on frames that are not.
#include "snake/protocol/can_decode.h"

#include <gtest/gtest.h>

#include "snake/protocol/lss.h"
#include "snake/protocol/pdo.h"
#include "snake/protocol/sdo.h"

namespace snake::protocol {
namespace {

using canopen::Service;

TEST(CanDecodeTest, EveryEncoderOfTheProfileMakesAWellFormedFrame) {
  std::vector<CanFrame> frames = {
      canopen::EncodeNmt(canopen::NmtCommand::kStart, 0),
      canopen::EncodeNmt(canopen::NmtCommand::kResetCommunication, 7),
      canopen::EncodeSync(),
      canopen::EncodeSync(uint8_t{3}),
      canopen::EncodeHeartbeat(5, canopen::NmtState::kOperational),
      canopen::EncodeEmcy(5, canopen::EmcyForFault(FaultCode::kNone, 0)),
  };
  CanFrame f;
  pdo::EncodeCommand(4, pdo::CyclicCommand{}, &f);
  frames.push_back(f);
  pdo::MotionFeedback motion;
  motion.position_rad = 0.5f;
  motion.velocity_rad_s = 0;
  motion.torque_Nm = 1;
  pdo::EncodeMotion(4, motion, &f);
  frames.push_back(f);
  pdo::ImuFeedback imu;
  imu.accel_m_s2 = {0, 0, 9.8f};
  imu.gyro_rad_s = {0, 0, 0};
  pdo::EncodeImu(4, imu, &f);
  frames.push_back(f);
  pdo::PowerFeedback power;
  power.motor_current_A = 1;
  power.bus_voltage_V = 24;
  power.winding_temperature_C = 40;
  power.board_temperature_C = 35;
  pdo::EncodePower(4, power, &f);
  frames.push_back(f);
  pdo::SpringFeedback spring;
  spring.deflection_rad = 0.01f;
  spring.motor_position_rad = 0.5f;
  pdo::EncodeSpring(4, spring, &f);
  frames.push_back(f);
  sdo::Message up;
  up.command = sdo::Command::kUploadInitiate;
  up.index = 0x1018;
  up.subindex = 1;
  frames.push_back(sdo::Encode(sdo::Direction::kClientToServer, 9, up));
  lss::Message lss;
  lss.cs = lss::Cs::kSwitchGlobal;
  frames.push_back(lss::EncodeRequest(lss));
  for (const CanFrame& frame : frames) {
    const CanFrameCheck c = CheckCanFrame(frame);
    EXPECT_EQ(c.status, DecodeStatus::kOk) << FormatCanFrame(frame) << ": " << DescribeCanFrame(frame);
    EXPECT_NE(c.cob.service, Service::kUnknown) << FormatCanFrame(frame);
  }
}

TEST(CanDecodeTest, GoldenFramesInCansendSyntax) {
  // An SDO upload of the identity's vendor-ID (0x1018:1) from node 1, and the reply of a module
  // whose vendor-ID is 0x53454153: CiA 301 expedited upload, 4 bytes (command byte 0x43).
  EXPECT_EQ(DescribeCanFrame(ParseCanFrame("601#4018100100000000")), "SDO-rx node 1: upload-initiate 0x1018:1");
  EXPECT_EQ(DescribeCanFrame(ParseCanFrame("581#4318100153414553")),
            "SDO-tx node 1: upload-initiate 0x1018:1 expedited 53414553");
  EXPECT_EQ(DescribeCanFrame(ParseCanFrame("000#0100")), "NMT: start all nodes");
  EXPECT_EQ(DescribeCanFrame(ParseCanFrame("705#05")), "HEARTBEAT node 5: operational");
  const CanFrameCheck sync = CheckCanFrame(ParseCanFrame("080#"));
  EXPECT_EQ(sync.cob.service, Service::kSync);
  EXPECT_EQ(sync.status, DecodeStatus::kOk);
  const CanFrameCheck lss = CheckCanFrame(ParseCanFrame("7E5#0401000000000000"));
  EXPECT_EQ(lss.cob.service, Service::kLssMaster);
  EXPECT_EQ(lss.status, DecodeStatus::kOk);
}

TEST(CanDecodeTest, FramesOutsideTheProfileOrMalformedAreNamed) {
  // NMT needs two bytes.
  EXPECT_EQ(CheckCanFrame(ParseCanFrame("000#01")).status, DecodeStatus::kBadLength);
  EXPECT_EQ(DescribeCanFrame(ParseCanFrame("000#01")), "NMT: bad length");
  // The profile maps RPDO1 only.
  EXPECT_EQ(CheckCanFrame(ParseCanFrame("305#0000000000000000")).status, DecodeStatus::kUnsupported);
  // Extended identifiers and error frames are not CiA 301 frames.
  EXPECT_EQ(CheckCanFrame(ParseCanFrame("12345678#00")).status, DecodeStatus::kUnsupported);
  CanFrame err;
  err.can_id = kCanErrFlag | 0x40;
  err.len = 8;
  EXPECT_EQ(CheckCanFrame(err).status, DecodeStatus::kUnsupported);
  EXPECT_EQ(DescribeCanFrame(err).find("error frame") != std::string::npos, true) << DescribeCanFrame(err);
}

}  // namespace
}  // namespace snake::protocol
