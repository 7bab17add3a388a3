#include "snake/vcan_sim/world.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace snake::vcan_sim {
namespace {
constexpr double kTwoPi = 6.283185307179586;
}  // namespace

Eigen::Matrix3d EulerZyx(double yaw, double pitch, double roll) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

void World::JointTorques(double, const JointState&, std::span<double> torque_Nm) const {
  std::fill(torque_Nm.begin(), torque_Nm.end(), 0.0);
}

FixedWorld::FixedWorld(double roll_rad, double pitch_rad, double yaw_rad, Eigen::Vector3d position_m) {
  pose_.setIdentity();
  pose_.linear() = EulerZyx(yaw_rad, pitch_rad, roll_rad);
  pose_.translation() = position_m;
}

Eigen::Isometry3d FixedWorld::BodyPose(double) const { return pose_; }

PrescribedWorld::PrescribedWorld(PrescribedMotion motion) : m_(std::move(motion)) {
  double t = 0;
  for (const auto& s : m_.segments) {
    start_s_.push_back(t);
    t += s.duration_s;
  }
  start_s_.push_back(t);  // end of the last segment
}

void PrescribedWorld::Integrate(double t, Eigen::Vector3d* angles, Eigen::Vector3d* position) const {
  *angles = Eigen::Vector3d(m_.initial_yaw_rad, m_.initial_pitch_rad, m_.initial_roll_rad);
  *position = m_.initial_position_m;
  const size_t n = m_.segments.size();
  // Rates of segment k apply on [start_k, start_k+1); at each start the rate blends from the
  // previous one with a smoothstep over blend_s (the integral of the smoothstep is exact).
  const auto rates = [&](size_t k) {
    if (k >= n) return std::pair<Eigen::Vector3d, Eigen::Vector3d>{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
    const auto& s = m_.segments[k];
    return std::pair<Eigen::Vector3d, Eigen::Vector3d>{
        Eigen::Vector3d(s.yaw_rate_rad_s, s.pitch_rate_rad_s, s.roll_rate_rad_s), s.velocity_m_s};
  };
  Eigen::Vector3d prev_w = Eigen::Vector3d::Zero(), prev_v = Eigen::Vector3d::Zero();
  for (size_t k = 0; k <= n; ++k) {
    const double t0 = start_s_[k];
    if (t <= t0) break;
    const double t1 = k < n ? start_s_[k + 1] : t;
    const double te = std::min(t, t1);
    const auto [w, v] = rates(k);
    const double T = std::max(1e-9, m_.blend_s);
    const double d = te - t0;
    // Integral over [t0, t0 + d] of prev + (cur - prev) * smoothstep((tau - t0) / T).
    const double u = std::min(d / T, 1.0);
    const double blend_integral = T * (u * u * u - 0.5 * u * u * u * u) + std::max(0.0, d - T);
    *angles += prev_w * d + (w - prev_w) * blend_integral;
    *position += prev_v * d + (v - prev_v) * blend_integral;
    prev_w = w;
    prev_v = v;
    if (k == n) break;
  }
}

Eigen::Isometry3d PrescribedWorld::BodyPose(double t_s) const {
  Eigen::Vector3d angles, position;
  Integrate(t_s, &angles, &position);
  const double roll = angles(2) + m_.roll_amplitude_rad * std::sin(kTwoPi * m_.roll_frequency_Hz * t_s);
  const double pitch = angles(1) + m_.pitch_amplitude_rad * std::sin(kTwoPi * m_.pitch_frequency_Hz * t_s);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = EulerZyx(angles(0), pitch, roll);
  pose.translation() = position;
  return pose;
}

double EnvironmentConstraint::PoleContactAmplitude(double pole_radius_m, double link_length_m,
                                                   double module_radius_m) {
  return 2.0 * link_length_m / (pole_radius_m + module_radius_m);
}

ConstrainedWorld::ConstrainedWorld(std::unique_ptr<World> inner, EnvironmentConstraint constraint)
    : inner_(std::move(inner)), c_(std::move(constraint)) {
  std::sort(c_.schedule.begin(), c_.schedule.end(),
            [](const ContactPhase& a, const ContactPhase& b) { return a.start_s < b.start_s; });
}

double ConstrainedWorld::ContactAmplitude(double t_s) const {
  double a = c_.schedule.empty() ? 1e9 : c_.schedule.front().contact_amplitude_rad;
  for (const auto& p : c_.schedule) {
    if (t_s >= p.start_s) a = p.contact_amplitude_rad;
  }
  return a;
}

template <class Limit>
void ConstrainedWorld::PushPairs(const JointState& j, Limit limit_rad, std::span<double> torque_Nm) const {
  const size_t n = j.angle_rad.size();
  for (size_t i = 0; i + 1 < n; ++i) {
    const double limit = limit_rad(static_cast<int>(i));
    const double a = j.angle_rad[i], b = j.angle_rad[i + 1];
    const double r = std::hypot(a, b);
    if (r <= limit || r == 0) continue;
    const double ua = a / r, ub = b / r;
    const double radial_rate = ua * j.rate_rad_s[i] + ub * j.rate_rad_s[i + 1];
    // Push back along the curvature vector; damp only motion into the wall.
    const double push = c_.stiffness_Nm_rad * (r - limit) +
                        (radial_rate > 0 ? c_.damping_Nms_rad * radial_rate : 0.0);
    torque_Nm[i] -= 0.5 * push * ua;
    torque_Nm[i + 1] -= 0.5 * push * ub;
  }
}

void ConstrainedWorld::JointTorques(double t_s, const JointState& j, std::span<double> torque_Nm) const {
  inner_->JointTorques(t_s, j, torque_Nm);
  const double limit = ContactAmplitude(t_s);
  PushPairs(j, [limit](int) { return limit; }, torque_Nm);
}

double BendWorldAngle_rad(const Eigen::Matrix3d& world_from_head_side, const Eigen::Matrix3d& world_from_tail_side) {
  const Eigen::Vector3d f_tail = -world_from_tail_side.col(2);
  const Eigen::Vector3d f_head = -world_from_head_side.col(2);
  const Eigen::Vector3d turn = f_head - f_head.dot(f_tail) * f_tail;
  const Eigen::Vector3d left = Eigen::Vector3d::UnitZ().cross(f_tail).normalized();
  const Eigen::Vector3d down = left.cross(f_tail);
  return std::atan2(turn.dot(down), turn.dot(left));
}

JunctionWorld::JunctionWorld(std::unique_ptr<World> inner, EnvironmentConstraint pipe, JunctionOptions junction)
    : ConstrainedWorld(std::move(inner), std::move(pipe)), j_(junction) {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("JunctionOptions::" + what);
  };
  need(std::isfinite(j_.start_s) && j_.start_s >= 0, "start_s must be finite and >= 0, not " + std::to_string(j_.start_s));
  need(std::isfinite(j_.start_location_SL), "start_location_SL must be finite");
  need(std::isfinite(j_.travel_SL_per_s), "travel_SL_per_s must be finite");
  need(std::isfinite(j_.window_SL) && j_.window_SL > 0, "window_SL must be > 0, not " + std::to_string(j_.window_SL));
  need(std::isfinite(j_.branch_angle_rad), "branch_angle_rad must be finite");
  need(std::isfinite(j_.half_width_rad) && j_.half_width_rad > 0 && j_.half_width_rad <= std::numbers::pi,
       "half_width_rad must be in (0, pi], not " + std::to_string(j_.half_width_rad));
  double widest = 0;
  for (const ContactPhase& p : c_.schedule) widest = std::max(widest, p.contact_amplitude_rad);
  need(std::isfinite(j_.branch_amplitude_rad) && j_.branch_amplitude_rad >= widest,
       "branch_amplitude_rad = " + std::to_string(j_.branch_amplitude_rad) +
           " must be >= the pipe's largest contact amplitude " + std::to_string(widest) +
           " (the branch opens the wall)");
}

