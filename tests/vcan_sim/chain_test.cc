// A whole chain: shuffled identities, neighbour tables over the serial links (T27-T30), the
// serial host port, the IMU truth and the environment constraint.
#include "snake/vcan_sim/chain.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include <Eigen/SVD>
#include <gtest/gtest.h>

#include "snake/testing/limit_malloc.h"

namespace snake::vcan_sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kG_m_s2 = 9.81;

ChainConfig Config(int n, uint64_t seed = 1) {
  ChainConfig c;
  c.num_modules = n;
  c.seed = seed;
  return c;
}

TEST(ChainTest, RejectsBadSizes) {
  EXPECT_THROW(Chain(Config(0)), std::invalid_argument);
  EXPECT_THROW(Chain(Config(65)), std::invalid_argument);
  try {
    Chain c(Config(70));
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "chain: num_modules = 70 (must be 1..64)");
  }
}

// The chain order must not match the order of serials or addresses.
TEST(ChainTest, IdentitiesAreUniqueAndShuffled) {
  for (uint64_t seed : {uint64_t{1}, uint64_t{2}, uint64_t{3}}) {
    Chain chain(Config(16, seed));
    std::set<uint32_t> serials, ips;
    std::set<uint64_t> macs;
    std::vector<uint32_t> serial_order, ip_order;
    for (int i = 0; i < chain.size(); ++i) {
      const ModuleIdentity& id = chain.module(i).identity();
      serials.insert(id.serial);
      ips.insert(id.ipv4);
      macs.insert(id.mac);
      serial_order.push_back(id.serial);
      ip_order.push_back(id.ipv4);
      EXPECT_EQ(id.ipv4 >> 8, 0x7f0000u);  // 127.0.0.x
    }
    EXPECT_EQ(serials.size(), 16u);
    EXPECT_EQ(ips.size(), 16u);
    EXPECT_EQ(macs.size(), 16u);
    EXPECT_FALSE(std::is_sorted(serial_order.begin(), serial_order.end()));
    EXPECT_FALSE(std::is_sorted(ip_order.begin(), ip_order.end()));
    EXPECT_EQ(chain.module(0).identity().type, ModuleType::kHead);
    EXPECT_EQ(chain.module(15).identity().type, ModuleType::kTail);
    EXPECT_EQ(chain.module(7).identity().type, ModuleType::kBody);
  }
  // Reproducible: the same seed gives the same chain.
  Chain a(Config(16, 9)), b(Config(16, 9));
  EXPECT_EQ(a.module(5).identity().serial, b.module(5).identity().serial);
}

// Address blocks: one snake spread over several chains, each on its own address range.
TEST(ChainTest, AddressBlocksKeepEachBlockOnItsOwnAddresses) {
  ChainConfig c = Config(16, 4);
  c.address_blocks = {7, 9};
  Chain chain(c);
  std::vector<uint32_t> front, rear;
  for (int i = 0; i < 16; ++i) (i < 7 ? front : rear).push_back(chain.module(i).identity().ipv4 & 0xffu);
  // Modules 0..6 on hosts 10..16, modules 7..15 on 17..25, shuffled within each.
  EXPECT_EQ(*std::min_element(front.begin(), front.end()), 10u);
  EXPECT_EQ(*std::max_element(front.begin(), front.end()), 16u);
  EXPECT_EQ(std::set<uint32_t>(front.begin(), front.end()).size(), 7u);
  EXPECT_EQ(*std::min_element(rear.begin(), rear.end()), 17u);
  EXPECT_EQ(*std::max_element(rear.begin(), rear.end()), 25u);
  EXPECT_EQ(std::set<uint32_t>(rear.begin(), rear.end()).size(), 9u);
  EXPECT_FALSE(std::is_sorted(front.begin(), front.end()));
  EXPECT_FALSE(std::is_sorted(rear.begin(), rear.end()));
  // One block of the whole chain is no blocks: the same identities for the seed as before.
  ChainConfig one = Config(16, 4);
  one.address_blocks = {16};
  Chain plain(Config(16, 4)), single(one);
  for (int i = 0; i < 16; ++i) EXPECT_EQ(plain.module(i).identity().ipv4, single.module(i).identity().ipv4) << i;
  // Blocks that do not add up to the chain, or an empty block, are refused by name.
  c.address_blocks = {7, 8};
  try {
    Chain bad(c);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "chain: address blocks add up to 15 modules, the chain has 16");
  }
  c.address_blocks = {16, 0};
  EXPECT_THROW(Chain{c}, std::invalid_argument);
}

