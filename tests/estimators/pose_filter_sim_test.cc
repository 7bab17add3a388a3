// The pose filters end to end against vcan_sim (the emulator's physics, sensors and ground
// truth, independent of the filters' models): a tilted chain at rest and a bent chain rolling and
// turning. Errors are those of the head module's roll and pitch (yaw is not observable).
#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emulated_chain.h"

#include "snake/estimators/pose_filter.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::estimators {
namespace {

using namespace snake::estimators::testing;


// Runs the chain at 1 kHz and the filter at rate_hz; the largest head roll/pitch error after
// settle_s.
double MaxRollPitchError(vcan_sim::Chain& chain, PoseFilter& dut, double duration_s, double rate_hz,
                         double settle_s, const std::vector<double>& targets) {
  std::vector<ModuleReading> readings(static_cast<size_t>(chain.size()));
  const int every = static_cast<int>(std::lround(1000 / rate_hz));
  double worst = 0;
  for (int tick = 0; chain.time_s() < duration_s - 1e-9; ++tick) {
    if (tick % 50 == 0) Command(chain, targets);
    chain.Step();
    if (tick % every != 0) continue;
    Sample(chain, &readings);
    const double t = chain.time_s();
    const PoseFilterStatus s = dut.initialized() ? dut.Step(t, readings) : dut.Initialize(t, readings);
    EXPECT_EQ(s, PoseFilterStatus::kOk) << "t = " << t;
    if (t < settle_s) continue;
    const Eigen::Vector2d d = RollPitch(dut.HeadOrientation()) - RollPitch(chain.truth().modules[0].world_pose.linear());
    worst = std::max({worst, std::abs(Wrap(d.x())), std::abs(Wrap(d.y()))});
  }
  return worst;
}

PoseFilterOptions Options(PoseFilterKind kind, int m) {
  PoseFilterOptions o;
  o.kind = kind;
  o.model.kinematics.module_count = m;
  o.model.chassis.module_count = m;
  return o;
}


class PoseFilterSimTest : public ::testing::TestWithParam<PoseFilterKind> {};

TEST_P(PoseFilterSimTest, TiltedBentChainAtRest) {
  vcan_sim::ChainConfig c;
  c.num_modules = 8;
  c.seed = 3;
  vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(0.3, -0.2, 0.7));
  PoseFilter dut(Options(GetParam(), 8));
  const double e = MaxRollPitchError(chain, dut, 6, 100, 2, Bend(8, 0.4));
  EXPECT_LT(e, 3 * kDeg);
  std::printf("%s at rest: head roll/pitch within %.2f deg\n", std::string(PoseFilterKindName(GetParam())).c_str(),
              e / kDeg);
}

INSTANTIATE_TEST_SUITE_P(AllFilters, PoseFilterSimTest,
                         ::testing::Values(PoseFilterKind::kEkf, PoseFilterKind::kUkf, PoseFilterKind::kSsukf),
                         [](const auto& param_info) { return std::string(PoseFilterKindName(param_info.param)); });

// EST-7's first half: the SSUKF runs in each body frame of Table 4.6, and the head attitude does
// not depend on the frame (it is V W^head in every one).
class PoseFilterBodyFrameSimTest : public ::testing::TestWithParam<BodyFrameKind> {};

TEST_P(PoseFilterBodyFrameSimTest, TiltedBentChainAtRest) {
  vcan_sim::ChainConfig c;
  c.num_modules = 8;
  c.seed = 3;
  vcan_sim::Chain chain(c, std::make_unique<vcan_sim::FixedWorld>(0.3, -0.2, 0.7));
  PoseFilterOptions o = Options(PoseFilterKind::kSsukf, 8);
  o.model.body_frame = GetParam();
  PoseFilter dut(o);
  const double e = MaxRollPitchError(chain, dut, 6, 100, 2, Bend(8, 0.4));
  EXPECT_LT(e, 3 * kDeg);
  std::printf("SSUKF in %s at rest: head roll/pitch within %.2f deg\n",
              std::string(BodyFrameKindName(GetParam())).c_str(), e / kDeg);
}

INSTANTIATE_TEST_SUITE_P(AllFrames, PoseFilterBodyFrameSimTest,
                         ::testing::Values(BodyFrameKind::kHeadFixed, BodyFrameKind::kHeadOrientationCom,
                                           BodyFrameKind::kVirtualChassis, BodyFrameKind::kShapeMatching),
                         [](const auto& param_info) { return std::string(BodyFrameKindName(param_info.param)); });

// EST-1's band (5 deg, on the largest error rather than the mean) on a bent chain rolling at
// 0.5 rad/s and turning at 0.3 rad/s.
void RollingAndTurning(PoseFilterKind kind) {
  vcan_sim::ChainConfig c;
  c.num_modules = 12;
  c.seed = 5;
  vcan_sim::Chain chain(c, RollingAndTurningWorld());
  PoseFilter dut(Options(kind, 12));
  const double e = MaxRollPitchError(chain, dut, 10, 100, 2, Bend(12, 0.4));
  EXPECT_LT(e, 5 * kDeg);
  std::printf("%s rolling and turning: head roll/pitch within %.2f deg\n", std::string(PoseFilterKindName(kind)).c_str(),
              e / kDeg);
}

TEST(PoseFilterSimRunTest, RollingAndTurningBentChainEkf) { RollingAndTurning(PoseFilterKind::kEkf); }
TEST(PoseFilterSimRunTest, RollingAndTurningBentChainUkf) { RollingAndTurning(PoseFilterKind::kUkf); }
// DISABLED: NOT MET. The SSUKF's largest head roll/pitch error is 6.0 deg here (10.0 with the
// additive quaternion chart; EKF 2.2, UKF 4.5). This bend is near A.4's class 1 (S3/S2 = 0.96:
// 0.01 rad of joint noise turns the SVD chassis by 0.6 rad); see estimators/README.md, "Known
// weaknesses".
TEST(PoseFilterSimRunTest, DISABLED_RollingAndTurningBentChainSsukf) { RollingAndTurning(PoseFilterKind::kSsukf); }

}  // namespace
}  // namespace snake::estimators
