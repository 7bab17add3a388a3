#include "snake/gaits/compliant_controller.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>

namespace snake::gaits {
namespace {

using common::GaitModel;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kTwoPi = 2.0 * std::numbers::pi;

[[noreturn]] void Bad(const std::string& name, double value, const char* what) {
  char buf[240];
  std::snprintf(buf, sizeof buf, "CompliantControllerOptions::%s = %.9g %s", name.c_str(), value, what);
  throw std::invalid_argument(buf);
}

std::string Indexed(const char* name, std::size_t i) { return std::string(name) + "[" + std::to_string(i) + "]"; }

// One slew step: from toward to by at most max_step (+inf: at once). The last step lands on
// `to` exactly (not from + (to - from), which can miss it by an ulp and leave the slew unfinished).
double Toward(double from, double to, double max_step) {
  const double d = to - from;
  return std::abs(d) <= max_step ? to : from + std::copysign(max_step, d);
}

}  // namespace

common::GaitFunctionOptions HelixGaitOptions(int joint_count) {
  common::GaitFunctionOptions g;
  g.model = GaitModel::kHelix;
  g.joint_count = joint_count;
  g.helix_phase_in_cycles = true;  // reading 2 of gait spec 6: xi = 2 pi (gamma + nu n)
  return g;
}

std::array<double, kMaxGaitParameters> DefaultOperatorSlew(GaitModel model) {
  std::array<double, kMaxGaitParameters> s;
  s.fill(kInf);
  switch (model) {
    case GaitModel::kHelix:
      s[common::kGamma_cycles] = 0.1;
      s[common::kAmplitude] = 0.5;
      s[common::kNu] = 0.002;
      break;
    case GaitModel::kPipeCrawl:
    case GaitModel::kPipeCrawlBend:
      // theta = d_l (...): with d_l = 1/16, 5 rad/SL/s is 0.31 rad/s of joint motion.
      s[common::kGamma_cycles] = 0.1;
      s[common::kAmplitude] = 5.0;
      s[common::kNu] = 0.1;  // |d theta / d nu| <= 2 pi d_l A l: 2.2 rad per cycle/SL at A = 5.6
      if (model == GaitModel::kPipeCrawlBend) {
        s[common::kBendAmplitude_rad_per_SL] = 5.0;
        s[common::kBendDirection_rad] = 0.5;  // |d theta / d phi| <= d_l A_kappa: 0.5 rad/rad at 8
        s[common::kBendLocation_SL] = 0.2;
        s[common::kBendWidth_SL] = 0.05;
      }
      break;
    case GaitModel::kSerpenoid:
      s[common::kSerpGamma_rad] = 0.5;
      s[common::kSerpBetaLat_rad] = 0.5;
      s[common::kSerpALat_rad] = 0.5;
      s[common::kSerpNuLat_rad_per_module] = 0.05;  // |d theta / d nu| <= A n
      s[common::kSerpBetaDor_rad] = 0.5;
      s[common::kSerpADor_rad] = 0.5;
      s[common::kSerpNuDor_rad_per_module] = 0.05;
      s[common::kSerpDelta_rad] = 0.5;
      break;
  }
  return s;
}

namespace {

CompliantControllerOptions HelixProfile(int joint_count, double initial_amplitude_rad) {
  CompliantControllerOptions o;
  o.gait = HelixGaitOptions(joint_count);
  o.operator_slew_per_s = DefaultOperatorSlew(GaitModel::kHelix);
  o.initial_command = {};
  o.initial_command[common::kAmplitude] = initial_amplitude_rad;
  o.initial_command[common::kNu] = 0.015;  // thesis 3.1.1, 5-10 cm poles
  o.controls[common::kNu] = {ParameterMode::kManual, 0.0, 0.0};
  o.controls[common::kAmplitude] = {ParameterMode::kCompliant, 0.1, 0.0};  // thesis 3.2.1
  return o;
}

}  // namespace

CompliantControllerOptions CurvatureComplianceProfile(int joint_count, double omega_cycles_s,
                                                      double initial_amplitude_rad) {
  CompliantControllerOptions o = HelixProfile(joint_count, initial_amplitude_rad);
  o.controls[common::kGamma_cycles] = {ParameterMode::kManual, 0.0, omega_cycles_s};
  return o;
}

CompliantControllerOptions PositionComplianceProfile(int joint_count, double initial_amplitude_rad) {
  CompliantControllerOptions o = HelixProfile(joint_count, initial_amplitude_rad);
  o.controls[common::kGamma_cycles] = {ParameterMode::kCompliant, 0.05, 0.0};  // thesis 3.2.2
  return o;
}

CompliantController::CompliantController(const CompliantControllerOptions& options)
    : options_(options), gait_(options.gait), p_(gait_.parameter_count()) {
  for (std::size_t i = 0; i < P(); ++i) {
    Validate(options.controls[i], "CompliantControllerOptions::" + Indexed("controls", i));
    const double s = options.operator_slew_per_s[i];
    if (std::isnan(s) || s <= 0) Bad(Indexed("operator_slew_per_s", i), s, "is outside the valid range (0, inf]");
    if (!std::isfinite(options.initial_command[i])) Bad(Indexed("initial_command", i), options.initial_command[i], "is not finite");
  }
  Validate(options.limits, "CompliantControllerOptions::limits.");
  if (!std::isfinite(options.max_time_step_s) || options.max_time_step_s <= 0 || options.max_time_step_s > 10) {
    Bad("max_time_step_s", options.max_time_step_s, "is outside the valid range (0, 10] s");
  }
  if (gait_.model() == GaitModel::kPipeCrawlBend) is_angle_[common::kBendDirection_rad] = true;
  if (gait_.model() == GaitModel::kSerpenoid) is_angle_[common::kSerpDelta_rad] = true;

  state_.controls = options.controls;
  state_.command = options.initial_command;
  const auto m = static_cast<std::size_t>(joint_count());
  std::array<double, kMaxJoints> q{};
  gait_.Evaluate(command(), std::span<double>(q).first(m));
  for (std::size_t j = 0; j < m; ++j) {
    state_.last_joint_command_rad[j] =
        std::clamp(q[j], options.limits.min_joint_angle_rad, options.limits.max_joint_angle_rad);
  }
  StartControls();
}

void CompliantController::StartControls() {
  for (std::size_t i = 0; i < P(); ++i) {
    const ParameterControl& c = state_.controls[i];
    state_.effective_rho[i] = options_.slew_rho_at_start ? 0.0 : c.rho;
    state_.automatic_offset[i] = 0.0;
    state_.manual_pending[i] = 0.0;
    state_.capture[i] = c.mode == ParameterMode::kAutomatic;  // start from the command, not the value
    // Until the first tick, the rate the command will move at: a manual rate (gamma' = omega).
    state_.rate_per_s[i] = c.mode == ParameterMode::kManual ? c.manual_rate_per_s : 0.0;
  }
}

void CompliantController::CheckIndex(int parameter, const char* who) const {
  if (parameter < 0 || parameter >= p_) {
    throw std::invalid_argument(std::string("CompliantController::") + who + ": parameter " +
                                std::to_string(parameter) + " is outside [0, " + std::to_string(p_ - 1) + "]");
  }
}

void CompliantController::SetControl(int parameter, const ParameterControl& control) {
  CheckIndex(parameter, "SetControl");
  try {
    Validate(control, "CompliantController::SetControl control");  // allocates only to throw
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(e.what()) + " (parameter " + std::to_string(parameter) + ")");
  }
  const auto i = static_cast<std::size_t>(parameter);
  if (control.mode != state_.controls[i].mode) {
    // The new mode starts from the last command: compliant and automatic capture their offset
    // from it on the next tick (when the estimate / external value of that tick is known).
    state_.capture[i] = control.mode != ParameterMode::kManual;
    state_.manual_pending[i] = 0.0;
  }
  state_.controls[i] = control;
}