// T27: within 3 announcement periods (0.3 s) every module knows both neighbours, and the
// proximal/distal pairing reproduces the wiring order.
TEST(ChainTest, NeighbourTablesRecoverTheWiringT27) {
  for (int n : {1, 16, 64}) {
    Chain chain(Config(n));
    chain.RunUntil(0.3);
    for (int i = 0; i < n; ++i) {
      const NeighborEntry prox = chain.module(i).neighbor(Port::kProximal);
      const NeighborEntry dist = chain.module(i).neighbor(Port::kDistal);
      if (i > 0) {
        ASSERT_TRUE(prox.present) << "module " << i << " of " << n;
        EXPECT_EQ(prox.serial, chain.module(i - 1).identity().serial);
        EXPECT_EQ(prox.remote_port, Port::kDistal);
        EXPECT_FALSE(prox.link_invalid);
      } else {
        EXPECT_FALSE(prox.present);
      }
      if (i + 1 < n) {
        ASSERT_TRUE(dist.present) << "module " << i << " of " << n;
        EXPECT_EQ(dist.serial, chain.module(i + 1).identity().serial);
        EXPECT_EQ(dist.remote_port, Port::kProximal);
      } else {
        EXPECT_FALSE(dist.present);
      }
    }
  }
}

// T28: a cut between modules 6 and 7 (1-based; indices 5 and 6) leaves two segments.
TEST(ChainTest, BrokenChainT28) {
  Chain chain(Config(16));
  chain.CutLinkAfter(5);
  chain.RunUntil(0.5);
  EXPECT_FALSE(chain.module(5).neighbor(Port::kDistal).present);
  EXPECT_FALSE(chain.module(6).neighbor(Port::kProximal).present);
  EXPECT_TRUE(chain.module(4).neighbor(Port::kDistal).present);
  EXPECT_TRUE(chain.module(7).neighbor(Port::kProximal).present);
}

// T29: a reversed link (distal wired to distal) is flagged on both sides.
TEST(ChainTest, ReversedLinkIsFlaggedT29) {
  Chain chain(Config(4));
  auto* wiring = chain.mutable_wiring();
  // Module 2 plugged in the wrong way round: its ports swap sides.
  (*wiring)[1] = SerialLink{{1, Port::kDistal}, {2, Port::kDistal}, false, {}};
  (*wiring)[2] = SerialLink{{2, Port::kProximal}, {3, Port::kProximal}, false, {}};
  chain.RunUntil(0.3);
  const NeighborEntry a = chain.module(1).neighbor(Port::kDistal);
  const NeighborEntry b = chain.module(2).neighbor(Port::kDistal);
  ASSERT_TRUE(a.present);
  ASSERT_TRUE(b.present);
  EXPECT_TRUE(a.link_invalid);
  EXPECT_TRUE(b.link_invalid);
  EXPECT_NE(chain.module(1).firmware_status().fault_mask &
                protocol::FaultMaskBit(protocol::FaultCode::kNeighborLink),
            0u);
  EXPECT_FALSE(chain.module(0).neighbor(Port::kDistal).link_invalid);
}

// T30: module 9 (index 8) falls silent; within T_to = 0.5 s (+ one period) its neighbours
// drop their entries.
TEST(ChainTest, NeighbourTimeoutT30) {
  Chain chain(Config(16));
  chain.RunUntil(0.3);
  ASSERT_TRUE(chain.module(7).neighbor(Port::kDistal).present);
  ModuleFaults dead;
  dead.dead = true;
  chain.module(8).SetFaults(dead);
  const double t_dead = chain.time_s();
  double dropped_at = -1;
  while (chain.time_s() < t_dead + 1.0) {
    chain.Step();
    if (dropped_at < 0 && !chain.module(7).neighbor(Port::kDistal).present &&
        !chain.module(9).neighbor(Port::kProximal).present) {
      dropped_at = chain.time_s() - t_dead;
    }
  }
  ASSERT_GT(dropped_at, 0);
  EXPECT_GE(dropped_at, 0.5 - 0.1);
  EXPECT_LE(dropped_at, 0.5 + 0.1);
  EXPECT_TRUE(chain.module(7).neighbor(Port::kProximal).present);  // others unaffected
}