double JunctionWorld::Location_SL(double t_s) const {
  if (t_s < j_.start_s) return std::nan("");
  return j_.start_location_SL + j_.travel_SL_per_s * (t_s - j_.start_s);
}

bool JunctionWorld::PairOpen(double t_s, int i, std::span<const Eigen::Isometry3d> poses) const {
  const int m = static_cast<int>(poses.size());
  if (m < 3 || i < 0 || i + 1 >= m) return false;
  const double location = Location_SL(t_s);
  if (!(std::abs((i + 0.5) / (m - 1) - location) <= 0.5 * j_.window_SL)) return false;  // NaN: closed
  // The pair's bend: from module i's frame (before joint i) to the frame after joint i + 1,
  // module i + 2's (the last pair has none: module i + 1's, after joint i only).
  const int tail = std::min(i + 2, m - 1);
  const double direction = BendWorldAngle_rad(poses[static_cast<size_t>(i)].linear(),
                                              poses[static_cast<size_t>(tail)].linear());
  return std::abs(std::remainder(direction - j_.branch_angle_rad, 2 * std::numbers::pi)) <= j_.half_width_rad;
}

void JunctionWorld::JointTorques(double t_s, const JointState& j, std::span<double> torque_Nm) const {
  if (j.module_world_pose.size() != j.angle_rad.size()) {
    throw std::invalid_argument("JunctionWorld::JointTorques needs one module pose per joint (" +
                                std::to_string(j.angle_rad.size()) + "), got " +
                                std::to_string(j.module_world_pose.size()));
  }
  inner_->JointTorques(t_s, j, torque_Nm);
  const double wall = ContactAmplitude(t_s);
  PushPairs(
      j, [&](int i) { return PairOpen(t_s, i, j.module_world_pose) ? j_.branch_amplitude_rad : wall; }, torque_Nm);
}

