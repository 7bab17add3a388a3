#include "snake/gaits/gait_generator.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "parameter_table.h"

namespace snake::gaits {
namespace {

using common::GaitFunction;
using common::GaitFunctionOptions;
using common::GaitModel;
using internal::Table;

constexpr double kPi = std::numbers::pi;

[[noreturn]] void BadOption(const char* name, double value, const char* valid) {
  char buf[200];
  std::snprintf(buf, sizeof buf, "GaitGeneratorOptions::%s = %.9g is outside the valid range %s", name, value, valid);
  throw std::invalid_argument(buf);
}

}  // namespace

GaitFunctionOptions GaitFunctionOptionsFor(const GaitGeneratorOptions& o, GaitModel model) {
  GaitFunctionOptions f;
  f.model = model;
  f.joint_count = o.joint_count;
  f.head_joint_lateral = o.head_joint_lateral;
  f.helix_phase_in_cycles = true;  // reading 2 of spec 6: xi = 2 pi (gamma + nu n)
  f.discretization = o.discretization;
  f.joint_length_SL = o.joint_length_SL;
  f.gaussian = o.gaussian;
  return f;
}

void Validate(const GaitGeneratorOptions& o) {
  if (o.joint_count < 2 || o.joint_count > kMaxJoints) {
    BadOption("joint_count", o.joint_count, "[2, 64]");
  }
  if (!std::isfinite(o.joint_length_SL)) BadOption("joint_length_SL", o.joint_length_SL, "finite (<= 0: 1/N)");
  if (!std::isfinite(o.blend_time_s) || o.blend_time_s < 0 || o.blend_time_s > 60) {
    BadOption("blend_time_s", o.blend_time_s, "[0, 60] s");
  }
  if (!std::isfinite(o.parameter_time_constant_s) || o.parameter_time_constant_s < 0 ||
      o.parameter_time_constant_s > 60) {
    BadOption("parameter_time_constant_s", o.parameter_time_constant_s, "[0, 60] s");
  }
  Validate(JointLimits{o.min_joint_angle_rad, o.max_joint_angle_rad, o.max_joint_velocity_rad_s},
           "GaitGeneratorOptions::");
  if (!std::isfinite(o.max_time_step_s) || o.max_time_step_s <= 0 || o.max_time_step_s > 10) {
    BadOption("max_time_step_s", o.max_time_step_s, "(0, 10] s");
  }
}

namespace {

GaitFunction MakeFunction(const GaitGeneratorOptions& o, GaitModel model) {
  return GaitFunction(GaitFunctionOptionsFor(o, model));
}

// The phase rates of a gait: the lateral (or only) wave's, and kSerpenoid's dorsal one.
template <class P>
double PhaseRate(const P& p) {
  if constexpr (std::is_same_v<P, SerpenoidParameters>) {
    return p.lateral_temporal_frequency_rad_s;
  } else if constexpr (requires { p.temporal_frequency_rad_s; }) {
    return p.temporal_frequency_rad_s;
  } else {
    return p.temporal_frequency_cycles_s;
  }
}

template <class P>
void LowPass(P& current, const P& target, double k) {
  for (const auto& f : Table<P>::kFields) current.*f.member += k * (target.*f.member - current.*f.member);
}

bool BendOn(const GaitParameters& p) {
  const auto* b = std::get_if<PipeCrawlBendParameters>(&p);
  return b != nullptr && b->bending_mode_on;
}

// 3x^2 - 2x^3: zero slope at both ends, so the blend starts and ends without a velocity step.
double Smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

}  // namespace

std::string_view ToString(GaitStatus status) {
  switch (status) {
    case GaitStatus::kOk: return "ok";
    case GaitStatus::kLimited: return "limited";
    case GaitStatus::kBadTimeStep: return "bad_time_step";
    case GaitStatus::kWrongSize: return "wrong_size";
    case GaitStatus::kNonFinite: return "non_finite";
  }
  return "unknown";
}

bool GaitGenerator::SetJointLimits(const JointLimits& l) noexcept {
  if (!(l.min_joint_angle_rad < l.max_joint_angle_rad) || !(l.max_joint_velocity_rad_s > 0)) return false;  // NaN too
  options_.min_joint_angle_rad = l.min_joint_angle_rad;
  options_.max_joint_angle_rad = l.max_joint_angle_rad;
  options_.max_joint_velocity_rad_s = l.max_joint_velocity_rad_s;
  return true;
}

GaitGenerator::GaitGenerator(const GaitGeneratorOptions& options, const GaitParameters& initial)
    : options_((Validate(options), options)),
      serpenoid_(MakeFunction(options, GaitModel::kSerpenoid)),
      helix_(MakeFunction(options, GaitModel::kHelix)),
      pipe_(MakeFunction(options, GaitModel::kPipeCrawl)),
      pipe_bend_(MakeFunction(options, GaitModel::kPipeCrawlBend)) {
  Validate(initial);
  state_.target = initial;
  state_.current = initial;
  state_.blend_pending = true;  // from the straight chain (last_command_rad is all 0)
}

void GaitGenerator::SetGait(const GaitParameters& parameters) {
  Validate(parameters);
  if (parameters.index() != state_.target.index()) {
    state_.target = parameters;
    state_.current = parameters;
    state_.phase = 0.0;
    state_.dorsal_phase_rad = 0.0;
    state_.blend_pending = true;
    return;
  }
  if (BendOn(parameters) != BendOn(state_.target)) {
    // The taper (5.5) appears or vanishes at once: a change of shape family, so it blends like a
    // gait switch, with the bend at its target straight away. The phase carries on.
    state_.current = parameters;
    state_.blend_pending = true;
  }
  state_.target = parameters;
}

void GaitGenerator::Reset(std::span<const double> joint_angles_rad) {
  const auto m = static_cast<std::size_t>(options_.joint_count);
  if (joint_angles_rad.size() != m) {
    throw std::invalid_argument("GaitGenerator::Reset: joint_angles_rad has " +
                                std::to_string(joint_angles_rad.size()) + " entries, joint_count is " +
                                std::to_string(m));
  }
  for (std::size_t i = 0; i < m; ++i) {
    if (!std::isfinite(joint_angles_rad[i])) {
      throw std::invalid_argument("GaitGenerator::Reset: joint_angles_rad[" + std::to_string(i) + "] is not finite");
    }
  }
  for (std::size_t i = 0; i < m; ++i) {
    state_.last_command_rad[i] =
        std::clamp(joint_angles_rad[i], options_.min_joint_angle_rad, options_.max_joint_angle_rad);
  }
  state_.blend_pending = true;
}

void GaitGenerator::EvaluateGait(std::span<double> angles) const noexcept {
  const double phase = state_.phase;
  std::visit(
      [&](const auto& p) {
        using P = std::decay_t<decltype(p)>;
        if constexpr (std::is_same_v<P, SerpenoidParameters>) {
          // Phase form of eq. 2.1: delta absorbs the difference of the two integrated phases.
          const double a[8] = {phase,
                               p.lateral_offset_rad,
                               p.lateral_amplitude_rad,
                               p.lateral_spatial_frequency_rad_per_module,
                               p.dorsal_offset_rad,
                               p.dorsal_amplitude_rad,
                               p.dorsal_spatial_frequency_rad_per_module,
                               p.phase_shift_rad + state_.dorsal_phase_rad - phase};
          serpenoid_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, SlitheringParameters>) {
          const double a[8] = {phase, p.steering_offset_rad, p.amplitude_rad, p.spatial_frequency_rad_per_module,
                               0.0,   0.0,                   p.spatial_frequency_rad_per_module, 0.0};
          serpenoid_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, SidewindingParameters>) {
          // A.3.1: sidewinding is the serpenoid with delta = pi/4.
          const double a[8] = {phase,
                               0.0,
                               p.lateral_amplitude_rad,
                               p.spatial_frequency_rad_per_module,
                               0.0,
                               p.dorsal_amplitude_rad,
                               p.spatial_frequency_rad_per_module,
                               kPi / 4};
          serpenoid_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, RollingParameters>) {
          // A.3.2: nu = 0, delta = pi/2.
          const double a[8] = {phase, 0.0, p.amplitude_rad, 0.0, 0.0, p.amplitude_rad, 0.0, kPi / 2};
          serpenoid_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, TurnInPlaceParameters>) {
          const double a[8] = {phase,
                               0.0,
                               p.lateral_amplitude_rad,
                               p.lateral_spatial_frequency_rad_per_module,
                               0.0,
                               p.dorsal_amplitude_rad,
                               p.dorsal_to_lateral_spatial_ratio * p.lateral_spatial_frequency_rad_per_module,
                               kPi / 2};
          serpenoid_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, RollingHelixParameters> || std::is_same_v<P, PoleClimbingParameters>) {
          const double a[3] = {phase, p.amplitude_rad, p.spatial_frequency_cycles_per_module};
          helix_.Evaluate(a, angles);
        } else if constexpr (std::is_same_v<P, PipeCrawlParameters>) {
          const double a[3] = {phase, p.amplitude_rad_per_SL, p.spatial_frequency_cycles_per_SL};
          pipe_.Evaluate(a, angles);
        } else {
          static_assert(std::is_same_v<P, PipeCrawlBendParameters>);
          if (!p.bending_mode_on) {
            // Bend off: eq. 5.1 exactly, without the taper that would act even at A_kappa = 0.
            const double a[3] = {phase, p.amplitude_rad_per_SL, p.spatial_frequency_cycles_per_SL};
            pipe_.Evaluate(a, angles);
          } else {
            const double a[7] = {phase,
                                 p.amplitude_rad_per_SL,
                                 p.spatial_frequency_cycles_per_SL,
                                 p.bend_amplitude_rad_per_SL,
                                 p.bend_direction_rad,
                                 p.bend_location_SL,
                                 p.bend_width_SL};
            pipe_bend_.Evaluate(a, angles);
          }
        }
      },
      state_.current);
}

GaitResult GaitGenerator::Evaluate(double dt_s, std::span<double> out) noexcept {
  GaitResult r;
  r.kind = KindOf(state_.target);
  const auto m = static_cast<std::size_t>(options_.joint_count);
  if (out.size() != m) {
    r.status = GaitStatus::kWrongSize;
    return r;
  }
  const auto hold = [&](GaitStatus status) {
    std::copy_n(state_.last_command_rad.begin(), m, out.begin());
    r.status = status;
    r.blending = state_.blend_pending || state_.blend_fraction < 1.0;
    r.blend_fraction = state_.blend_fraction;
    return r;
  };
  if (!std::isfinite(dt_s) || dt_s < 0 || dt_s > options_.max_time_step_s) return hold(GaitStatus::kBadTimeStep);

  // Parameters first, then the phase with the filtered frequency, then the shape.
  const double tau = options_.parameter_time_constant_s;
  const double k = tau > 0 ? -std::expm1(-dt_s / tau) : 1.0;
  std::visit(
      [&](auto& current) {
        using P = std::decay_t<decltype(current)>;
        // target and current always hold the same alternative (SetGait sets both on a switch).
        if (const P* target = std::get_if<P>(&state_.target)) LowPass(current, *target, k);
        state_.phase += PhaseRate(current) * dt_s;
        if constexpr (std::is_same_v<P, SerpenoidParameters>) {
          state_.dorsal_phase_rad += current.dorsal_temporal_frequency_rad_s * dt_s;
        }
      },
      state_.current);
  state_.time_s += dt_s;

  std::array<double, kMaxJoints> desired{};
  EvaluateGait(std::span<double>(desired).first(m));
  for (std::size_t i = 0; i < m; ++i) {
    if (!std::isfinite(desired[i])) return hold(GaitStatus::kNonFinite);
  }

  if (state_.blend_pending) {
    for (std::size_t i = 0; i < m; ++i) state_.blend_offset_rad[i] = state_.last_command_rad[i] - desired[i];
    state_.blend_pending = false;
    state_.blend_elapsed_s = 0.0;
    state_.blend_fraction = 0.0;
  }
  if (state_.blend_fraction < 1.0) {
    state_.blend_elapsed_s += dt_s;
    state_.blend_fraction =
        options_.blend_time_s > 0 ? Smoothstep(state_.blend_elapsed_s / options_.blend_time_s) : 1.0;
    const double w = 1.0 - state_.blend_fraction;
    for (std::size_t i = 0; i < m; ++i) desired[i] += w * state_.blend_offset_rad[i];
  }
  r.blending = state_.blend_fraction < 1.0;
  r.blend_fraction = state_.blend_fraction;

  // Limits last: the joint range, then the step the velocity limit allows from the last command.
  ApplyJointLimits(limits(), dt_s, std::span<const double>(desired).first(m),
                   std::span<double>(state_.last_command_rad).first(m), out, &r);
  r.status = r.limited() ? GaitStatus::kLimited : GaitStatus::kOk;
  return r;
}

}  // namespace snake::gaits