void CompliantController::SetManualValue(int parameter, double value) {
  CheckIndex(parameter, "SetManualValue");
  const auto i = static_cast<std::size_t>(parameter);
  if (state_.controls[i].mode != ParameterMode::kManual) {
    throw std::invalid_argument("CompliantController::SetManualValue: parameter " + std::to_string(parameter) +
                                " is " + std::string(ToString(state_.controls[i].mode)) + ", not manual");
  }
  if (!std::isfinite(value)) {
    throw std::invalid_argument("CompliantController::SetManualValue: value " + std::to_string(value) +
                                " for parameter " + std::to_string(parameter) + " is not finite");
  }
  state_.manual_pending[i] = value - state_.command[i];
}

void CompliantController::Reset(std::span<const double> command_in, std::span<const double> joint_angles_rad) {
  const auto m = static_cast<std::size_t>(joint_count());
  if (command_in.size() != P() || joint_angles_rad.size() != m) {
    throw std::invalid_argument("CompliantController::Reset: command has " + std::to_string(command_in.size()) +
                                " entries (parameter_count " + std::to_string(p_) + "), joint_angles_rad " +
                                std::to_string(joint_angles_rad.size()) + " (joint_count " + std::to_string(m) + ")");
  }
  for (double v : command_in) {
    if (!std::isfinite(v)) throw std::invalid_argument("CompliantController::Reset: a command entry is not finite");
  }
  for (double v : joint_angles_rad) {
    if (!std::isfinite(v)) throw std::invalid_argument("CompliantController::Reset: a joint angle is not finite");
  }
  std::copy(command_in.begin(), command_in.end(), state_.command.begin());
  for (std::size_t j = 0; j < m; ++j) {
    state_.last_joint_command_rad[j] = std::clamp(joint_angles_rad[j], options_.limits.min_joint_angle_rad,
                                                  options_.limits.max_joint_angle_rad);
  }
  StartControls();
}

