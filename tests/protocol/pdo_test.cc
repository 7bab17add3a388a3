#include "snake/protocol/pdo.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "snake/protocol/can_timing.h"
#include "snake/testing/limit_malloc.h"

namespace snake::protocol::pdo {
namespace {

std::string Hex(const CanFrame& f) { return FormatCanFrame(f); }

TEST(PdoTest, CommandGoldenFrame) {
  CyclicCommand c;
  c.position_rad = 0.25f;    // 2500 = 0x09c4
  c.velocity_rad_s = 0.5f;   // 500 = 0x01f4
  c.sequence = 42;           // torque not commanded: reserved code 0x8000
  CanFrame f;
  EXPECT_TRUE(EncodeCommand(3, c, &f).ok());
  EXPECT_EQ(Hex(f), "203#c409f40100802a");
  uint8_t node = 0;
  CyclicCommand back;
  ASSERT_EQ(DecodeCommand(f, &node, &back), DecodeStatus::kOk);
  EXPECT_EQ(node, 3);
  EXPECT_FLOAT_EQ(back.position_rad, 0.25f);
  EXPECT_FLOAT_EQ(back.velocity_rad_s, 0.5f);
  EXPECT_TRUE(std::isnan(back.torque_Nm));
  EXPECT_EQ(back.sequence, 42);
}

TEST(PdoTest, FeedbackGoldenFrames) {
  CanFrame f;
  MotionFeedback m;
  m.position_rad = -0.5f;
  m.velocity_rad_s = 1.0f;
  m.torque_Nm = -0.2f;
  m.ack_sequence = 7;
  m.status = static_cast<uint8_t>((3 << kStatusCounterShift) | kStatusFaultLatched);
  EncodeMotion(1, m, &f);
  EXPECT_EQ(Hex(f), "181#78ece80338ff0731");

  ImuFeedback imu;
  imu.accel_m_s2 = {0.0f, 0.0f, 9.81f};     // z: 245.25 LSB -> 245
  imu.gyro_rad_s = {0.015f, -0.015f, 0.0f};  // x: 1, y: -1
  EXPECT_TRUE(EncodeImu(1, imu, &f).ok());
  EXPECT_EQ(Hex(f), "281#0000403d02f81f00");

  PowerFeedback p;
  p.motor_current_A = 0.123f;
  p.bus_voltage_V = 48.0f;
  p.winding_temperature_C = 36.5f;
  p.board_temperature_C = 30.25f;
  EncodePower(1, p, &f);
  EXPECT_EQ(Hex(f), "381#7b00c012420ed10b");

  SpringFeedback s;
  s.deflection_rad = 0.0388f;
  s.motor_position_rad = 0.2869f;
  s.fault_mask = 0x0041;
  s.limit_mask = 0x0001;
  EncodeSpring(1, s, &f);
  EXPECT_EQ(Hex(f), "481#8401350b41000100");
}

TEST(PdoTest, NotAvailableEncodesToTheReservedCodes) {
  CanFrame f;
  EncodeMotion(2, MotionFeedback{}, &f);
  EXPECT_EQ(Hex(f), "182#0080008000800000");
  EncodeImu(2, ImuFeedback{}, &f);
  EXPECT_EQ(Hex(f), "282#0004200001041040");
  EncodePower(2, PowerFeedback{}, &f);
  EXPECT_EQ(Hex(f), "382#0080ffff00800080");
  uint8_t node;
  ImuFeedback imu;
  ASSERT_EQ(DecodeImu(ParseCanFrame("282#0004200001041040"), &node, &imu), DecodeStatus::kOk);
  for (float v : imu.accel_m_s2) EXPECT_TRUE(std::isnan(v));
  for (float v : imu.gyro_rad_s) EXPECT_TRUE(std::isnan(v));
  PowerFeedback p;
  ASSERT_EQ(DecodePower(ParseCanFrame("382#0080ffff00800080"), &node, &p), DecodeStatus::kOk);
  EXPECT_TRUE(std::isnan(p.bus_voltage_V));
  EXPECT_TRUE(std::isnan(p.motor_current_A));
}

TEST(PdoTest, OutOfRangeValuesSaturateAndAreReported) {
  CyclicCommand c;
  c.position_rad = 4.0f;     // beyond +3.2767
  c.velocity_rad_s = -INFINITY;
  c.torque_Nm = 1.0f;
  CanFrame f;
  const EncodeReport r = EncodeCommand(1, c, &f);
  EXPECT_EQ(r.clamped_fields, 0b011);
  EXPECT_EQ(Hex(f), "201#ff7f0180e80300");  // +32767, -32767 (never the reserved -32768)

  ImuFeedback imu;
  imu.accel_m_s2 = {100.0f, 0.0f, 0.0f};
  imu.gyro_rad_s = {0.0f, 0.0f, 0.0f};
  const EncodeReport ri = EncodeImu(1, imu, &f);
  EXPECT_EQ(ri.clamped_fields, 0b000001);
  EXPECT_EQ(Hex(f), "281#ff03000000000080");  // +1023 and the saturated bit
  uint8_t node;
  ImuFeedback back;
  ASSERT_EQ(DecodeImu(f, &node, &back), DecodeStatus::kOk);
  EXPECT_TRUE(back.saturated);
  EXPECT_NEAR(back.accel_m_s2[0], 1023 * kAccelScale_m_s2, 1e-4);

  PowerFeedback p;
  p.bus_voltage_V = -1.0f;
  EXPECT_EQ(EncodePower(1, p, &f).clamped_fields, 0b0010);
}

TEST(PdoTest, FixedPointRoundsToNearest) {
  bool clamped = false;
  EXPECT_EQ(ToFixed(0.00005, 1e-4, 16, &clamped), 1);   // half a step rounds away from zero
  EXPECT_EQ(ToFixed(-0.00005, 1e-4, 16, &clamped), -1);
  EXPECT_EQ(ToFixed(0.000049, 1e-4, 16, &clamped), 0);
  EXPECT_EQ(ToFixed(3.2767, 1e-4, 16, &clamped), 32767);
  EXPECT_FALSE(clamped);
  EXPECT_EQ(ToFixed(NAN, 1e-4, 16, &clamped), -32768);
  EXPECT_FALSE(clamped);
  EXPECT_TRUE(std::isnan(FromFixed(-32768, 1e-4, 16)));
  EXPECT_TRUE(std::isnan(FromFixed(-512, 0.015, 10)));
  EXPECT_FLOAT_EQ(FromFixed(-511, 0.015, 10), -7.665f);
}

// Every representable value survives a round trip within half a step; random values are seeded.
TEST(PdoTest, RoundTripWithinHalfAStep) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> pos(-3.2f, 3.2f), vel(-30.f, 30.f), acc(-40.f, 40.f),
      gyr(-7.6f, 7.6f);
  for (int i = 0; i < 1000; ++i) {
    CanFrame f;
    uint8_t node;
    CyclicCommand c;
    c.position_rad = pos(rng);
    c.velocity_rad_s = vel(rng);
    c.torque_Nm = vel(rng);
    c.sequence = static_cast<uint8_t>(i);
    ASSERT_TRUE(EncodeCommand(5, c, &f).ok());
    CyclicCommand cb;
    ASSERT_EQ(DecodeCommand(f, &node, &cb), DecodeStatus::kOk);
    EXPECT_NEAR(cb.position_rad, c.position_rad, kPositionScale_rad / 2 + 1e-6);
    EXPECT_NEAR(cb.velocity_rad_s, c.velocity_rad_s, kVelocityScale_rad_s / 2 + 1e-5);
    EXPECT_NEAR(cb.torque_Nm, c.torque_Nm, kTorqueScale_Nm / 2 + 1e-5);
    EXPECT_EQ(cb.sequence, c.sequence);

    ImuFeedback imu;
    for (auto& a : imu.accel_m_s2) a = acc(rng);
    for (auto& g : imu.gyro_rad_s) g = gyr(rng);
    ASSERT_TRUE(EncodeImu(5, imu, &f).ok());
    ImuFeedback ib;
    ASSERT_EQ(DecodeImu(f, &node, &ib), DecodeStatus::kOk);
    EXPECT_FALSE(ib.saturated);
    for (size_t k = 0; k < 3; ++k) {
      EXPECT_NEAR(ib.accel_m_s2[k], imu.accel_m_s2[k], kAccelScale_m_s2 / 2 + 1e-5);
      EXPECT_NEAR(ib.gyro_rad_s[k], imu.gyro_rad_s[k], kGyroScale_rad_s / 2 + 1e-5);
    }
  }
}

TEST(PdoTest, DecodersRejectWrongIdsAndLengths) {
  uint8_t node;
  CyclicCommand c;
  MotionFeedback m;
  EXPECT_EQ(DecodeCommand(ParseCanFrame("203#c409f40100802a00"), &node, &c), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeCommand(ParseCanFrame("200#c409f40100802a"), &node, &c), DecodeStatus::kWrongId);
  EXPECT_EQ(DecodeCommand(ParseCanFrame("183#c409f40100802a"), &node, &c), DecodeStatus::kWrongId);
  EXPECT_EQ(DecodeMotion(ParseCanFrame("183#00"), &node, &m), DecodeStatus::kBadLength);
  EXPECT_EQ(DecodeMotion(ParseCanFrame("283#0000000000000000"), &node, &m), DecodeStatus::kWrongId);
  EXPECT_EQ(DecodeMotion(ParseCanFrame("183#R"), &node, &m), DecodeStatus::kWrongId);
}

// The cyclic path: a whole 16-module cycle of PDO encoding and decoding allocates nothing.
TEST(PdoTest, CycleAllocatesNothing) {
  CanFrame frames[4];
  uint8_t node = 0;
  CyclicCommand c;
  MotionFeedback m;
  ImuFeedback imu;
  PowerFeedback p;
  SpringFeedback s;
  testing::LimitMalloc guard;
  for (uint8_t n = 1; n <= 16; ++n) {
    c.position_rad = 0.01f * n;
    EncodeCommand(n, c, &frames[0]);
    EncodeMotion(n, m, &frames[1]);
    EncodeImu(n, imu, &frames[2]);
    EncodePower(n, p, &frames[3]);
    EXPECT_EQ(DecodeCommand(frames[0], &node, &c), DecodeStatus::kOk);
    EXPECT_EQ(DecodeMotion(frames[1], &node, &m), DecodeStatus::kOk);
    EXPECT_EQ(DecodeImu(frames[2], &node, &imu), DecodeStatus::kOk);
    EXPECT_EQ(DecodePower(frames[3], &node, &p), DecodeStatus::kOk);
    EncodeSpring(n, s, &frames[0]);
    EXPECT_EQ(DecodeSpring(frames[0], &node, &s), DecodeStatus::kOk);
  }
  EXPECT_EQ(guard.allocations(), 0);
}

// Analytic budget: RPDO1 (7 bytes) 125 bits, TPDO1/TPDO2 135 bits each, TPDO3/TPDO4 135 bits
// every 10th SYNC, SYNC 55 bits: 16 * (125 + 2*135 + 2*135/10) + 55 = 6807 bits per cycle.
TEST(PdoTest, SixteenModulesFitOneMegabitAtHundredHertz) {
  const CyclicBudget b = ComputeCyclicBudget({});
  EXPECT_EQ(WorstCaseFrameBits(7, false), 125);
  EXPECT_EQ(b.bits_per_cycle, 6807);
  EXPECT_NEAR(b.frames_per_cycle, 52.2, 1e-9);
  EXPECT_NEAR(b.utilisation, 0.6807, 1e-9);
  EXPECT_LT(b.utilisation, 0.75);  // the drivers' admission limit
  EXPECT_NEAR(b.bus_limited_rate_hz, 1e6 / 6807.0, 1e-9);
  EXPECT_NEAR(b.max_rate_hz, 0.75e6 / 6807.0, 1e-9);
  EXPECT_GT(b.max_rate_hz, 100.0);
}

TEST(PdoTest, BudgetScalesWithModulesAndDivider) {
  BudgetOptions o;
  o.num_modules = 32;
  o.slow_divider = 1;
  const CyclicBudget b = ComputeCyclicBudget(o);
  EXPECT_EQ(b.bits_per_cycle, 32 * (125 + 4 * 135) + 55);
  o.slow_divider = 0;  // treated as 1, never a division by zero
  EXPECT_EQ(ComputeCyclicBudget(o).bits_per_cycle, b.bits_per_cycle);
}

}  // namespace
}  // namespace snake::protocol::pdo
