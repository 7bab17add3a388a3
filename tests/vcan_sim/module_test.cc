// One module's protocol behaviour: transactions, replies, leases, fault latching, reboots and
// data removal, driven by meta-messages built with the protocol codecs alone.
#include "snake/vcan_sim/module.h"

#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

using Bytes = std::vector<uint8_t>;

Bytes Encode(const std::string& text) {
  Bytes out(protocol::kMaxMetaBytes);
  const protocol::MetaResult r = protocol::EncodeMeta(protocol::ParseMetaText(text), out);
  EXPECT_TRUE(r.ok()) << r.ToString();
  out.resize(r.size);
  return out;
}

Bytes RawEncode(const v1::MetaMessage& m) {
  std::string s;
  m.SerializeToString(&s);
  return Bytes(s.begin(), s.end());
}

class ModuleTest : public ::testing::Test {
 protected:
  ModuleTest() : dut_(Config(), Identity(), 7) {}

  static ModuleConfig Config() {
    ModuleConfig c;
    c.sensors.output_encoder.noise_rad = 0;
    c.sensors.motor_encoder.noise_rad = 0;
    return c;
  }
  static ModuleIdentity Identity() {
    ModuleIdentity id;
    id.serial = 0x1234;
    id.mac = 0x02534e001234;
    id.ipv4 = 0x7f00000b;
    return id;
  }

  /// Sends `text` and returns the decoded reply (empty message when there is none).
  v1::MetaMessage Send(const std::string& text) {
    const Bytes wire = Encode(text);
    return SendBytes(wire);
  }
  v1::MetaMessage SendBytes(const Bytes& wire) {
    Bytes reply(protocol::kMaxMetaBytes);
    const size_t n = dut_.HandleMeta(wire, now_, reply);
    v1::MetaMessage m;
    if (n > 0) {
      EXPECT_TRUE(protocol::DecodeMeta({reply.data(), n}, &m).ok());
    }
    last_reply_size_ = n;
    return m;
  }
  void Tick(int ticks = 1) {
    for (int i = 0; i < ticks; ++i) {
      dut_.Tick(now_, 1e-3, ImuTruth{});
      dut_.StepPhysics(0, 1e-3, now_);
      now_ += 1e-3;
    }
  }

  Module dut_;
  double now_ = 0;
  size_t last_reply_size_ = 0;
};

TEST_F(ModuleTest, ReplyHeaderEchoesTheRequest) {
  Tick();
  const v1::MetaMessage r =
      Send("header { sequence: 41 host_tx_time_us: 99 client_id: 3 } request { feedback: true }");
  ASSERT_TRUE(r.has_header());
  EXPECT_EQ(r.header().ack_sequence(), 41u);
  EXPECT_EQ(r.header().host_tx_time_us(), 99u);
  EXPECT_EQ(r.header().protocol_version(), v1::PROTOCOL_VERSION_1);
  EXPECT_EQ(r.header().sequence(), 0u);
  EXPECT_TRUE(r.has_feedback());
  EXPECT_FALSE(r.has_info());
  const v1::MetaMessage r2 = Send("header { sequence: 42 } request { feedback: true }");
  EXPECT_EQ(r2.header().sequence(), 1u);  // the module's own counter advances
}

TEST_F(ModuleTest, CommandsWithoutRequestsAreNotAnswered) {
  Send("command { torque_nm: 0.1 }");
  EXPECT_EQ(last_reply_size_, 0u);
}

// T24: absent fields change nothing; an explicit 0 sets 0.
TEST_F(ModuleTest, OptionalFieldSemanticsT24) {
  Send("command { gains { position { kp: 5 } } }");
  Tick();
  Send("command { velocity_rad_s: 0.1 }");
  Tick();
  v1::MetaMessage r = Send("request { info: true feedback: true }");
  EXPECT_FLOAT_EQ(r.info().gains().position().kp(), 5.0f);
  EXPECT_FLOAT_EQ(r.feedback().velocity_command_rad_s(), 0.1f);
  EXPECT_TRUE(std::isnan(r.feedback().position_command_rad()));  // never commanded
  EXPECT_FLOAT_EQ(r.info().gains().velocity().kp(), 0.5f);       // unchanged default
  Send("command { gains { position { kp: 0 } } }");
  Tick();
  r = Send("request { info: true }");
  EXPECT_FLOAT_EQ(r.info().gains().position().kp(), 0.0f);
}

