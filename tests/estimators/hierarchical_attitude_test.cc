// The hierarchical attitude estimator (per-module complementary filters fused at the chain
// level) against vcan_sim's chains: tilt at rest, a rolling and turning bent chain, the
// consensus that keeps module yaws together, missing data and bad input.
#include "snake/estimators/hierarchical_attitude.h"

#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "emulated_chain.h"

#include "snake/testing/limit_malloc.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::estimators {
namespace {

using namespace snake::estimators::testing;


HierarchicalAttitudeOptions Options(int m) {
  HierarchicalAttitudeOptions o;
  o.kinematics.module_count = m;
  return o;
}

double Yaw(const Eigen::Matrix3d& r) { return std::atan2(r(1, 0), r(0, 0)); }

struct Errors {
  double max_roll_pitch_rad = 0;  // after the settling time
  double max_spread_rad = 0;
  double yaw_change_error_rad = 0;  // |estimated yaw change - true yaw change| at the end
};

// Runs `chain` for duration_s at 1 kHz, the estimator at rate_hz, and compares the head.
Errors Track(vcan_sim::Chain& chain, HierarchicalAttitude& dut, double duration_s, double rate_hz, double settle_s,
             const std::vector<double>& targets) {
  std::vector<ModuleReading> readings(static_cast<size_t>(chain.size()));
  const int every = static_cast<int>(std::lround(1000 / rate_hz));
  Errors e;
  double yaw0_true = 0, yaw0_est = 0;
  for (int tick = 0; chain.time_s() < duration_s - 1e-9; ++tick) {
    if (tick % 50 == 0) Command(chain, targets);
    chain.Step();
    if (tick % every != 0) continue;
    Sample(chain, &readings);
    const double t = chain.time_s();
    const AttitudeStatus s = dut.initialized() ? dut.Update(t, readings) : dut.Initialize(t, readings);
    EXPECT_EQ(s, AttitudeStatus::kOk) << "t = " << t;
    const Eigen::Matrix3d truth = chain.truth().modules[0].world_pose.linear();
    const Eigen::Matrix3d est = dut.HeadOrientation();
    if (t < settle_s) {
      yaw0_true = Yaw(truth);
      yaw0_est = Yaw(est);
      continue;
    }
    const Eigen::Vector2d d = RollPitch(est) - RollPitch(truth);
    e.max_roll_pitch_rad = std::max({e.max_roll_pitch_rad, std::abs(Wrap(d.x())), std::abs(Wrap(d.y()))});
    e.max_spread_rad = std::max(e.max_spread_rad, dut.last_spread_rad());
    e.yaw_change_error_rad = std::abs(Wrap((Yaw(est) - yaw0_est) - (Yaw(truth) - yaw0_true)));
  }
  return e;
}


TEST(HierarchicalAttitudeTest, TiltedChainAtRestLevelsTheHead) {
  vcan_sim::ChainConfig c;
  c.num_modules = 8;
  c.seed = 3;
  vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(0.3, -0.2, 0.7));
  HierarchicalAttitude dut(Options(8));
  // 0.3 m/s^2 accelerometer noise per axis, 1/s tilt gain at 200 Hz: the tilt's noise is about
  // 0.03 / 9.81 * sqrt(gain / (2 rate)) ~ 0.2 deg; 1 deg bounds it with the bias walk.
  const Errors e = Track(chain, dut, 8, 200, 3, std::vector<double>(8, 0.0));
  EXPECT_LT(e.max_roll_pitch_rad, 1 * kDeg);
  EXPECT_LT(e.max_spread_rad, 1 * kDeg);
  EXPECT_LT(e.yaw_change_error_rad, 1 * kDeg);  // at rest: only gyro noise and bias walk
}

// The chain bent and held, rolling about the world x at 0.5 rad/s and turning in yaw at
// 0.3 rad/s (a rolling gait's body motion): the head's roll and pitch within 3 deg, and the yaw
// change (dead reckoning) within 3 deg over 12 s.
TEST(HierarchicalAttitudeTest, RollingAndTurningBentChainIsTracked) {
  vcan_sim::ChainConfig c;
  c.num_modules = 12;
  c.seed = 5;
  vcan_sim::Chain chain(c, RollingAndTurningWorld());
  HierarchicalAttitude dut(Options(12));
  const Errors e = Track(chain, dut, 14, 200, 2, Bend(12, 0.4));
  EXPECT_LT(e.max_roll_pitch_rad, 3 * kDeg);
  EXPECT_LT(e.yaw_change_error_rad, 3 * kDeg);
  EXPECT_LT(e.max_spread_rad, 3 * kDeg);
}

// Without the consensus the modules' yaws drift apart with their gyro biases; with it they stay
// together.
TEST(HierarchicalAttitudeTest, ConsensusKeepsTheModuleFiltersTogether) {
  double spread[2] = {0, 0};
  for (const bool consensus : {false, true}) {
    vcan_sim::ChainConfig c;
    c.num_modules = 8;
    c.seed = 9;
    c.module.sensors.imu.gyro_initial_bias_rad_s = 0.01;  // 0.6 deg/s per axis
    vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(0.1, 0.2, 0));
    HierarchicalAttitudeOptions o = Options(8);
    o.consensus_gain_per_s = consensus ? 2.0 : 0.0;
    o.module.bias_gain_per_s2 = 0;  // biases uncorrected: only the consensus holds the yaws
    HierarchicalAttitude dut(o);
    Track(chain, dut, 20, 200, 1, std::vector<double>(8, 0.0));
    spread[consensus] = dut.last_spread_rad();
  }
  EXPECT_GT(spread[0], 5 * kDeg) << "independent filters: yaws drift apart (0.6 deg/s biases for 20 s)";
  EXPECT_LT(spread[1], 1 * kDeg) << "with consensus";
}

