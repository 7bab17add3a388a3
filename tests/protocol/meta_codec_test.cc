#include "snake/protocol/meta_codec.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include "snake/common/hex.h"
#include "snake/protocol/framing.h"
#include "snake/testing/limit_malloc.h"

namespace snake::protocol {
namespace {

using google::protobuf::util::MessageDifferencer;
using Bytes = std::vector<uint8_t>;

Bytes Encode(const v1::MetaMessage& m) {
  Bytes out(kMaxMetaBytes);
  const MetaResult r = EncodeMeta(m, out);
  EXPECT_TRUE(r.ok()) << r.ToString();
  out.resize(r.size);
  return out;
}

// A message with every sub-message and every field set, for round trips.
v1::MetaMessage Everything() {
  return ParseMetaText(R"pb(
    header { protocol_version: PROTOCOL_VERSION_1 sequence: 7 ack_sequence: 6
             host_tx_time_us: 1000 module_rx_time_us: 2000 module_tx_time_us: 2050 client_id: 3 }
    command {
      position_rad: 0.5 velocity_rad_s: -1.0 torque_nm: 0.25 feedforward_torque_nm: 0.1 pwm: 0.2
      gains {
        position { kp: 5 ki: 0.1 kd: 0.01 deadzone: 0.01 punch: 0.1 output_max: 12
                   integral_limit: 12 d_on_measurement: false }
        velocity { kp: 0.5 output_max: 12 }
        torque { kp: 0.75 kd: 0.0524 output_max: 1 d_on_measurement: true }
        spring_constant_nm_per_rad: 8 deflection_offset_rad: 0.01 torque_feedforward_pwm_per_nm: 0.1488
      }
      command_lifetime_ms: 250 lifetime_policy: LIFETIME_POLICY_HOLD_POSITION
      led { red: 255 green: 10 blue: 0 override: true }
    }
    request { info: true feedback: true reset: false clear_fault: true identify_ms: 500
              save_settings: false }
    feedback {
      position_rad: 0.49 velocity_rad_s: -0.9 torque_nm: 0.2 deflection_rad: 0.025
      motor_position_rad: 0.515 motor_current_a: 0.1 bus_voltage_v: 48 board_temperature_c: 31
      winding_temperature_c: 40 accelerometer_m_s2 { x: 0 y: 0.1 z: 9.8 }
      gyro_rad_s { x: 0.01 y: 0 z: -0.02 } fault_flags: 1 limit_flags: 2
      position_command_rad: 0.5 velocity_command_rad_s: -1 torque_command_nm: 0.25 pwm: 0.3
    }
    info {
      identity { serial: 12345 mac: 0x02534e4b0001 ipv4: 0x7f000011 vendor_id: 0x53454153
                 product_code: 1 revision: 65536 type: MODULE_TYPE_HEAD }
      hardware_version: "B" firmware_version: "0.1.0"
      proximal { identity { serial: 1 } remote_port: PORT_DISTAL age_ms: 40 link_invalid: false }
      distal { identity { serial: 2 } remote_port: PORT_PROXIMAL age_ms: 60 }
      boot_count: 3 uptime_ms: 123456
      gains { torque { kp: 0.75 } }
      command_lifetime_ms: 250 lifetime_policy: LIFETIME_POLICY_ZERO_TORQUE chain_index: 0
    }
    link_announce { identity { serial: 12345 } port: PORT_DISTAL chain_index: 0 }
    rejection { code: REJECT_CODE_OUT_OF_RANGE field: "command.pwm" detail: "x"
                fault: FAULT_CODE_OVER_TEMPERATURE }
  )pb");
}

TEST(MetaCodecTest, RoundTripsEverySubMessage) {
  const v1::MetaMessage m = Everything();
  const Bytes wire = Encode(m);
  v1::MetaMessage back;
  const MetaResult r = DecodeMeta(wire, &back);
  ASSERT_TRUE(r.ok()) << r.ToString();
  EXPECT_EQ(r.size, wire.size());
  EXPECT_TRUE(MessageDifferencer::Equals(m, back));
  // Each sub-message alone travels too ("any subset in one packet").
  for (int field = 1; field <= 7; ++field) {
    v1::MetaMessage one = m;
    const auto* d = one.GetDescriptor();
    for (int f = 0; f < d->field_count(); ++f) {
      if (d->field(f)->number() != field) one.GetReflection()->ClearField(&one, d->field(f));
    }
    v1::MetaMessage one_back;
    ASSERT_TRUE(DecodeMeta(Encode(one), &one_back).ok()) << field;
    EXPECT_TRUE(MessageDifferencer::Equals(one, one_back)) << field;
  }
}

// Golden bytes: `command { position_rad: 0.25 }` is field 2 (length-delimited, 5 bytes)
// holding field 1 as fixed32 0x3e800000.
TEST(MetaCodecTest, GoldenBytes) {
  v1::MetaMessage m;
  m.mutable_command()->set_position_rad(0.25f);
  EXPECT_EQ(ToHex(Encode(m)), "12050d0000803e");
  v1::MetaMessage h;
  h.mutable_header()->set_protocol_version(v1::PROTOCOL_VERSION_1);
  h.mutable_header()->set_sequence(300);
  EXPECT_EQ(ToHex(Encode(h)), "0a050801" "10ac02");
  v1::MetaMessage r;
  r.mutable_request()->set_feedback(true);
  EXPECT_EQ(ToHex(Encode(r)), "1a021001");
}

// T24: absent means "no change", an explicit zero is a value. After decoding, presence is
// exactly what the sender set.
TEST(MetaCodecTest, PresenceSurvivesTheWire) {
  v1::MetaMessage m;
  m.mutable_command()->mutable_gains()->mutable_position()->set_kp(5);
  v1::MetaMessage back;
  ASSERT_TRUE(DecodeMeta(Encode(m), &back).ok());
  EXPECT_TRUE(back.command().gains().position().has_kp());
  EXPECT_FALSE(back.command().gains().position().has_ki());
  EXPECT_FALSE(back.command().has_velocity_rad_s());
  EXPECT_FALSE(back.command().gains().has_torque());

  v1::MetaMessage zero;
  zero.mutable_command()->set_velocity_rad_s(0.0f);
  ASSERT_TRUE(DecodeMeta(Encode(zero), &back).ok());
  EXPECT_TRUE(back.command().has_velocity_rad_s());
  EXPECT_EQ(back.command().velocity_rad_s(), 0.0f);
  EXPECT_FALSE(back.command().has_position_rad());

  // NaN = "not commanded" is a legal value that survives too.
  v1::MetaMessage nan;
  nan.mutable_command()->set_torque_nm(std::numeric_limits<float>::quiet_NaN());
  ASSERT_TRUE(DecodeMeta(Encode(nan), &back).ok());
  EXPECT_TRUE(std::isnan(back.command().torque_nm()));
}

// Forward compatibility: fields from a newer schema are kept and ignored.
TEST(MetaCodecTest, UnknownFieldsAreTolerated) {
  Bytes wire = Encode(Everything());
  const Bytes unknown = {0xa8, 0x06, 0x2a,              // field 101, varint 42
                         0xb2, 0x06, 0x03, 'n', 'e', 'w'};  // field 102, "new"
  wire.insert(wire.end(), unknown.begin(), unknown.end());
  v1::MetaMessage back;
  ASSERT_TRUE(DecodeMeta(wire, &back).ok());
  EXPECT_EQ(back.GetReflection()->GetUnknownFields(back).field_count(), 2);
  EXPECT_EQ(back.header().sequence(), 7u);
  // Re-encoding keeps them, so a bridge passes them on untouched.
  const Bytes again = Encode(back);
  EXPECT_EQ(again.size(), wire.size());
}

TEST(MetaCodecTest, ValidationNamesTheFieldAndTheRange) {
  const auto check = [](const char* text, MetaStatus status, const char* field) {
    const v1::MetaMessage m = ParseMetaText(text);
    const MetaResult r = ValidateMeta(m);
    EXPECT_EQ(r.status, status) << text;
    EXPECT_STREQ(r.field, field) << text;
    Bytes out(kMaxMetaBytes);
    EXPECT_EQ(EncodeMeta(m, out).status, status) << "encode must refuse what decode refuses";
    return r;
  };
  const MetaResult kp = check("command { gains { torque { kp: -1 } } }", MetaStatus::kOutOfRange,
                              "command.gains.torque.kp");
  EXPECT_EQ(kp.ToString(),
            "out of range: command.gains.torque.kp = -1 (must be finite and in [0, 1000])");
  check("command { position_rad: 4 }", MetaStatus::kOutOfRange, "command.position_rad");
  check("command { velocity_rad_s: inf }", MetaStatus::kOutOfRange, "command.velocity_rad_s");
  check("command { pwm: 1.5 }", MetaStatus::kOutOfRange, "command.pwm");
  check("command { command_lifetime_ms: 60001 }", MetaStatus::kOutOfRange,
        "command.command_lifetime_ms");
  check("command { lifetime_policy: LIFETIME_POLICY_UNSPECIFIED }", MetaStatus::kOutOfRange,
        "command.lifetime_policy");
  check("command { led { green: 256 } }", MetaStatus::kOutOfRange, "command.led.green");
  check("command { gains { spring_constant_nm_per_rad: 0 } }", MetaStatus::kOutOfRange,
        "command.gains.spring_constant_nm_per_rad");
  check("command { gains { position { deadzone: nan } } }", MetaStatus::kOutOfRange,
        "command.gains.position.deadzone");
  check("request { identify_ms: 70000 }", MetaStatus::kOutOfRange, "request.identify_ms");
  check("feedback { gyro_rad_s { z: -inf } }", MetaStatus::kOutOfRange, "feedback.gyro_rad_s.z");
  check("info { identity { mac: 0x1000000000000 } }", MetaStatus::kOutOfRange, "info.identity.mac");
  check("info { distal { remote_port: PORT_UNSPECIFIED } }", MetaStatus::kOutOfRange,
        "info.distal.remote_port");
  check("link_announce { port: PORT_UNSPECIFIED }", MetaStatus::kOutOfRange, "link_announce.port");
  check("header { protocol_version: PROTOCOL_VERSION_UNSPECIFIED }",
        MetaStatus::kUnsupportedVersion, "header.protocol_version");
  // Feedback may report NaN (sensor not available); a command may send NaN (not commanded).
  check("feedback { position_rad: nan } command { torque_nm: nan }", MetaStatus::kOk, "");
}

TEST(MetaCodecTest, UnknownEnumNumbersAreOutOfRange) {
  // proto3 enums are open: a number from the future parses, and validation refuses it.
  const Bytes wire = {0x12, 0x02, 0x40, 0x09};  // command { lifetime_policy: 9 }
  v1::MetaMessage m;
  const MetaResult r = DecodeMeta(wire, &m);
  EXPECT_EQ(r.status, MetaStatus::kOutOfRange);
  EXPECT_STREQ(r.field, "command.lifetime_policy");
  EXPECT_EQ(r.value, 9);
}

TEST(MetaCodecTest, MalformedAndOversizeInput) {
  v1::MetaMessage m;
  EXPECT_EQ(DecodeMeta(ParseHex("12ff"), &m).status, MetaStatus::kMalformed);  // truncated
  EXPECT_EQ(DecodeMeta(ParseHex("0f"), &m).status, MetaStatus::kMalformed);    // wire type 7
  EXPECT_EQ(DecodeMeta(Bytes(kMaxMetaBytes + 1, 0), &m).status, MetaStatus::kTooLarge);
  EXPECT_TRUE(DecodeMeta({}, &m).ok());  // the empty message is valid: it asks nothing

  v1::MetaMessage big;
  big.mutable_info()->set_firmware_version(std::string(2000, 'x'));
  Bytes out(4096);
  EXPECT_EQ(EncodeMeta(big, out).status, MetaStatus::kTooLarge);
  EXPECT_TRUE(EncodeMeta(big, out, 4096).ok());  // TCP bulk transfers may allow more
  Bytes small(3);
  v1::MetaMessage cmd;
  cmd.mutable_command()->set_position_rad(0.25f);
  EXPECT_EQ(EncodeMeta(cmd, small).status, MetaStatus::kBufferTooSmall);
}

// T25 at the codec level: the same payload bytes through every framing decode to the same
// message.
TEST(MetaCodecTest, SamePayloadOnEveryFraming) {
  const Bytes payload = Encode(Everything());
  Bytes serial(SerialFrameMaxSize(payload.size()));
  serial.resize(EncodeSerialFrame(payload, serial));
  Bytes tcp(DelimitedMaxSize(payload.size()));
  tcp.resize(EncodeDelimited(payload, tcp));
  SerialFrameParser sp;
  DelimitedParser dp;
  ASSERT_EQ(sp.Consume(serial.data(), serial.data() + serial.size()).first, FrameResult::kComplete);
  ASSERT_EQ(dp.Consume(tcp.data(), tcp.data() + tcp.size()).first, FrameResult::kComplete);
  EXPECT_TRUE(std::equal(sp.payload().begin(), sp.payload().end(), payload.begin(), payload.end()));
  EXPECT_TRUE(std::equal(dp.payload().begin(), dp.payload().end(), payload.begin(), payload.end()));
}

// The cyclic path: once a message object has held a feedback, decoding the next feedback into
// it and encoding the next command allocate nothing.
TEST(MetaCodecTest, CyclicEncodeAndDecodeAllocateNothing) {
  v1::MetaMessage feedback_msg = ParseMetaText(R"pb(
    header { sequence: 1 ack_sequence: 1 host_tx_time_us: 10 module_rx_time_us: 20 module_tx_time_us: 30 }
    feedback { position_rad: 0.1 velocity_rad_s: 0.2 torque_nm: 0.3 deflection_rad: 0.04
               accelerometer_m_s2 { x: 0 y: 0 z: 9.8 } gyro_rad_s { x: 0 y: 0 z: 0 } fault_flags: 0 })pb");
  const Bytes wire = Encode(feedback_msg);
  v1::MetaMessage rx;
  ASSERT_TRUE(DecodeMeta(wire, &rx).ok());  // warm-up: sub-messages are allocated here
  v1::MetaMessage tx;
  tx.mutable_header()->set_sequence(1);
  tx.mutable_command()->set_position_rad(0.1f);
  tx.mutable_request()->set_feedback(true);
  Bytes out(kMaxMetaBytes);
  testing::LimitMalloc guard;
  for (int i = 0; i < 100; ++i) {
    ASSERT_TRUE(DecodeMeta(wire, &rx).ok());
    tx.mutable_header()->set_sequence(static_cast<uint32_t>(i));
    tx.mutable_command()->set_position_rad(0.001f * static_cast<float>(i));
    ASSERT_TRUE(EncodeMeta(tx, out).ok());
  }
  EXPECT_EQ(guard.allocations(), 0);
}

TEST(MetaCodecTest, TextFormatErrorsCarryLineAndColumn) {
  try {
    ParseMetaText("command {\n  position_rad: 0.1\n  bogus: 3\n}");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind("3:", 0), 0u) << e.what();
    EXPECT_NE(std::string(e.what()).find("bogus"), std::string::npos) << e.what();
  }
  EXPECT_EQ(FormatMetaText(ParseMetaText("request { info: true }")), "request {\n  info: true\n}\n");
}

}  // namespace
}  // namespace snake::protocol