// T15 at module level: setpoints sent at 100 Hz between 1 kHz ticks are each used for exactly
// 10 ticks, and a message is applied whole, between two ticks.
TEST_F(ModuleTest, SetpointsAreHeldAndAppliedWholeT15) {
  std::vector<double> used;
  for (int k = 0; k < 10; ++k) {
    Send("command { torque_nm: " + std::to_string(0.01 * k) + " gains { torque { kp: " +
         std::to_string(0.5 + 0.01 * k) + " } } }");
    for (int i = 0; i < 10; ++i) {
      Tick();
      const FirmwareStatus s = dut_.firmware_status();
      used.push_back(s.torque_command_Nm);
      EXPECT_NEAR(dut_.firmware()->config().torque.kp, 0.5 + 0.01 * k, 1e-6);  // same tick
    }
  }
  for (int k = 0; k < 10; ++k) {
    for (int i = 0; i < 10; ++i) EXPECT_NEAR(used[static_cast<size_t>(10 * k + i)], 0.01 * k, 1e-6);
  }
}

// T26: two clients interleave; every reply goes to its own requester (its sequence echoed),
// and the final state is last-writer-wins per field in arrival order.
TEST_F(ModuleTest, ConcurrentClientsT26) {
  Send("command { command_lifetime_ms: 0 }");  // no lease: both may command
  Tick();
  for (int i = 0; i < 40; ++i) {
    Send("header { client_id: 1 sequence: " + std::to_string(i) + " } command { torque_nm: " +
         std::to_string(0.01 * i) + " }");
    if (i % 4 == 0) {
      const v1::MetaMessage r = Send("header { client_id: 2 sequence: " + std::to_string(1000 + i) +
                                     " } request { feedback: true }");
      EXPECT_EQ(r.header().ack_sequence(), static_cast<uint32_t>(1000 + i));
      EXPECT_EQ(r.header().client_id(), 2u);
    }
    if (i % 5 == 0) Tick();
  }
  Send("header { client_id: 2 } command { velocity_rad_s: 0.3 }");
  Tick();
  const FirmwareStatus s = dut_.firmware_status();
  EXPECT_NEAR(s.torque_command_Nm, 0.39, 1e-6);
  EXPECT_NEAR(s.velocity_command_rad_s, 0.3, 1e-6);
}

TEST_F(ModuleTest, CommandLeaseRefusesOtherClients) {
  Send("header { client_id: 1 } command { command_lifetime_ms: 200 }");
  Tick();
  Send("header { client_id: 1 } command { torque_nm: 0.1 }");
  v1::MetaMessage r = Send("header { client_id: 2 sequence: 5 } command { torque_nm: 0.5 }");
  ASSERT_TRUE(r.has_rejection());
  EXPECT_EQ(r.rejection().code(), v1::REJECT_CODE_LOCKED_BY_OTHER);
  EXPECT_NE(r.rejection().detail().find("client 1"), std::string::npos) << r.rejection().detail();
  EXPECT_EQ(r.header().ack_sequence(), 5u);
  // Feedback requests from others are fine; after the lifetime the lock is gone.
  r = Send("header { client_id: 2 } request { feedback: true }");
  EXPECT_FALSE(r.has_rejection());
  now_ += 0.25;
  r = Send("header { client_id: 2 } command { torque_nm: 0.5 } request { feedback: true }");
  EXPECT_FALSE(r.has_rejection());
}

TEST_F(ModuleTest, OutOfRangeIsRejectedWithTheFieldAndNothingApplied) {
  const v1::MetaMessage r = Send(
      "header { sequence: 9 } command { torque_nm: 0.2 } request { feedback: true }");
  (void)r;
  Tick();
  v1::MetaMessage bad;
  bad.mutable_header()->set_sequence(10);
  bad.mutable_command()->set_torque_nm(0.3f);
  bad.mutable_command()->mutable_gains()->mutable_torque()->set_kp(-1);
  const v1::MetaMessage rej = SendBytes(RawEncode(bad));
  ASSERT_TRUE(rej.has_rejection());
  EXPECT_EQ(rej.rejection().code(), v1::REJECT_CODE_OUT_OF_RANGE);
  EXPECT_EQ(rej.rejection().field(), "command.gains.torque.kp");
  EXPECT_NE(rej.rejection().detail().find("[0, 1000]"), std::string::npos);
  Tick();
  EXPECT_NEAR(dut_.firmware_status().torque_command_Nm, 0.2, 1e-6);  // the 0.3 was not applied
  EXPECT_NEAR(dut_.firmware()->config().torque.kp, 0.75, 1e-9);

  v1::MetaMessage version;
  version.mutable_header()->set_protocol_version(static_cast<v1::ProtocolVersion>(2));
  EXPECT_EQ(SendBytes(RawEncode(version)).rejection().code(), v1::REJECT_CODE_UNSUPPORTED_VERSION);
  EXPECT_EQ(SendBytes({0x0f}).rejection().code(), v1::REJECT_CODE_MALFORMED);
}

