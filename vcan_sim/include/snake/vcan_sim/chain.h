#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <queue>
#include <span>
#include <vector>

#include <Eigen/Geometry>

#include "snake/protocol/framing.h"
#include "snake/vcan_sim/kinematics.h"
#include "snake/vcan_sim/link_impairment.h"
#include "snake/vcan_sim/module.h"
#include "snake/vcan_sim/world.h"

// A chain of emulated modules in a world, stepped at 1 kHz.
//
// * Identity: serials, MACs and IP addresses are drawn from the seed and shuffled, so the chain
//   order matches neither the order of the serials nor that of the addresses: autonumbering has
//   real work to do.
// * Serial links: each module's distal port is wired to the next module's proximal port. The
//   links carry COBS/CRC frames at a configured baud rate (each port parses its bytes with the
//   protocol's SerialFrameParser): the modules' LinkAnnounce messages, and the host's traffic
//   when a host is plugged into the tail's free distal port.
// * Ground truth: every module's true world pose, rates and joint angle, available through
//   truth(); it never travels on the protocol path.
namespace snake::vcan_sim {

struct ChainConfig {
  int num_modules = 16;  // 1..64
  uint64_t seed = 1;
  ChainGeometry geometry;
  ModuleConfig module;
  /// The anchor: the frame of the chain the world holds still (FixedWorld) or moves
  /// (PrescribedWorld); every module's world pose is the world's pose of it composed with the
  /// modules' poses relative to it. The default, the modules' mean frame, moves smoothly with
  /// the joint angles for every shape. kVirtualChassis is the thesis's body frame, but as an
  /// anchor it swings the whole chain through up to 90 deg when a nearly straight or otherwise
  /// ambiguous shape bends slightly (A.4). The true virtual chassis is in the truth either way.
  BodyFrameKind body_frame = BodyFrameKind::kModuleMean;
  /// The truth's virtual chassis takes axes from the mean frame only where the shape is nearly
  /// degenerate (two singular values with S_a^2 - S_b^2 below 1e-6 S1^2 fully, 1e-4 S1^2
  /// partly: S2/S1 < 0.001 and 0.01 for a flat shape), so it is the thesis's principal axes
  /// wherever an estimator would use them (the extract's class-2 flag: S2/S1 < 0.02).
  VirtualChassisBlend truth_virtual_chassis_blend{1e-6, 1e-4};
  double tick_s = 1e-3;
  /// Step of the finite differences that give the IMU truth from the true world poses
  /// (thesis_estimation.md 7.6: dt = 1e-4).
  double imu_difference_step_s = 1e-4;
  /// Module i gets 127.0.0.(first_host + p(i)) for a shuffled p, unless ipv4_base is changed.
  uint32_t ipv4_base = 0x7f000000;  // 127.0.0.0
  int ipv4_first_host = 10;
  /// Addresses in blocks of these sizes, head first, shuffled within each block only (a
  /// block is then one chain of a snake on several). Empty: one block. Must sum to num_modules.
  std::vector<int> address_blocks;
  double serial_baud = 1e6;            // RS-485 neighbour links, 10 bits per byte
  double serial_latency_s = 50e-6;     // per hop, processing included
};

/// One end of a serial link: a module (chain index) and one of its ports.
struct LinkEnd {
  int module = 0;
  Port port = Port::kDistal;
};

/// A serial link between two module ports. `cut` stops all traffic (a broken chain);
/// `impairment` loses, delays, duplicates or reorders its frames.
struct SerialLink {
  LinkEnd a;
  LinkEnd b;
  bool cut = false;
  LinkImpairment impairment;
};

/// Ground truth of one module at the current time.
struct ModuleTruth {
  double joint_angle_rad = 0;
  double joint_rate_rad_s = 0;
  double joint_accel_rad_s2 = 0;
  double motor_angle_rad = 0;
  double spring_torque_Nm = 0;
  double winding_C = 0;
  Eigen::Isometry3d world_pose = Eigen::Isometry3d::Identity();  // module (IMU) frame in world
  Eigen::Vector3d angular_rate_rad_s = Eigen::Vector3d::Zero();  // in the module frame
  Eigen::Vector3d specific_force_m_s2 = Eigen::Vector3d::Zero(); // in the module frame
  Eigen::Vector3d linear_accel_m_s2 = Eigen::Vector3d::Zero();   // in the world frame
};

struct ChainTruth {
  double time_s = 0;
  /// The anchor (ChainConfig::body_frame) in the world: what World::BodyPose() gives, the frame
  /// a FixedWorld holds still and a PrescribedWorld moves. Its origin is the module centroid
  /// for the module-mean and virtual-chassis anchors.
  Eigen::Isometry3d body_pose = Eigen::Isometry3d::Identity();
  /// The thesis's virtual chassis (A.2: centroid and principal axes, x toward the head at the
  /// start, signs continuous in time) of the true module world poses, whatever the anchor: the
  /// body frame B of the estimators (thesis_estimation.md 1), for their accuracy tables.
  Eigen::Isometry3d virtual_chassis_pose = Eigen::Isometry3d::Identity();
  /// Its singular values S1 >= S2 >= S3 (m). Where two nearly coincide (A.4: S2 ~ S3 ~ 0 for a
  /// straight chain) the virtual chassis is not determined by the shape and can turn fast.
  Eigen::Vector3d virtual_chassis_singular_values_m = Eigen::Vector3d::Zero();
  std::vector<ModuleTruth> modules;  // chain order, 0 = head
};

class Chain {
 public:
  /// @throws std::invalid_argument if num_modules is outside 1..64 or the tick is not positive.
  Chain(const ChainConfig& config, std::unique_ptr<World> world);
  explicit Chain(const ChainConfig& config);