// The serial chain as a transport: a host on the tail's free port reaches every module.
TEST(ChainTest, SerialHostReachesEveryModule) {
  Chain chain(Config(8));
  std::vector<v1::MetaMessage> replies;
  protocol::SerialFrameParser parser;
  chain.AttachHostSerial({7, Port::kDistal}, [&](std::span<const uint8_t> bytes) {
    const uint8_t* p = bytes.data();
    const uint8_t* end = p + bytes.size();
    while (p != end) {
      const auto [r, next] = parser.Consume(p, end);
      p = next;
      if (r == protocol::FrameResult::kComplete) {
        v1::MetaMessage m;
        ASSERT_TRUE(protocol::DecodeMeta(parser.payload(), &m).ok());
        replies.push_back(m);
      }
    }
  });
  chain.RunUntil(0.3);
  const auto host_send = [&](const std::string& text) {
    std::vector<uint8_t> payload(protocol::kMaxMetaBytes);
    payload.resize(protocol::EncodeMeta(protocol::ParseMetaText(text), payload).size);
    std::vector<uint8_t> frame(protocol::SerialFrameMaxSize(payload.size()));
    frame.resize(protocol::EncodeSerialFrame(payload, frame));
    chain.HostSerialWrite(frame);
  };
  host_send("header { sequence: 1 destination_serial: 0xffffffff } request { info: true }");
  chain.RunUntil(0.4);
  ASSERT_EQ(replies.size(), 8u);
  std::set<uint32_t> sources;
  for (const auto& r : replies) {
    sources.insert(r.header().source_serial());
    EXPECT_EQ(r.header().ack_sequence(), 1u);
    EXPECT_EQ(r.info().identity().serial(), r.header().source_serial());
  }
  EXPECT_EQ(sources.size(), 8u);
  // Addressed to the head: the request and its reply each cross 7 hops.
  replies.clear();
  host_send("header { sequence: 2 destination_serial: " +
            std::to_string(chain.module(0).identity().serial) + " } request { feedback: true }");
  chain.RunUntil(0.5);
  ASSERT_EQ(replies.size(), 1u);
  EXPECT_EQ(replies[0].header().source_serial(), chain.module(0).identity().serial);
  EXPECT_EQ(replies[0].header().hops(), 7u);
  EXPECT_TRUE(replies[0].has_feedback());
}

// IMU at rest reads gravity for the known orientation: with the head frame as body frame, the
// head module's orientation is the world's tilt R = Ry(pitch) Rx(roll), and its accelerometer
// reads R^T (0, 0, g) = g (-sin p, cos p sin r, cos p cos r); the next module is twisted -90
// degrees about the backbone.
TEST(ChainTest, ImuAtRestReadsGravity) {
  ChainConfig c = Config(4);
  c.body_frame = BodyFrameKind::kHead;
  c.module.sensors.imu.accel_noise_m_s2 = 0;
  c.module.sensors.imu.accel_resolution_m_s2 = 0;
  c.module.sensors.imu.gyro_noise_rad_s = 0;
  c.module.sensors.imu.gyro_bias_walk_rad_s_sqrt_s = 0;
  c.module.sensors.imu.gyro_resolution_rad_s = 0;
  const double roll = 0.3, pitch = -0.2;
  Chain chain(c, std::make_unique<FixedWorld>(roll, pitch, 0.7));
  chain.RunUntil(0.05);
  const double g = 9.81;
  const Eigen::Vector3d expected0(-g * std::sin(pitch), g * std::cos(pitch) * std::sin(roll),
                                  g * std::cos(pitch) * std::cos(roll));
  const ImuReading& r0 = chain.module(0).imu_reading();
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(r0.accel_m_s2[static_cast<size_t>(k)], expected0(k), 1e-6);
  const Eigen::Vector3d expected1 =
      Eigen::AngleAxisd(-kPi / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix().transpose() * expected0;
  const ImuReading& r1 = chain.module(1).imu_reading();
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(r1.accel_m_s2[static_cast<size_t>(k)], expected1(k), 1e-6);
  for (double w : r1.gyro_rad_s) EXPECT_NEAR(w, 0.0, 1e-9);
}

// A rigid (straight, released) chain turning about the world's vertical at a prescribed yaw
// rate: every gyro reads |w| = 0.3 rad/s, and a module at distance r from the body origin feels
// the centripetal acceleration w^2 r.
TEST(ChainTest, PrescribedYawGivesGyroAndCentripetalTruth) {
  PrescribedMotion m;
  m.initial_pitch_rad = kPi / 2;  // the backbone horizontal
  MotionSegment turn;
  turn.duration_s = 10;
  turn.yaw_rate_rad_s = 0.3;
  m.segments.push_back(turn);
  Chain chain(Config(8), std::make_unique<PrescribedWorld>(m));
  chain.RunUntil(2.0);
  const Eigen::Vector3d origin = chain.truth().body_pose.translation();
  for (const ModuleTruth& t : chain.truth().modules) {
    EXPECT_NEAR(t.angular_rate_rad_s.norm(), 0.3, 1e-5);
    const Eigen::Vector3d r = t.world_pose.translation() - origin;
    const double horizontal = std::hypot(r.x(), r.y());
    EXPECT_NEAR(std::hypot(t.linear_accel_m_s2.x(), t.linear_accel_m_s2.y()), 0.09 * horizontal, 1e-4);
  }
}

// The environment caps the curvature: a module pair commanded past the contact amplitude
// settles near it, not at the command (Fig. 3.5's mechanism).
TEST(ChainTest, ConstraintStopsTheJointsAtContact) {
  ChainConfig c = Config(2);
  c.module.firmware.command_lifetime_ms = 0;
  EnvironmentConstraint env;
  env.schedule = {{0.0, 0.6}};
  env.stiffness_Nm_rad = 200;
  Chain chain(c, std::make_unique<ConstrainedWorld>(std::make_unique<FixedWorld>(), env));
  std::vector<uint8_t> payload(protocol::kMaxMetaBytes);
  payload.resize(protocol::EncodeMeta(protocol::ParseMetaText("command { position_rad: 1.0 }"), payload).size);
  std::vector<uint8_t> reply(protocol::kMaxMetaBytes);
  for (int i = 0; i < 2; ++i) chain.module(i).HandleMeta(payload, 0, reply);
  chain.RunUntil(3.0);
  const double a = chain.truth().modules[0].joint_angle_rad, b = chain.truth().modules[1].joint_angle_rad;
  const double r = std::hypot(a, b);
  EXPECT_GT(r, 0.6);
  EXPECT_LT(r, 0.75);  // far from the commanded |(1, 1)| = 1.41
}

}  // namespace
}  // namespace snake::vcan_sim