CompliantResult CompliantController::Update(const CompliantInput& in, std::span<double> out) noexcept {
  CompliantResult r;
  const auto m = static_cast<std::size_t>(joint_count());
  if (out.size() != m) {
    r.status = GaitStatus::kWrongSize;
    return r;
  }
  const auto slewing = [&] {
    for (std::size_t i = 0; i < P(); ++i) {
      const ParameterControl& c = state_.controls[i];
      if (state_.capture[i] || state_.manual_pending[i] != 0.0 ||
          (c.mode == ParameterMode::kCompliant && state_.effective_rho[i] != c.rho) ||
          (c.mode == ParameterMode::kAutomatic && state_.automatic_offset[i] != 0.0)) {
        return true;
      }
    }
    return false;
  };
  const auto hold = [&](GaitStatus status) {
    std::copy_n(state_.last_joint_command_rad.begin(), m, out.begin());
    r.status = status;
    r.slewing = slewing();
    return r;
  };
  const double dt = in.dt_s;
  if (!std::isfinite(dt) || dt <= 0 || dt > options_.max_time_step_s) return hold(GaitStatus::kBadTimeStep);
  if (in.estimate.size() != P() || (!in.external.empty() && in.external.size() != P())) {
    return hold(GaitStatus::kWrongSize);
  }
  for (std::size_t i = 0; i < P(); ++i) {
    const ParameterMode mode = state_.controls[i].mode;
    if (mode == ParameterMode::kAutomatic && in.external.empty()) return hold(GaitStatus::kWrongSize);
    const bool finite = mode == ParameterMode::kCompliant   ? std::isfinite(in.estimate[i])
                        : mode == ParameterMode::kAutomatic ? std::isfinite(in.external[i])
                                                            : true;
    if (!finite) return hold(GaitStatus::kNonFinite);
  }

  // The new parameters, committed only once the gait gives finite angles.
  CompliantControllerState next = state_;
  for (std::size_t i = 0; i < P(); ++i) {
    const ParameterControl& c = state_.controls[i];
    const double prev = state_.command[i];
    const double max_step = options_.operator_slew_per_s[i] * dt;  // +inf: no smoothing
    const auto offset = [&](double from) { return IsAngle(static_cast<int>(i)) ? std::remainder(prev - from, kTwoPi) : prev - from; };
    ParameterControl law = c;  // the one law (parameter_control.h), with the slewed offsets
    double external = 0.0;
    double manual_step = 0.0;
    switch (c.mode) {
      case ParameterMode::kCompliant:
        if (next.capture[i]) next.effective_rho[i] = offset(in.estimate[i]);
        next.effective_rho[i] = Toward(next.effective_rho[i], c.rho, max_step);
        law.rho = next.effective_rho[i];
        break;
      case ParameterMode::kAutomatic:
        if (next.capture[i]) next.automatic_offset[i] = offset(in.external[i]);
        next.automatic_offset[i] = Toward(next.automatic_offset[i], 0.0, max_step);
        external = in.external[i] + next.automatic_offset[i];
        break;
      case ParameterMode::kManual:
        manual_step = std::clamp(next.manual_pending[i], -max_step, max_step);
        next.manual_pending[i] -= manual_step;
        break;
    }
    next.capture[i] = false;
    next.command[i] = CommandParameter(law, prev, in.estimate[i], external, dt) + manual_step;
    const double change = IsAngle(static_cast<int>(i)) ? std::remainder(next.command[i] - prev, kTwoPi)
                                                       : next.command[i] - prev;
    next.rate_per_s[i] = change / dt;
  }

  std::array<double, kMaxJoints> desired{};
  gait_.Evaluate(std::span<const double>(next.command).first(P()), std::span<double>(desired).first(m));
  for (std::size_t j = 0; j < m; ++j) {
    if (!std::isfinite(desired[j])) return hold(GaitStatus::kNonFinite);
  }
  state_ = next;
  ++state_.ticks;
  ApplyJointLimits(options_.limits, dt, std::span<const double>(desired).first(m),
                   std::span<double>(state_.last_joint_command_rad).first(m), out, &r);
  r.status = r.limited() ? GaitStatus::kLimited : GaitStatus::kOk;
  r.slewing = slewing();
  return r;
}

}  // namespace snake::gaits