  int size() const { return static_cast<int>(modules_.size()); }
  /// Module by physical chain index (0 = head).
  Module& module(int index) { return *modules_[static_cast<size_t>(index)]; }
  const Module& module(int index) const { return *modules_[static_cast<size_t>(index)]; }
  double time_s() const { return time_s_; }
  const ChainConfig& config() const { return config_; }
  const World& world() const { return *world_; }
  const ChainTruth& truth() const { return truth_; }

  /// One control tick: kinematics and IMU truth, serial traffic due, every module's tick, the
  /// environment's torques, the physics. Simulation thread only.
  void Step();
  /// Steps until time_s() >= t_end.
  void RunUntil(double t_end_s);
  /// Delivers the serial frames due up to `t_s` (also called inside Step()).
  void ServiceSerial(double t_s);

  // ---- wiring and serial host port (simulation thread) ----
  std::vector<SerialLink>* mutable_wiring() { return &wiring_; }
  /// Cuts the link between modules i and i+1 (the T28 broken chain).
  void CutLinkAfter(int i);
  /// Host serial bytes go into this module port (default: the tail's distal port).
  void AttachHostSerial(LinkEnd end, std::function<void(std::span<const uint8_t>)> to_host);
  /// Bytes from the host, delivered after their transmission time on the host link.
  void HostSerialWrite(std::span<const uint8_t> bytes);

 private:
  struct SerialEvent {
    double time_s;
    uint64_t order;  // FIFO among equal times
    std::optional<LinkEnd> to;  // absent: to the host
    std::vector<uint8_t> bytes;
    bool operator>(const SerialEvent& o) const {
      return time_s != o.time_s ? time_s > o.time_s : order > o.order;
    }
  };
  struct PortParser {
    protocol::SerialFrameParser parser{protocol::kMaxMetaBytes};
  };

  void BuildIdentities();
  void ComputeKinematics();
  void SendFromPort(LinkEnd from, std::span<const uint8_t> payload, double t_s);
  void Schedule(std::optional<LinkEnd> to, std::vector<uint8_t> bytes, double start_s, double* busy_until,
                const LinkImpairment* impairment = nullptr);
  const SerialLink* LinkAt(LinkEnd end) const;
  void IndexWiring();
  PortParser& Parser(LinkEnd end);

  ChainConfig config_;
  std::unique_ptr<World> world_;
  std::vector<std::unique_ptr<Module>> modules_;
  double time_s_ = 0;
  ChainTruth truth_;
  BodyFrameTracker anchor_tracker_;  // ChainConfig::body_frame, in the base frame
  BodyFrameTracker truth_vc_;        // the virtual chassis of the true world poses
  std::vector<SerialLink> wiring_;
  std::vector<PortParser> parsers_;              // 2 per module
  std::vector<double> port_busy_until_;          // 2 per module: when the port's TX is free
  std::vector<int> port_link_;                   // 2 per module: index into wiring_, or -1
  std::priority_queue<SerialEvent, std::vector<SerialEvent>, std::greater<SerialEvent>> events_;
  uint64_t event_order_ = 0;
  ImpairedLink serial_faults_{LinkImpairment{}, 0x5e41a1};
  std::optional<LinkEnd> host_end_;
  std::function<void(std::span<const uint8_t>)> to_host_;
  double host_busy_until_ = 0;
  // Scratch, sized once.
  std::vector<double> angles_, rates_, torques_, projected_;
  std::vector<Eigen::Isometry3d> module_world_pose_;  // truth_.modules' poses, for the world
  std::vector<Eigen::Isometry3d> fk_[3];
  std::vector<ImuTruth> imu_;
};

}  // namespace snake::vcan_sim