namespace snake::vcan_sim {
namespace {

// The hook a physics-engine world will use: the world places the modules itself. Here every
// module is rotated by 90 degrees about x, and the accelerometers must read gravity in that
// orientation.
class PlacingWorld final : public World {
 public:
  std::string name() const override { return "placing"; }
  Eigen::Isometry3d BodyPose(double) const override { return Eigen::Isometry3d::Identity(); }
  bool ModulePoses(double, const JointState& joints, std::span<Eigen::Isometry3d> out) const override {
    for (size_t i = 0; i < out.size(); ++i) {
      out[i] = Eigen::Isometry3d::Identity();
      out[i].linear() = Eigen::AngleAxisd(1.5707963267948966, Eigen::Vector3d::UnitX()).toRotationMatrix();
      out[i].translation() = Eigen::Vector3d(0.1 * static_cast<double>(i), 0, 0.3 + 0 * joints.angle_rad[i]);
    }
    return true;
  }
};

TEST(ChainTest, AWorldCanPlaceTheModulesItself) {
  ChainConfig c;
  c.num_modules = 3;
  Chain chain(c, std::make_unique<PlacingWorld>());
  chain.RunUntil(0.01);
  for (const ModuleTruth& t : chain.truth().modules) {
    // Rx(90)^T (0, 0, g) = (0, g, 0).
    EXPECT_NEAR(t.specific_force_m_s2.y(), 9.81, 1e-6);
    EXPECT_NEAR(t.specific_force_m_s2.z(), 0.0, 1e-6);
    EXPECT_NEAR(t.angular_rate_rad_s.norm(), 0.0, 1e-9);
  }
  EXPECT_NEAR(chain.truth().modules[2].world_pose.translation().x(), 0.2, 1e-12);
}

// Serial-link faults: a link that loses every frame looks like a cut one; a slow one still
// carries the announcements.
TEST(ChainTest, SerialLinkImpairments) {
  ChainConfig c;
  c.num_modules = 4;
  Chain chain(c);
  (*chain.mutable_wiring())[1].impairment.loss = 1.0;
  (*chain.mutable_wiring())[2].impairment.delay_s = 0.02;
  (*chain.mutable_wiring())[2].impairment.jitter_s = 0.01;
  chain.RunUntil(0.5);
  EXPECT_FALSE(chain.module(1).neighbor(Port::kDistal).present);
  EXPECT_FALSE(chain.module(2).neighbor(Port::kProximal).present);
  EXPECT_TRUE(chain.module(2).neighbor(Port::kDistal).present);
  EXPECT_TRUE(chain.module(3).neighbor(Port::kProximal).present);
  EXPECT_GT(chain.time_s() - chain.module(3).neighbor(Port::kProximal).last_rx_s, 0.0);
}

}  // namespace
}  // namespace snake::vcan_sim

