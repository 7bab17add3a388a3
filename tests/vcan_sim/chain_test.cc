// A whole chain: shuffled identities, neighbour tables over the serial links (T27-T30), the
// serial host port, the IMU truth and the environment constraint.
#include "snake/vcan_sim/chain.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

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