HeldWorld::HeldWorld(std::unique_ptr<World> inner, HoldOptions hold) : inner_(std::move(inner)), h_(std::move(hold)) {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("HoldOptions::" + what);
  };
  need(inner_ != nullptr, "the wrapped world is null");
  need(std::isfinite(h_.start_s) && h_.start_s >= 0, "start_s must be finite and >= 0, not " + std::to_string(h_.start_s));
  need(std::isfinite(h_.duration_s) && h_.duration_s > 0,
       "duration_s must be finite and > 0, not " + std::to_string(h_.duration_s));
  need(std::isfinite(h_.stiffness_Nm_rad) && h_.stiffness_Nm_rad >= 0,
       "stiffness_Nm_rad must be finite and >= 0, not " + std::to_string(h_.stiffness_Nm_rad));
  need(std::isfinite(h_.damping_Nms_rad) && h_.damping_Nms_rad >= 0,
       "damping_Nms_rad must be finite and >= 0, not " + std::to_string(h_.damping_Nms_rad));
  for (int j : h_.joints) need(j >= 0, "joints has a negative index " + std::to_string(j));
}

void HeldWorld::JointTorques(double t_s, const JointState& j, std::span<double> torque_Nm) const {
  inner_->JointTorques(t_s, j, torque_Nm);
  if (!Holding(t_s)) {
    held_rad_.clear();  // a later hold grabs the chain where it is then
    return;
  }
  const size_t n = j.angle_rad.size();
  if (held_rad_.size() != n) {
    for (int i : h_.joints) {
      if (static_cast<size_t>(i) >= n) {
        throw std::invalid_argument("HoldOptions::joints has joint " + std::to_string(i) + " but the chain has " +
                                    std::to_string(n) + " joints");
      }
    }
    held_rad_.assign(j.angle_rad.begin(), j.angle_rad.end());
  }
  auto pull = [&](size_t i) {
    torque_Nm[i] -= h_.stiffness_Nm_rad * (j.angle_rad[i] - held_rad_[i]) + h_.damping_Nms_rad * j.rate_rad_s[i];
  };
  if (h_.joints.empty()) {
    for (size_t i = 0; i < n; ++i) pull(i);
  } else {
    for (int i : h_.joints) pull(static_cast<size_t>(i));
  }
}

}  // namespace snake::vcan_sim