namespace snake::vcan_sim {
namespace {

double Angle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return Eigen::AngleAxisd(a.transpose() * b).angle(); }

// Runs the chain for `duration_s` with every module position-controlled to `target_rad`,
// resending the targets every 50 ms as a 20 Hz host does (the 250 ms command lifetime stays
// fed); `each_tick` sees the truth after every tick.
template <typename F>
void HoldPositions(Chain* chain, const std::vector<double>& target_rad, double duration_s, F each_tick) {
  const double end_s = chain->time_s() + duration_s;
  int tick = 0;
  while (chain->time_s() < end_s - 1e-12) {
    if (tick++ % 50 == 0) {
      for (int i = 0; i < chain->size(); ++i) {
        CommandUpdate u;
        u.has_position = true;
        u.position_rad = target_rad[static_cast<size_t>(i)];
        chain->module(i).SubmitCommand(u);
      }
    }
    chain->Step();
    each_tick(chain->truth());
  }
}

// A planar arc: every other joint (one joint plane) at amplitude_rad. Their axes alternate in
// sign along the chain (two -90 deg twists between them), hence the alternating signs.
std::vector<double> Arc(double amplitude_rad) {
  std::vector<double> q(16, 0.0);
  for (size_t i = 1; i < 16; i += 2) q[i] = i % 4 == 1 ? amplitude_rad : -amplitude_rad;
  return q;
}

std::vector<Eigen::Isometry3d> WorldPoses(const ChainTruth& t) {
  std::vector<Eigen::Isometry3d> out;
  for (const ModuleTruth& m : t.modules) out.push_back(m.world_pose);
  return out;
}

// The anchoring defect's reproduction: the default scenario (16 modules, seed 7, a level fixed
// world), module 4 steps to 0.3 rad while the others hold 0. With the virtual chassis as the
// anchor the true specific force reached 1.4e5 m/s^2 and the whole chain turned by 90 deg
// (the principal axes of the slightly bent shape are orthogonal to those of the straight one).
// With the module-mean anchor the modules move as the joint dictates:
// * the two sides of joint 4 turn about its axis in opposite senses, the side before it
//   (modules 0-4) by phi = atan2(11 sin d, 5 + 11 cos d) of the joint's change d and the side
//   after it by d - phi (the chordal mean of 5 unturned and 11 turned modules stays put);
// * so a module at lever r from the joint accelerates by at most r s (|q''| + q'^2), s its
//   side's share; the centroid stays put, which moves the joint against both sides (their
//   displacements point the same way) and so keeps every module's lever within
//   rho = max(11/16 * 4 L, 5/16 * 11 L) = 3.44 L = 0.22 m (L = 6.39 cm). The step peaks at
//   |q''| ~ 55 rad/s^2 and |q'| ~ 3.7 rad/s with the default gains, so
//   |f| <= g + rho (|q''| + q'^2) ~ 9.81 + 0.22 * 69 = 25 m/s^2 (2.5 g; measured 16 m/s^2).
TEST(ChainTest, JointStepOfAStraightChainStaysPhysical) {
  Chain chain(Config(16, 7));
  std::vector<double> target(16, 0.0);
  HoldPositions(&chain, target, 0.6, [](const ChainTruth&) {});
  const std::vector<Eigen::Isometry3d> before = WorldPoses(chain.truth());
  const double q4_before = chain.truth().modules[4].joint_angle_rad;
  const Eigen::Vector3d joint_axis = before[4].linear().col(1);  // in the world
  target[4] = 0.3;
  double peak_f = 0, peak_qdd = 0, peak_qd = 0, peak_dq = 0;
  std::vector<double> turn(16, 0.0), off_axis(16, 0.0);
  double late_rate = 0;
  const double step_s = chain.time_s();
  HoldPositions(&chain, target, 3.0, [&](const ChainTruth& t) {
    const ModuleTruth& j = t.modules[4];
    peak_qdd = std::max(peak_qdd, std::abs(j.joint_accel_rad_s2));
    peak_qd = std::max(peak_qd, std::abs(j.joint_rate_rad_s));
    peak_dq = std::max(peak_dq, std::abs(j.joint_angle_rad - q4_before));
    for (size_t i = 0; i < 16; ++i) {
      const ModuleTruth& m = t.modules[i];
      peak_f = std::max(peak_f, m.specific_force_m_s2.norm());
      const Eigen::Vector3d w = LogSO3(m.world_pose.linear() * before[i].linear().transpose());  // world frame
      turn[i] = std::max(turn[i], w.norm());
      off_axis[i] = std::max(off_axis[i], (w - w.dot(joint_axis) * joint_axis).norm());
      if (t.time_s > step_s + 2.5) late_rate = std::max(late_rate, m.angular_rate_rad_s.norm());
    }
  });
  // The step the bound was derived for.
  ASSERT_GT(peak_dq, 0.29);
  ASSERT_LT(peak_qdd, 60.0);
  ASSERT_LT(peak_qd, 4.0);
  const double L = chain.config().geometry.link_length_m();
  const double rho = std::max(11.0 / 16 * 4 * L, 5.0 / 16 * 11 * L);
  EXPECT_LT(peak_f, kG_m_s2 + rho * (peak_qdd + peak_qd * peak_qd));
  EXPECT_LT(peak_f, 3 * kG_m_s2);
  const double phi = std::atan2(11 * std::sin(peak_dq), 5 + 11 * std::cos(peak_dq));
  for (size_t i = 0; i < 16; ++i) {
    // Turns about joint 4's axis only, by the side's share (0.01 rad: the other joints' jitter).
    EXPECT_LT(turn[i], (i <= 4 ? phi : peak_dq - phi) + 0.01) << "module " << i;
    EXPECT_LT(off_axis[i], 0.01) << "module " << i;
  }
  EXPECT_LT(turn[15], 0.3);  // the far end: not 90 deg
  // Gravity in module 4's frame, before and after: turned by the head side's share of the step.
  const Eigen::Vector3d g_before = before[4].linear().transpose() * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d f_after = chain.truth().modules[4].specific_force_m_s2;
  const double q4_change = chain.truth().modules[4].joint_angle_rad - q4_before;
  const double share = std::atan2(11 * std::sin(q4_change), 5 + 11 * std::cos(q4_change));
  EXPECT_NEAR(std::acos(std::clamp(g_before.dot(f_after.normalized()), -1.0, 1.0)), std::abs(share), 0.02);
  // And the chain has come to rest with the joint (it used to keep turning for 2 s).
  EXPECT_LT(late_rate, 0.2);
}

// A straight chain holding 0 on every joint: the position loops on the noisy encoders jitter
// the joints by < 1 mrad. The chain must stay where it is: no module turns by more than the
// joints between it and the far end could turn it (n max|q|), the accelerometers read gravity,
// and there is no drift (the last second's poses average to the first second's).
TEST(ChainTest, StraightChainAtRestStaysStill) {
  Chain chain(Config(16, 7));
  const std::vector<double> zero(16, 0.0);
  HoldPositions(&chain, zero, 0.5, [](const ChainTruth&) {});
  const std::vector<Eigen::Isometry3d> start = WorldPoses(chain.truth());
  double peak_q = 0, peak_turn = 0, peak_shift = 0, peak_force_error = 0;
  Eigen::Vector3d first_mean = Eigen::Vector3d::Zero(), last_mean = Eigen::Vector3d::Zero();
  const double t0 = chain.time_s();
  HoldPositions(&chain, zero, 5.0, [&](const ChainTruth& t) {
    for (size_t i = 0; i < 16; ++i) {
      const ModuleTruth& m = t.modules[i];
      peak_q = std::max(peak_q, std::abs(m.joint_angle_rad));
      peak_turn = std::max(peak_turn, Angle(start[i].linear(), m.world_pose.linear()));
      peak_shift = std::max(peak_shift, (m.world_pose.translation() - start[i].translation()).norm());
      const Eigen::Vector3d gravity = m.world_pose.linear().transpose() * Eigen::Vector3d(0, 0, kG_m_s2);
      peak_force_error = std::max(peak_force_error, (m.specific_force_m_s2 - gravity).norm());
    }
    // The tail's orientation, averaged over the first and the last second.
    const Eigen::Vector3d w = LogSO3(start[15].linear().transpose() * t.modules[15].world_pose.linear());
    if (t.time_s < t0 + 1.0) first_mean += w / 1000.0;
    if (t.time_s > t0 + 4.0) last_mean += w / 1000.0;
  });
  ASSERT_GT(peak_q, 0.0);
  ASSERT_LT(peak_q, 1e-3);
  EXPECT_LT(peak_turn, 16 * peak_q);
  EXPECT_LT(peak_shift, 1.02 * 16 * peak_q);  // the chain's length times the largest turn
  EXPECT_LT(peak_force_error, 0.3);
  // The averages differ by what is left of the jitter (~1e-4); a frame that drifts (integrates
  // the noise) would grow with time instead.
  EXPECT_LT((last_mean - first_mean).norm(), 5e-4);
}

// The truth's virtual chassis is that of the true module world poses (thesis A.2), computed
// here independently: the centroid, the singular values of the zero-mean positions and the
// principal axes of a clearly non-degenerate (planar, bent) shape; the anchor is another frame.
TEST(ChainTest, TruthHasTheVirtualChassisOfTheModulePoses) {
  Chain chain(Config(16, 7));
  HoldPositions(&chain, Arc(0.4), 1.5, [](const ChainTruth&) {});
  const ChainTruth& t = chain.truth();
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const ModuleTruth& m : t.modules) centroid += m.world_pose.translation() / 16.0;
  Eigen::MatrixXd p(16, 3);
  for (size_t i = 0; i < 16; ++i) p.row(static_cast<Eigen::Index>(i)) = (t.modules[i].world_pose.translation() - centroid).transpose();
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(p, Eigen::ComputeThinV);
  const Eigen::Isometry3d& vc = t.virtual_chassis_pose;
  EXPECT_LT((vc.translation() - centroid).norm(), 1e-12);
  EXPECT_TRUE(t.virtual_chassis_singular_values_m.isApprox(svd.singularValues(), 1e-9));
  EXPECT_GT(svd.singularValues()(1), 0.1 * svd.singularValues()(0));  // determined
  for (Eigen::Index k = 0; k < 3; ++k) {
    EXPECT_NEAR(std::abs(vc.linear().col(k).dot(svd.matrixV().col(k))), 1.0, 1e-9) << "axis " << k;
  }
  EXPECT_NEAR(vc.linear().determinant(), 1.0, 1e-12);
  EXPECT_GT(vc.linear().col(0).dot(t.modules[0].world_pose.translation() - centroid), 0);  // toward the head
  EXPECT_GT(Angle(vc.linear(), t.body_pose.linear()), 0.1);  // not the (module-mean) anchor
  EXPECT_LT((t.body_pose.translation() - centroid).norm(), 1e-12);  // both at the centroid
}