TEST(HierarchicalAttitudeTest, MissingDataIsCarriedByTheChain) {
  vcan_sim::ChainConfig c;
  c.num_modules = 6;
  c.seed = 2;
  vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(-0.25, 0.15, 0));
  HierarchicalAttitude dut(Options(6));
  std::vector<ModuleReading> r(6);
  chain.RunUntil(0.05);
  Sample(chain, &r);
  ASSERT_EQ(dut.Initialize(chain.time_s(), r), AttitudeStatus::kOk);
  for (int k = 0; k < 1000; ++k) {
    for (int t = 0; t < 5; ++t) chain.Step();
    Sample(chain, &r);
    r[0].missing = kMissingAll;  // the head reports nothing at all
    r[3].missing = kMissingGyro;
    ASSERT_EQ(dut.Update(chain.time_s(), r), AttitudeStatus::kOk);
  }
  const Eigen::Vector2d d = RollPitch(dut.HeadOrientation()) - RollPitch(chain.truth().modules[0].world_pose.linear());
  EXPECT_LT(std::abs(d.x()), 1 * kDeg);
  EXPECT_LT(std::abs(d.y()), 1 * kDeg);
  // Every IMU missing: the estimate is held and the step says so.
  for (ModuleReading& m : r) m.missing = kMissingImu;
  EXPECT_EQ(dut.Update(chain.time_s() + 0.005, r), AttitudeStatus::kNoImu);
  EXPECT_EQ(dut.count(AttitudeStatus::kNoImu), 1);
}

TEST(HierarchicalAttitudeTest, BadInputIsRejectedAndCounted) {
  HierarchicalAttitude dut(Options(4));
  std::vector<ModuleReading> r(4);
  for (ModuleReading& m : r) m.accel_m_s2 = {0, 0, 9.81};
  EXPECT_EQ(dut.Update(0.0, r), AttitudeStatus::kNotInitialized);
  std::vector<ModuleReading> no_gravity(4);
  for (ModuleReading& m : no_gravity) m.missing = kMissingAccel;
  EXPECT_EQ(dut.Initialize(0.0, no_gravity), AttitudeStatus::kRejectedNoGravity);
  ASSERT_EQ(dut.Initialize(1.0, r), AttitudeStatus::kOk);
  const Eigen::Matrix3d before = dut.body_in_world();
  EXPECT_EQ(dut.Update(1.0, r), AttitudeStatus::kRejectedDuplicateTimestamp);
  EXPECT_EQ(dut.Update(0.5, r), AttitudeStatus::kRejectedDt);
  EXPECT_EQ(dut.Update(3.0, r), AttitudeStatus::kRejectedDt);  // longer than max_dt_s
  EXPECT_EQ(dut.Update(std::numeric_limits<double>::quiet_NaN(), r), AttitudeStatus::kRejectedNonFinite);
  r[2].gyro_rad_s.x() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(dut.Update(1.01, r), AttitudeStatus::kRejectedNonFinite);
  r[2].missing = kMissingGyro;  // the same value marked missing is ignored
  EXPECT_EQ(dut.Update(1.01, r), AttitudeStatus::kOk);
  EXPECT_EQ(dut.Update(1.02, std::span<const ModuleReading>(r.data(), 3)), AttitudeStatus::kRejectedSize);
  EXPECT_EQ(dut.count(AttitudeStatus::kRejectedDt), 2);
  EXPECT_EQ(dut.count(AttitudeStatus::kRejectedDuplicateTimestamp), 1);
  EXPECT_EQ(dut.count(AttitudeStatus::kRejectedNonFinite), 2);
  EXPECT_TRUE(dut.body_in_world().isApprox(before, 1e-6));  // level, at rest
  HierarchicalAttitudeOptions bad = Options(2);
  EXPECT_THROW(HierarchicalAttitude{bad}, std::invalid_argument);
  bad = Options(8);
  bad.module.accel_gate_m_s2 = 0;
  EXPECT_THROW(HierarchicalAttitude{bad}, std::invalid_argument);
  bad = Options(8);
  bad.consensus_gain_per_s = -1;
  EXPECT_THROW(HierarchicalAttitude{bad}, std::invalid_argument);
}

TEST(HierarchicalAttitudeTest, UpdateDoesNotAllocate) {
  vcan_sim::ChainConfig c;
  c.num_modules = 16;
  vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(0.2, 0.1, 0));
  HierarchicalAttitude dut(Options(16));
  std::vector<ModuleReading> r(16);
  chain.RunUntil(0.05);
  Sample(chain, &r);
  ASSERT_EQ(dut.Initialize(chain.time_s(), r), AttitudeStatus::kOk);
  long allocations = 0;
  for (int k = 1; k <= 200; ++k) {
    for (int t = 0; t < 5; ++t) chain.Step();
    Sample(chain, &r);
    if (k % 7 == 0) r[static_cast<size_t>(k % 16)].missing = kMissingGyro;
    snake::testing::LimitMalloc guard;
    EXPECT_EQ(dut.Update(chain.time_s(), r), AttitudeStatus::kOk);
    allocations += guard.allocations();
  }
  EXPECT_EQ(allocations, 0);
}

}  // namespace
}  // namespace snake::estimators
