#include "snake/vcan_sim/chain.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>
#include <stdexcept>
#include <string>

#include "snake/common/random.h"

namespace snake::vcan_sim {
namespace {

constexpr double kGravity_m_s2 = 9.81;

int PortIndex(LinkEnd e) { return 2 * e.module + (e.port == Port::kProximal ? 0 : 1); }

}  // namespace

Chain::Chain(const ChainConfig& config) : Chain(config, std::make_unique<FixedWorld>()) {}

Chain::Chain(const ChainConfig& config, std::unique_ptr<World> world)
    : config_(config),
      world_(std::move(world)),
      anchor_tracker_(config.body_frame, config.geometry),
      truth_vc_(BodyFrameKind::kVirtualChassis, config.geometry, config.truth_virtual_chassis_blend) {
  if (config_.num_modules < 1 || config_.num_modules > 64) {
    throw std::invalid_argument("chain: num_modules = " + std::to_string(config_.num_modules) +
                                " (must be 1..64)");
  }
  if (!(config_.tick_s > 0)) throw std::invalid_argument("chain: tick_s must be positive");
  if (!config_.address_blocks.empty()) {
    int sum = 0;
    for (const int b : config_.address_blocks) {
      if (b < 1) throw std::invalid_argument("chain: address block of " + std::to_string(b) + " modules (must be >= 1)");
      sum += b;
    }
    if (sum != config_.num_modules) {
      throw std::invalid_argument("chain: address blocks add up to " + std::to_string(sum) + " modules, the chain has " +
                                  std::to_string(config_.num_modules));
    }
  }
  if (!world_) throw std::invalid_argument("chain: no world model");
  BuildIdentities();
  const size_t n = modules_.size();
  for (size_t i = 0; i + 1 < n; ++i) {
    wiring_.push_back({{static_cast<int>(i), Port::kDistal}, {static_cast<int>(i + 1), Port::kProximal}, false, {}});
  }
  parsers_.resize(2 * n);
  IndexWiring();
  port_busy_until_.assign(2 * n, 0.0);
  angles_.assign(n, 0.0);
  module_world_pose_.assign(n, Eigen::Isometry3d::Identity());
  rates_.assign(n, 0.0);
  torques_.assign(n, 0.0);
  projected_.assign(n, 0.0);
  for (auto& f : fk_) f.resize(n);
  imu_.resize(n);
  truth_.modules.resize(n);
  ComputeKinematics();
}

void Chain::BuildIdentities() {
  const int n = config_.num_modules;
  Rng rng(config_.seed);
  // Serials: distinct, never 0 or the broadcast value, and not in chain order.
  std::vector<uint32_t> serials;
  std::set<uint32_t> used;
  while (static_cast<int>(serials.size()) < n) {
    const auto s = static_cast<uint32_t>(rng.Next());
    if (s == 0 || s == 0xffffffffu || !used.insert(s & 0xffffffu).second) continue;
    serials.push_back(s);
  }
  if (n >= 3 && std::is_sorted(serials.begin(), serials.end())) std::swap(serials[0], serials[1]);
  // Addresses: a shuffled permutation, never the identity (for n >= 2), within each block.
  std::vector<int> blocks = config_.address_blocks;
  if (blocks.empty()) blocks = {n};
  std::vector<int> perm(static_cast<size_t>(n));
  std::iota(perm.begin(), perm.end(), 0);
  int first = 0;
  for (const int size : blocks) {
    int* p = perm.data() + first;
    for (int i = size - 1; i > 0; --i) std::swap(p[i], p[rng.Below(static_cast<uint64_t>(i) + 1)]);
    if (size >= 2 && std::is_sorted(p, p + size)) std::swap(p[0], p[1]);
    first += size;
  }

  for (int i = 0; i < n; ++i) {
    ModuleIdentity id;
    id.serial = serials[static_cast<size_t>(i)];
    id.mac = 0x02534e000000ull | (id.serial & 0xffffffu);  // locally administered "\x02SN"
    id.ipv4 = config_.ipv4_base + static_cast<uint32_t>(config_.ipv4_first_host + perm[static_cast<size_t>(i)]);
    id.type = i == 0 ? ModuleType::kHead : (i == n - 1 ? ModuleType::kTail : ModuleType::kBody);
    modules_.push_back(std::make_unique<Module>(config_.module, id, rng.Next()));
  }
}

void Chain::ComputeKinematics() {
  const size_t n = modules_.size();
  for (size_t i = 0; i < n; ++i) {
    const SeaState& s = modules_[i]->plant().state();
    angles_[i] = s.output_rad;
    rates_[i] = s.output_rate_rad_s;
  }
  // Three nearby shapes (Taylor projection of the joint state) and body poses, for exact
  // finite differences of every module's world pose.
  const double h = config_.imu_difference_step_s;
  const double t = time_s_;
  const double dts[3] = {-h, 0.0, h};
  Eigen::Isometry3d world_pose[3][64];
  bool placed_by_world = false;
  for (int k : {1, 0, 2}) {  // the committed (t) frame first: the others keep continuity with it
    const double d = dts[k];
    for (size_t i = 0; i < n; ++i) {
      const SeaState& s = modules_[i]->plant().state();
      projected_[i] = s.output_rad + s.output_rate_rad_s * d + 0.5 * s.output_accel_rad_s2 * d * d;
    }
    ForwardKinematics(config_.geometry, projected_, fk_[k]);
    const Eigen::Isometry3d body = anchor_tracker_.Compute(fk_[k], k == 1);
    const Eigen::Isometry3d body_world = world_->BodyPose(t + d);
    if (k == 1) truth_.body_pose = body_world;
    if (world_->ModulePoses(t + d, JointState{projected_, rates_}, std::span<Eigen::Isometry3d>(world_pose[k], n))) {
      placed_by_world = true;
      continue;  // a world that simulates the bodies itself
    }
    const Eigen::Isometry3d to_world = body_world * body.inverse();
    for (size_t i = 0; i < n; ++i) world_pose[k][i] = to_world * fk_[k][i];
  }
  truth_.time_s = t;
  // The truth's virtual chassis comes from the world poses rather than the anchor, so that it
  // is that of the true module poses also in a world that places the modules itself. The mean
  // frame is covariant, so a module-mean anchor's world pose is the world poses' mean frame:
  // it is passed instead of being computed again.
  const Eigen::Matrix3d anchor_rotation = truth_.body_pose.linear();
  const bool anchor_is_mean = config_.body_frame == BodyFrameKind::kModuleMean && !placed_by_world;
  truth_.virtual_chassis_pose = truth_vc_.Compute(std::span<const Eigen::Isometry3d>(world_pose[1], n), true,
                                                  anchor_is_mean ? &anchor_rotation : nullptr);
  truth_.virtual_chassis_singular_values_m = truth_vc_.singular_values_m();
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d& pm = world_pose[0][i].translation();
    const Eigen::Vector3d& p0 = world_pose[1][i].translation();
    const Eigen::Vector3d& pp = world_pose[2][i].translation();
    const Eigen::Vector3d accel = (pp - 2.0 * p0 + pm) / (h * h);
    const Eigen::Matrix3d R0 = world_pose[1][i].linear();
    const Eigen::Vector3d f = R0.transpose() * (accel + Eigen::Vector3d(0, 0, kGravity_m_s2));
    const Eigen::Vector3d w =
        LogSO3(world_pose[0][i].linear().transpose() * world_pose[2][i].linear()) / (2.0 * h);
    ModuleTruth& mt = truth_.modules[i];
    const SeaState& s = modules_[i]->plant().state();
    mt.joint_angle_rad = s.output_rad;
    mt.joint_rate_rad_s = s.output_rate_rad_s;
    mt.joint_accel_rad_s2 = s.output_accel_rad_s2;
    mt.motor_angle_rad = s.motor_rad;
    mt.spring_torque_Nm = s.spring_torque_Nm;
    mt.winding_C = modules_[i]->thermal_plant().winding_C();
    mt.world_pose = world_pose[1][i];
    mt.angular_rate_rad_s = w;
    mt.specific_force_m_s2 = f;
    mt.linear_accel_m_s2 = accel;
    imu_[i].specific_force_m_s2 = {f.x(), f.y(), f.z()};
    imu_[i].angular_rate_rad_s = {w.x(), w.y(), w.z()};
  }
}