// A prescribed world moves the anchor, whatever the shape does: with a bent, held shape and a
// yaw turn, the anchor's pose is the prescribed one, every gyro reads the turn (give or take
// the joints' residual motion: a module turns relative to the anchor by at most the sum of the
// joint rates), and the truth's virtual chassis (a frame of the shape) turns with it: its pose
// relative to the anchor holds.
TEST(ChainTest, PrescribedWorldMovesTheAnchorOfABentChain) {
  PrescribedMotion m;
  MotionSegment hold;  // while the shape settles
  hold.duration_s = 3.0;
  MotionSegment turn;
  turn.duration_s = 10;
  turn.yaw_rate_rad_s = 0.3;
  m.segments = {hold, turn};
  const PrescribedWorld reference(m);
  Chain chain(Config(16, 7), std::make_unique<PrescribedWorld>(m));
  const std::vector<double> target = Arc(0.3);
  HoldPositions(&chain, target, 4.0, [](const ChainTruth&) {});
  const ChainTruth& t = chain.truth();
  const Eigen::Isometry3d vc_in_anchor = t.body_pose.inverse() * t.virtual_chassis_pose;
  HoldPositions(&chain, target, 1.0, [&](const ChainTruth& now) {
    EXPECT_TRUE(now.body_pose.isApprox(reference.BodyPose(now.time_s), 1e-12));
    double joint_rates = 0;
    for (const ModuleTruth& mt : now.modules) joint_rates += std::abs(mt.joint_rate_rad_s);
    for (const ModuleTruth& mt : now.modules) EXPECT_NEAR(mt.angular_rate_rad_s.norm(), 0.3, joint_rates + 1e-4);
  });
  const Eigen::Isometry3d later = t.body_pose.inverse() * t.virtual_chassis_pose;
  EXPECT_LT(Angle(later.linear(), vc_in_anchor.linear()), 2e-3);
  EXPECT_LT((later.translation() - vc_in_anchor.translation()).norm(), 1e-4);
  EXPECT_GT(Angle(reference.BodyPose(4.0).linear(), t.body_pose.linear()), 0.29);  // it did turn
}