TEST_F(ModuleTest, LatchedFaultRefusesMotionUntilCleared) {
  Send("command { command_lifetime_ms: 50 torque_nm: 0.1 }");
  Tick(100);  // the lifetime expires: COMMAND_EXPIRED latches
  v1::MetaMessage r = Send("command { torque_nm: 0.2 }");
  ASSERT_TRUE(r.has_rejection());
  EXPECT_EQ(r.rejection().code(), v1::REJECT_CODE_FAULT_LATCHED);
  EXPECT_EQ(r.rejection().fault(), v1::FAULT_CODE_COMMAND_EXPIRED);
  r = Send("request { clear_fault: true } command { torque_nm: 0.2 }");
  EXPECT_FALSE(r.has_rejection());
  Tick();
  const FirmwareStatus s = dut_.firmware_status();
  EXPECT_EQ(s.fault_mask, 0u);
  EXPECT_NEAR(s.torque_command_Nm, 0.2, 1e-6);
}

TEST_F(ModuleTest, RebootResetsSequenceAndUptime) {
  Tick(500);
  Send("request { feedback: true }");
  Send("request { feedback: true }");
  v1::MetaMessage before = Send("request { info: true }");
  EXPECT_EQ(before.header().sequence(), 2u);
  EXPECT_NEAR(static_cast<double>(before.info().uptime_ms()), 500, 2);
  EXPECT_EQ(before.info().boot_count(), 1u);
  Send("request { reset: true }");
  Tick();
  const v1::MetaMessage after = Send("request { info: true }");
  EXPECT_EQ(after.header().sequence(), 0u);
  EXPECT_LT(after.info().uptime_ms(), 5u);
  EXPECT_EQ(after.info().boot_count(), 2u);
}

TEST_F(ModuleTest, InfoCarriesIdentityAndSettings) {
  const v1::MetaMessage r = Send("request { info: true }");
  EXPECT_EQ(r.info().identity().serial(), 0x1234u);
  EXPECT_EQ(r.info().identity().ipv4(), 0x7f00000bu);
  EXPECT_EQ(r.info().identity().vendor_id(), 0x53454153u);
  EXPECT_EQ(r.info().command_lifetime_ms(), 250u);
  EXPECT_EQ(r.info().lifetime_policy(), v1::LIFETIME_POLICY_ZERO_TORQUE);
  EXPECT_FALSE(r.info().has_proximal());  // no neighbour heard yet
}

// Table 4.3 / 4.4: sensor groups disappear from feedback at random, or entirely.
TEST_F(ModuleTest, DataRemovalFaults) {
  Tick();
  ModuleFaults f;
  f.data_removal_probability = 0.5;
  dut_.SetFaults(f);
  int with_gyro = 0;
  for (int i = 0; i < 400; ++i) with_gyro += Send("request { feedback: true }").feedback().has_gyro_rad_s();
  EXPECT_NEAR(with_gyro / 400.0, 0.5, 0.1);
  f.remove_all_data = true;
  dut_.SetFaults(f);
  const v1::Feedback fb = Send("request { feedback: true }").feedback();
  EXPECT_FALSE(fb.has_position_rad());
  EXPECT_FALSE(fb.has_accelerometer_m_s2());
  EXPECT_FALSE(fb.has_gyro_rad_s());
  EXPECT_TRUE(fb.has_fault_flags());  // status still reported
}

TEST_F(ModuleTest, DeadModuleIsSilentAndLimp) {
  ModuleFaults f;
  f.dead = true;
  dut_.SetFaults(f);
  Send("request { feedback: true }");
  EXPECT_EQ(last_reply_size_, 0u);
  Bytes announce(protocol::kMaxMetaBytes);
  EXPECT_EQ(dut_.MakeAnnounce(Port::kDistal, 1.0, announce), 0u);
}

TEST_F(ModuleTest, SpringSofteningLowersTheTrueStiffness) {
  ModuleFaults f;
  f.softening_fraction = 0.5;
  f.softening_start_s = 0;
  f.softening_time_s = 1.0;
  dut_.SetFaults(f);
  Tick(1100);
  EXPECT_NEAR(dut_.plant().params().spring_constant_Nm_rad, 4.0, 1e-9);
  EXPECT_NEAR(dut_.firmware()->config().spring_constant_Nm_rad, 8.0, 1e-9);  // firmware unaware
}

}  // namespace
}  // namespace snake::vcan_sim
