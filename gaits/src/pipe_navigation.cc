#include "snake/gaits/pipe_navigation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include <Eigen/Geometry>

namespace snake::gaits {
namespace {

using common::GaitModel;

constexpr double kPi = std::numbers::pi;
constexpr std::size_t kA = common::kAmplitude;
constexpr std::size_t kAk = common::kBendAmplitude_rad_per_SL;
constexpr std::size_t kPhi = common::kBendDirection_rad;
constexpr std::size_t kMu = common::kBendLocation_SL;
constexpr std::size_t kSigma = common::kBendWidth_SL;
constexpr unsigned kBendEntries = (1u << kAk) | (1u << kPhi) | (1u << kMu);

constexpr const char* kNames[kPipeParameterCount] = {"gamma", "A", "nu", "A_kappa", "phi", "mu", "sigma"};

[[noreturn]] void Bad(const std::string& name, double value, const char* valid) {
  char buf[240];
  std::snprintf(buf, sizeof buf, "PipeNavigatorOptions::%s = %.9g is outside the valid range %s", name.c_str(), value,
                valid);
  throw std::invalid_argument(buf);
}

void CheckRange(const std::string& name, double v, double lo, double hi, const char* valid) {
  if (!std::isfinite(v) || v < lo || v > hi) Bad(name, v, valid);
}

double Wrap(double a) { return std::remainder(a, 2 * kPi); }

}  // namespace

std::string_view ToString(BendDirection d) {
  switch (d) {
    case BendDirection::kLeft: return "left";
    case BendDirection::kRight: return "right";
    case BendDirection::kUp: return "up";
    case BendDirection::kDown: return "down";
  }
  return "unknown";
}

double WorldAngle_rad(BendDirection d) {
  switch (d) {
    case BendDirection::kLeft: return 0.0;
    case BendDirection::kDown: return kPi / 2;
    case BendDirection::kRight: return kPi;
    case BendDirection::kUp: return -kPi / 2;
  }
  return 0.0;
}

std::string_view ToString(JunctionState s) {
  switch (s) {
    case JunctionState::kStraight: return "straight";
    case JunctionState::kBendInitialising: return "bend_initialising";
    case JunctionState::kPassing: return "passing";
  }
  return "unknown";
}

std::string_view ToString(NavigatorStatus s) {
  switch (s) {
    case NavigatorStatus::kOk: return "ok";
    case NavigatorStatus::kLimited: return "limited";
    case NavigatorStatus::kBadTimeStep: return "bad_time_step";
    case NavigatorStatus::kWrongSize: return "wrong_size";
    case NavigatorStatus::kNonFiniteInput: return "non_finite_input";
    case NavigatorStatus::kNonFiniteCommand: return "non_finite_command";
  }
  return "unknown";
}

std::string_view ToString(TurnRequestStatus s) {
  switch (s) {
    case TurnRequestStatus::kAccepted: return "accepted";
    case TurnRequestStatus::kBusy: return "busy";
    case TurnRequestStatus::kNothingToCancel: return "nothing_to_cancel";
  }
  return "unknown";
}

double HeadRoll_rad(const Eigen::Matrix3d& world_from_head) {
  const Eigen::Vector3d forward = -world_from_head.col(2);  // the backbone runs to the tail along +z
  Eigen::Vector3d left = Eigen::Vector3d::UnitZ().cross(forward);
  const double n = left.norm();
  if (!(n > std::sin(kPi / 180))) return std::numeric_limits<double>::quiet_NaN();
  left /= n;
  const Eigen::Vector3d down = left.cross(forward);
  const Eigen::Vector3d lateral = world_from_head.col(0);
  return std::atan2(lateral.dot(down), lateral.dot(left));
}

std::array<ParameterControl, kPipeParameterCount> Table51Controls() {
  std::array<ParameterControl, kPipeParameterCount> c{};
  c[common::kGamma_cycles] = {ParameterMode::kManual, 0.0, 0.3};
  c[kA] = {ParameterMode::kCompliant, 1.5, 0.0};
  c[common::kNu] = {ParameterMode::kManual, 0.0, 0.0};
  c[kAk] = {ParameterMode::kCompliant, 2.0, 0.0};
  c[kPhi] = {ParameterMode::kAutomatic, 0.0, 0.0};
  c[kMu] = {ParameterMode::kCompliant, 0.05, 0.0};
  c[kSigma] = {ParameterMode::kManual, 0.0, 0.0};
  return c;
}

void Validate(const PipeNavigatorOptions& o) {
  Validate(o.gait);
  if (o.gait.joint_count < 2) Bad("gait.joint_count", o.gait.joint_count, "[2, 64] (l_n needs 2 joints)");
  for (std::size_t i = 0; i < kPipeParameterCount; ++i) {
    Validate(o.control[i], std::string("PipeNavigatorOptions::control[") + kNames[i] + "]");
  }
  for (std::size_t i = 0; i < kPipeParameterCount; ++i) {
    const double v = o.initial_command[i];
    if (!std::isfinite(v)) Bad(std::string("initial_command[") + kNames[i] + "]", v, "finite");
  }
  CheckRange("initial_command[A]", o.initial_command[kA], 0, 40, "[0, 40] rad/SL");
  CheckRange("initial_command[sigma]", o.initial_command[kSigma], 0.02, 1, "[0.02, 1] SL");
  CheckRange("initial_bend_location_SL", o.initial_bend_location_SL, -2, 3, "[-2, 3] SL");
  CheckRange("initial_bend_amplitude_rad_per_SL", o.initial_bend_amplitude_rad_per_SL, 0, 40, "[0, 40] rad/SL");
  CheckRange("initialise_time_s", o.initialise_time_s, 0, 60, "[0, 60] s");
  if (!std::isfinite(o.bend_off_sigmas) || o.bend_off_sigmas <= 0 || o.bend_off_sigmas > 100) {
    Bad("bend_off_sigmas", o.bend_off_sigmas, "(0, 100]");
  }
  const double park = o.parked_bend_location_SL;
  if (!std::isfinite(park) || park < -10 || park > 10 || (park > -0.5 && park < 1.5)) {
    Bad("parked_bend_location_SL", park, "[-10, -0.5] or [1.5, 10] SL (off the body)");
  }
  if (o.roll_sign != 1.0 && o.roll_sign != -1.0) Bad("roll_sign", o.roll_sign, "{-1, +1}");
  CheckRange("direction_offset_rad", o.direction_offset_rad, -2 * kPi, 2 * kPi, "[-2 pi, 2 pi] rad");
}

PipeNavigator::PipeNavigator(const PipeNavigatorOptions& options)
    : options_((Validate(options), options)),
      base_(GaitFunctionOptionsFor(options.gait, GaitModel::kPipeCrawl)),
      bend_(GaitFunctionOptionsFor(options.gait, GaitModel::kPipeCrawlBend)) {
  min_.fill(-std::numeric_limits<double>::infinity());
  max_.fill(std::numeric_limits<double>::infinity());
  for (const ParameterRange& r : Ranges(GaitKind::kPipeCrawlBend)) {
    const std::size_t i = r.name == "amplitude_rad_per_SL"        ? kA
                          : r.name == "bend_amplitude_rad_per_SL" ? kAk
                          : r.name == "bend_width_SL"             ? kSigma
                                                                  : kPipeParameterCount;
    if (i == kPipeParameterCount) continue;
    min_[i] = r.min;
    max_[i] = r.max;
  }
  t_.command = options_.initial_command;
  t_.command[kAk] = 0.0;
  t_.command[kMu] = options_.parked_bend_location_SL;
  t_.joints.kind = GaitKind::kPipeCrawlBend;
}

TurnRequestStatus PipeNavigator::RequestTurn(BendDirection direction) {
  if (direction != BendDirection::kLeft && direction != BendDirection::kRight && direction != BendDirection::kUp &&
      direction != BendDirection::kDown) {
    throw std::invalid_argument("PipeNavigator::RequestTurn: direction = " +
                                std::to_string(static_cast<int>(direction)) +
                                " is not left (0), right (1), up (2) or down (3)");
  }
  if (t_.turn_pending || t_.state != JunctionState::kStraight) return TurnRequestStatus::kBusy;
  t_.requested_direction = direction;
  t_.turn_pending = true;
  return TurnRequestStatus::kAccepted;
}

TurnRequestStatus PipeNavigator::CancelTurn() {
  if (t_.state == JunctionState::kStraight) {
    if (!t_.turn_pending) return TurnRequestStatus::kNothingToCancel;
    t_.turn_pending = false;
    ++t_.turns_cancelled;
    return TurnRequestStatus::kAccepted;
  }
  cancel_pending_ = true;
  return TurnRequestStatus::kAccepted;
}

void PipeNavigator::SetManualRate(int parameter, double rate_per_s) {
  if (parameter < 0 || parameter >= static_cast<int>(kPipeParameterCount)) {
    throw std::invalid_argument("PipeNavigator::SetManualRate: parameter = " + std::to_string(parameter) +
                                " is outside [0, 6] (common::PipeParameter)");
  }
  if (!std::isfinite(rate_per_s)) {
    throw std::invalid_argument(std::string("PipeNavigator::SetManualRate: ") + kNames[parameter] +
                                " rate = " + std::to_string(rate_per_s) + " is not finite");
  }
  options_.control[static_cast<std::size_t>(parameter)].manual_rate_per_s = rate_per_s;
}

void PipeNavigator::SeedBend(std::span<double> params, std::span<double> rates_per_s) const {
  if (params.size() != kPipeParameterCount || rates_per_s.size() != kPipeParameterCount) {
    throw std::invalid_argument("PipeNavigator::SeedBend: params has " + std::to_string(params.size()) +
                                " and rates_per_s " + std::to_string(rates_per_s.size()) +
                                " entries; both need 7 (common::PipeParameter)");
  }
  for (std::size_t i : {kAk, kPhi, kMu, kSigma}) {
    params[i] = t_.command[i];
    rates_per_s[i] = t_.command_rate_per_s[i];
  }
}

void PipeNavigator::Enter(JunctionState next) {
  t_.state = next;
  t_.time_in_state_s = 0;
  ++t_.transition_count;
}

NavigatorStatus PipeNavigator::Hold(NavigatorStatus status, std::span<double> out) noexcept {
  std::copy_n(last_joint_rad_.begin(), out.size(), out.begin());
  t_.status = status;
  t_.reseed_bend_estimate = false;
  return status;
}

NavigatorStatus PipeNavigator::Update(std::span<const double> estimate, double head_roll_rad, double dt_s,
                                      std::span<double> out) noexcept {
  const auto m = static_cast<std::size_t>(joint_count());
  if (out.size() != m || estimate.size() != kPipeParameterCount) {
    t_.status = NavigatorStatus::kWrongSize;
    t_.reseed_bend_estimate = false;
    return t_.status;
  }
  if (!std::isfinite(dt_s) || dt_s <= 0 || dt_s > options_.gait.max_time_step_s) {
    return Hold(NavigatorStatus::kBadTimeStep, out);
  }
  for (std::size_t i = 0; i < kPipeParameterCount; ++i) {
    const ParameterMode mode = options_.control[i].mode;
    if (mode == ParameterMode::kCompliant && !std::isfinite(estimate[i])) {
      return Hold(NavigatorStatus::kNonFiniteInput, out);
    }
    if (mode == ParameterMode::kAutomatic && !std::isfinite(head_roll_rad)) {
      return Hold(NavigatorStatus::kNonFiniteInput, out);
    }
  }
  // mu decides the bend-off transition whatever its mode.
  if (t_.state == JunctionState::kPassing && !std::isfinite(estimate[kMu])) {
    return Hold(NavigatorStatus::kNonFiniteInput, out);
  }

  // The junction procedure's transitions, decided before the commands (committed after them).
  JunctionState next = t_.state;
  bool cancelled = false, completed = false, reseed = false;
  if (cancel_pending_ && next != JunctionState::kStraight) {
    next = JunctionState::kStraight;
    cancelled = true;
  } else if (t_.turn_pending && next == JunctionState::kStraight) {
    next = JunctionState::kBendInitialising;
    reseed = true;
  } else if (next == JunctionState::kBendInitialising && t_.time_in_state_s >= options_.initialise_time_s - 1e-12) {
    next = JunctionState::kPassing;
  } else if (next == JunctionState::kPassing &&
             estimate[kMu] > 1.0 + options_.bend_off_sigmas * t_.command[kSigma]) {
    next = JunctionState::kStraight;
    completed = true;
  }
  // Parameters that jump this tick have no rate (a finite difference would be a 1/dt spike in
  // the EKF's mixing): every law's first tick, and the bend's entries when it is switched on or off.
  unsigned jumped = !started_ ? 0x7fu : 0u;
  const bool switched_on = next != JunctionState::kStraight && t_.state == JunctionState::kStraight;
  const bool switched_off = next == JunctionState::kStraight && t_.state != JunctionState::kStraight;
  if (switched_on || switched_off) jumped |= kBendEntries;

  const double external_phi = Wrap(WorldAngle_rad(t_.requested_direction) + options_.roll_sign * head_roll_rad +
                                   options_.direction_offset_rad);
  const PipeVector& prev = t_.command;
  PipeVector cmd{};
  PipeVector rate{};
  uint8_t clamped = 0;
  for (std::size_t i = 0; i < kPipeParameterCount; ++i) {
    const ParameterControl& c = options_.control[i];
    cmd[i] = CommandParameter(c, prev[i], estimate[i], external_phi, dt_s);
  }
  if (next == JunctionState::kStraight) {
    cmd[kAk] = 0.0;
    cmd[kMu] = options_.parked_bend_location_SL;
  } else if (next == JunctionState::kBendInitialising) {
    cmd[kAk] = options_.initial_bend_amplitude_rad_per_SL;
    cmd[kMu] = options_.initial_bend_location_SL;
  }
  cmd[kPhi] = Wrap(cmd[kPhi]);
  for (std::size_t i = 0; i < kPipeParameterCount; ++i) {
    if (cmd[i] < min_[i] || cmd[i] > max_[i]) {
      cmd[i] = std::clamp(cmd[i], min_[i], max_[i]);
      clamped |= static_cast<uint8_t>(1u << i);
    }
    if (jumped & (1u << i)) {
      // The manual law's own rate where it made this command; 0 where the state machine did.
      const bool overridden = (i == kAk || i == kMu) && next != JunctionState::kPassing;
      const ParameterControl& c = options_.control[i];
      rate[i] = c.mode == ParameterMode::kManual && !overridden ? c.manual_rate_per_s : 0.0;
    } else {
      // phi is differenced unwrapped (P3): its wrapped step is the true one.
      const double d = cmd[i] - prev[i];
      rate[i] = (i == kPhi ? Wrap(d) : d) / dt_s;
    }
  }

  std::array<double, kMaxJoints> desired{};
  const std::span<double> q = std::span<double>(desired).first(m);
  const bool bending = next != JunctionState::kStraight;
  if (bending) {
    bend_.Evaluate(cmd, q);
  } else {
    base_.Evaluate(std::span<const double>(cmd).first(3), q);  // eq. 5.1 exactly
  }
  for (double v : q) {
    if (!std::isfinite(v)) return Hold(NavigatorStatus::kNonFiniteCommand, out);
  }

  // Commit.
  if (next != t_.state) Enter(next);
  if (switched_on) t_.turn_pending = false;
  if (cancelled) ++t_.turns_cancelled;
  if (completed) ++t_.turns_completed;
  cancel_pending_ = false;
  started_ = true;
  t_.reseed_bend_estimate = reseed;
  t_.bending_mode_on = bending;
  t_.head_roll_rad = head_roll_rad;
  t_.world_angle_rad = WorldAngle_rad(t_.requested_direction);
  std::copy(estimate.begin(), estimate.end(), t_.estimate.begin());
  t_.command = cmd;
  t_.command_rate_per_s = rate;
  t_.clamped_parameters = clamped;
  ApplyJointLimits(LimitsOf(options_.gait), dt_s, q, std::span<double>(last_joint_rad_).first(m), out, &t_.joints);
  t_.joints.status = t_.joints.limited() ? GaitStatus::kLimited : GaitStatus::kOk;
  t_.status = t_.joints.status == GaitStatus::kLimited || clamped != 0 ? NavigatorStatus::kLimited
                                                                        : NavigatorStatus::kOk;
  t_.time_in_state_s += dt_s;
  t_.time_s += dt_s;
  ++t_.ticks;
  return t_.status;
}

}  // namespace snake::gaits