// The level companion of PrescribedYawGivesGyroAndCentripetalTruth (whose 90 deg pitch stands
// the backbone, the anchor's x, upright, so every module sits on the turn axis and feels no
// centripetal acceleration): a straight chain lying level turns about the vertical through its
// centroid, and a module at horizontal distance r feels w^2 r toward the axis.
TEST(ChainTest, PrescribedYawOfALevelChainGivesCentripetalTruth) {
  PrescribedMotion m;
  MotionSegment turn;
  turn.duration_s = 10;
  turn.yaw_rate_rad_s = 0.3;
  m.segments.push_back(turn);
  Chain chain(Config(8), std::make_unique<PrescribedWorld>(m));
  chain.RunUntil(2.0);
  const Eigen::Vector3d origin = chain.truth().body_pose.translation();
  double farthest = 0;
  for (const ModuleTruth& t : chain.truth().modules) {
    EXPECT_NEAR(t.angular_rate_rad_s.norm(), 0.3, 1e-5);
    const Eigen::Vector2d r = (t.world_pose.translation() - origin).head<2>();
    const Eigen::Vector2d a = t.linear_accel_m_s2.head<2>();
    EXPECT_LT((a + 0.09 * r).norm(), 1e-4);  // -w^2 r
    farthest = std::max(farthest, r.norm());
  }
  EXPECT_GT(farthest, 0.2);
}