void Chain::IndexWiring() {
  // Rebuilt every tick (the wiring may be changed between ticks): O(links), where a search
  // per port would be O(modules x links).
  port_link_.assign(2 * modules_.size(), -1);
  for (size_t i = 0; i < wiring_.size(); ++i) {
    const SerialLink& l = wiring_[i];
    for (const LinkEnd& e : {l.a, l.b}) {
      int& slot = port_link_[static_cast<size_t>(PortIndex(e))];
      if (slot < 0) slot = static_cast<int>(i);
    }
  }
}

const SerialLink* Chain::LinkAt(LinkEnd end) const {
  const int i = port_link_[static_cast<size_t>(PortIndex(end))];
  return i < 0 ? nullptr : &wiring_[static_cast<size_t>(i)];
}

Chain::PortParser& Chain::Parser(LinkEnd end) { return parsers_[static_cast<size_t>(PortIndex(end))]; }

void Chain::Schedule(std::optional<LinkEnd> to, std::vector<uint8_t> bytes, double start_s,
                     double* busy_until, const LinkImpairment* impairment) {
  const double begin = std::max(start_s, *busy_until);
  const double duration = static_cast<double>(bytes.size()) * 10.0 / config_.serial_baud;
  *busy_until = begin + duration;
  const double arrival = begin + duration + config_.serial_latency_s;
  if (impairment == nullptr || !impairment->active()) {
    events_.push(SerialEvent{arrival, event_order_++, to, std::move(bytes)});
    return;
  }
  serial_faults_.set_impairment(*impairment);
  double arrivals[2];
  const int n = serial_faults_.Schedule(arrival, arrivals);
  for (int i = 0; i < n; ++i) events_.push(SerialEvent{arrivals[i], event_order_++, to, bytes});
}