// The thesis's virtual chassis remains selectable as the anchor: for a clearly determined
// shape it is then the truth's virtual chassis, held still by a fixed world.
TEST(ChainTest, VirtualChassisAnchorIsSelectable) {
  ChainConfig c = Config(16, 7);
  c.body_frame = BodyFrameKind::kVirtualChassis;
  Chain chain(c);
  HoldPositions(&chain, Arc(0.4), 1.5, [](const ChainTruth&) {});
  EXPECT_TRUE(chain.truth().virtual_chassis_pose.isApprox(chain.truth().body_pose, 1e-9));
  EXPECT_TRUE(chain.truth().body_pose.isApprox(Eigen::Isometry3d::Identity(), 1e-12));
}

// Chain::Step is the emulator's hot path: with no serial traffic due (no links) a tick of
// kinematics, IMU truth (the anchor, the truth's virtual chassis), firmware and physics does
// not allocate.
TEST(ChainTest, StepWithoutSerialTrafficDoesNotAllocate) {
  Chain chain(Config(16, 7));
  chain.mutable_wiring()->clear();
  std::vector<double> target(16, 0.0);
  target[4] = 0.3;
  target[9] = -0.5;
  HoldPositions(&chain, target, 0.1, [](const ChainTruth&) {});  // commands in, shape bending
  testing::LimitMalloc guard;
  for (int k = 0; k < 200; ++k) chain.Step();
  EXPECT_EQ(guard.allocations(), 0);
}

// A hand holds a commanded chain (Fig. 3.6's mechanism): while held, the joints stay near where
// they were grabbed, the springs' deflection carrying the command; released, they reach it.
// Expected while held: the SEA spring k_s against the hold k_h leaves the joint at about
// k_s / (k_s + k_h) of the command's pull once the motor has moved to the command.
TEST(ChainTest, HoldStallsTheJointsAndReleasesThem) {
  ChainConfig c = Config(3);
  c.module.firmware.command_lifetime_ms = 0;
  HoldOptions h;
  h.start_s = 0;
  h.duration_s = 3;
  h.stiffness_Nm_rad = 100;
  Chain chain(c, std::make_unique<HeldWorld>(std::make_unique<FixedWorld>(), h));
  std::vector<uint8_t> payload(protocol::kMaxMetaBytes);
  payload.resize(protocol::EncodeMeta(protocol::ParseMetaText("command { position_rad: 0.8 }"), payload).size);
  std::vector<uint8_t> reply(protocol::kMaxMetaBytes);
  for (int i = 0; i < 3; ++i) chain.module(i).HandleMeta(payload, 0, reply);
  chain.RunUntil(2.5);
  for (const ModuleTruth& t : chain.truth().modules) {
    EXPECT_LT(std::abs(t.joint_angle_rad), 0.15) << "held";
    EXPECT_GT(std::abs(t.spring_torque_Nm), 1.0) << "the spring carries the command";
  }
  chain.RunUntil(6.0);
  for (const ModuleTruth& t : chain.truth().modules) EXPECT_NEAR(t.joint_angle_rad, 0.8, 0.05) << "released";
}

}  // namespace
}  // namespace snake::vcan_sim