void Chain::SendFromPort(LinkEnd from, std::span<const uint8_t> payload, double t_s) {
  std::vector<uint8_t> frame(protocol::SerialFrameMaxSize(payload.size()));
  frame.resize(protocol::EncodeSerialFrame(payload, frame));
  double& busy = port_busy_until_[static_cast<size_t>(PortIndex(from))];
  if (host_end_ && host_end_->module == from.module && host_end_->port == from.port) {
    Schedule(std::nullopt, std::move(frame), t_s, &busy);
    return;
  }
  const SerialLink* link = LinkAt(from);
  if (link == nullptr || link->cut) return;  // nothing plugged in, or a broken link
  const bool from_a = link->a.module == from.module && link->a.port == from.port;
  Schedule(from_a ? link->b : link->a, std::move(frame), t_s, &busy, &link->impairment);
}

void Chain::ServiceSerial(double t_s) {
  while (!events_.empty() && events_.top().time_s <= t_s) {
    SerialEvent e = events_.top();
    events_.pop();
    if (!e.to) {
      if (to_host_) to_host_(e.bytes);
      continue;
    }
    const LinkEnd to = *e.to;
    Module& m = *modules_[static_cast<size_t>(to.module)];
    protocol::SerialFrameParser& parser = Parser(to).parser;
    const uint8_t* p = e.bytes.data();
    const uint8_t* end = p + e.bytes.size();
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      p = next;
      if (result != protocol::FrameResult::kComplete) continue;
      const std::vector<uint8_t> payload(parser.payload().begin(), parser.payload().end());
      m.OnSerialFrame(to.port, payload, e.time_s, [&](Port out, std::span<const uint8_t> bytes) {
        SendFromPort({to.module, out}, bytes, e.time_s);
      });
    }
  }
}

void Chain::CutLinkAfter(int i) {
  for (SerialLink& l : wiring_) {
    if ((l.a.module == i && l.b.module == i + 1) || (l.b.module == i && l.a.module == i + 1)) l.cut = true;
  }
}

void Chain::AttachHostSerial(LinkEnd end, std::function<void(std::span<const uint8_t>)> to_host) {
  host_end_ = end;
  to_host_ = std::move(to_host);
}

void Chain::HostSerialWrite(std::span<const uint8_t> bytes) {
  if (!host_end_) return;
  Schedule(*host_end_, std::vector<uint8_t>(bytes.begin(), bytes.end()), time_s_, &host_busy_until_);
}

void Chain::Step() {
  const double dt = config_.tick_s;
  const double t = time_s_;
  const size_t n = modules_.size();
  IndexWiring();
  ComputeKinematics();
  // Neighbour announcements due now, then all serial traffic up to this tick.
  std::array<uint8_t, protocol::kMaxMetaBytes> buf{};
  for (size_t i = 0; i < n; ++i) {
    for (Port port : {Port::kProximal, Port::kDistal}) {
      const LinkEnd end{static_cast<int>(i), port};
      if (host_end_ && host_end_->module == end.module && host_end_->port == port) continue;
      if (LinkAt(end) == nullptr) continue;
      const size_t size = modules_[i]->MakeAnnounce(port, t, buf);
      if (size > 0) SendFromPort(end, std::span<const uint8_t>(buf.data(), size), t);
    }
  }
  ServiceSerial(t);
  for (size_t i = 0; i < n; ++i) modules_[i]->Tick(t, dt, imu_[i]);
  for (size_t i = 0; i < n; ++i) module_world_pose_[i] = truth_.modules[i].world_pose;
  world_->JointTorques(t, JointState{angles_, rates_, module_world_pose_}, torques_);
  for (size_t i = 0; i < n; ++i) {
    modules_[i]->StepPhysics(torques_[i], dt, t);
    modules_[i]->ExpireNeighbors(t);
  }
  time_s_ = t + dt;
}

void Chain::RunUntil(double t_end_s) {
  while (time_s_ < t_end_s - 1e-12) Step();
}

}  // namespace snake::vcan_sim
