#include "snake/estimators/spring_stiffness.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "snake/common/assert.h"

namespace snake::estimators {
namespace {

bool Finite(const SpringSample& s) {
  return std::isfinite(s.time_s) && std::isfinite(s.deflection_rad) && std::isfinite(s.motor_angle_rad) &&
         std::isfinite(s.motor_current_A);
}

}  // namespace

std::string_view ToString(SpringStatus s) {
  switch (s) {
    case SpringStatus::kOk: return "ok";
    case SpringStatus::kHeldNotExcited: return "held: not excited (deflection too small)";
    case SpringStatus::kHeldDynamic: return "held: motion too dynamic";
    case SpringStatus::kHeldMotorStill: return "held: motor still";
    case SpringStatus::kHeldSettling: return "held: filters settling";
    case SpringStatus::kInitialized: return "initialized";
    case SpringStatus::kRestarted: return "restarted after a gap";
    case SpringStatus::kRejectedNaN: return "rejected: NaN or infinite input";
    case SpringStatus::kRejectedDt: return "rejected: time went backwards";
    case SpringStatus::kRejectedDuplicateTimestamp: return "rejected: duplicated timestamp";
    case SpringStatus::kRejectedModule: return "rejected: no such module";
    case SpringStatus::kRejectedSpanSize: return "rejected: not one sample per module";
  }
  return "unknown";
}

// Exact discretisation of the three stages with u held over the step: relative to the rest
// point u, d1 = x1 - u decays as e^{-wt}, and each later stage adds the earlier ones' terms:
//   d1' = e d1,  d2' = e (d2 + wh d1),  d3' = e (d3 + wh d2 + (wh)^2/2 d1),  e = e^{-wh},
// stable for any step, so irregular host sample times need no care.
void SpringStiffnessEstimator::Filter::Step(double u, double decay, double wh) {
  const double d1 = x1 - u, d2 = x2 - u, d3 = x3 - u;
  x1 = u + decay * d1;
  x2 = u + decay * (d2 + wh * d1);
  x3 = u + decay * (d3 + wh * d2 + 0.5 * wh * wh * d1);
}

SpringStiffnessEstimator::SpringStiffnessEstimator(const SpringStiffnessOptions& options)
    : options_(options) {
  const SpringStiffnessOptions& o = options_;
  ThrowUnless(o.num_modules > 0, "spring estimator: num_modules must be positive, got " +
                                     std::to_string(o.num_modules));
  ThrowUnless(o.min_stiffness_Nm_per_rad > 0 && o.min_stiffness_Nm_per_rad < o.max_stiffness_Nm_per_rad,
              "spring estimator: need 0 < min_stiffness < max_stiffness");
  ThrowUnless(o.initial_stiffness_Nm_per_rad >= o.min_stiffness_Nm_per_rad &&
                  o.initial_stiffness_Nm_per_rad <= o.max_stiffness_Nm_per_rad,
              "spring estimator: initial stiffness outside [min, max]");
  ThrowUnless(o.initial_stiffness_sigma_Nm_per_rad > 0 && o.torque_sigma_Nm > 0 &&
                  o.stiffness_drift_Nm_per_rad_sqrt_s >= 0 && o.max_sigma_factor >= 1,
              "spring estimator: sigmas must be positive (drift >= 0, max_sigma_factor >= 1)");
  ThrowUnless(o.motor_torque_per_amp_Nm_per_A > 0 && o.reflected_inertia_kgm2 >= 0 &&
                  o.motor_damping_Nms_per_rad >= 0 && o.spring_damping_Nms_per_rad >= 0,
              "spring estimator: actuator constants must not be negative (torque per amp > 0)");
  ThrowUnless(o.filter_cutoff_hz > 0 && o.min_deflection_rad >= 0 && o.max_dynamic_fraction > 0 &&
                  o.min_motor_rate_rad_s >= 0 && o.settle_time_s >= 0 && o.max_gap_s > 0,
              "spring estimator: filter and excitation settings out of range");
  w_rad_s_ = 2 * std::numbers::pi * o.filter_cutoff_hz;
  const double max_sigma = o.max_sigma_factor * o.initial_stiffness_sigma_Nm_per_rad;
  max_var_ = max_sigma * max_sigma;
  modules_.resize(static_cast<std::size_t>(o.num_modules));
  for (ModuleState& m : modules_) {
    m.k = o.initial_stiffness_Nm_per_rad;
    m.var = o.initial_stiffness_sigma_Nm_per_rad * o.initial_stiffness_sigma_Nm_per_rad;
    m.offset_rad = o.deflection_offset_rad;
    m.out.stiffness_Nm_per_rad = m.k;
    m.out.stiffness_sigma_Nm_per_rad = o.initial_stiffness_sigma_Nm_per_rad;
  }
}

SpringStatus SpringStiffnessEstimator::Count(ModuleState* m, SpringStatus s) {
  const auto i = static_cast<std::size_t>(s);
  ++counts_[i];
  ++m->counts[i];
  m->last = s;
  m->out.excited = s == SpringStatus::kOk;
  return s;
}

void SpringStiffnessEstimator::Reset(std::size_t module) {
  if (module < modules_.size()) modules_[module].started = false;
}

void SpringStiffnessEstimator::Reset(std::size_t module, double stiffness_Nm_per_rad, double sigma_Nm_per_rad) {
  if (module >= modules_.size()) return;
  ModuleState& m = modules_[module];
  m.started = false;
  m.k = std::clamp(stiffness_Nm_per_rad, options_.min_stiffness_Nm_per_rad, options_.max_stiffness_Nm_per_rad);
  m.var = std::min(sigma_Nm_per_rad * sigma_Nm_per_rad, max_var_);
  m.out.stiffness_Nm_per_rad = m.k;
  m.out.stiffness_sigma_Nm_per_rad = std::sqrt(m.var);
}

void SpringStiffnessEstimator::set_deflection_offset(std::size_t module, double offset_rad) {
  if (module < modules_.size()) modules_[module].offset_rad = offset_rad;
}

void SpringStiffnessEstimator::Start(ModuleState* m, const SpringSample& s) {
  m->torque.Start(options_.motor_torque_per_amp_Nm_per_A * s.motor_current_A);
  m->deflection.Start(s.deflection_rad - m->offset_rad);
  m->motor.Start(s.motor_angle_rad);
  m->last_time_s = s.time_s;
  m->settle_until_s = s.time_s + options_.settle_time_s;
  m->started = true;
}

SpringStatus SpringStiffnessEstimator::Update(std::size_t module, const SpringSample& s) {
  if (module >= modules_.size()) {
    ++counts_[static_cast<std::size_t>(SpringStatus::kRejectedModule)];
    return SpringStatus::kRejectedModule;
  }
  ModuleState& m = modules_[module];
  if (!Finite(s)) return Count(&m, SpringStatus::kRejectedNaN);
  const double deflection = s.deflection_rad - m.offset_rad;
  if (!m.started) {
    Start(&m, s);
    m.out.torque_Nm = m.k * deflection;
    return Count(&m, SpringStatus::kInitialized);
  }
  const double dt = s.time_s - m.last_time_s;
  if (dt == 0) return Count(&m, SpringStatus::kRejectedDuplicateTimestamp);
  if (dt < 0) return Count(&m, SpringStatus::kRejectedDt);
  m.out.torque_Nm = m.k * deflection;
  if (dt > options_.max_gap_s) {
    Start(&m, s);
    return Count(&m, SpringStatus::kRestarted);
  }
  m.last_time_s = s.time_s;

  const SpringStiffnessOptions& o = options_;
  const double w = w_rad_s_;
  const double decay = std::exp(-w * dt);
  const double tau_motor = o.motor_torque_per_amp_Nm_per_A * s.motor_current_A;
  m.torque.Step(tau_motor, decay, w * dt);
  m.deflection.Step(deflection, decay, w * dt);
  m.motor.Step(s.motor_angle_rad, decay, w * dt);

  // The random walk of k_s runs whether or not this sample informs it, capped (no wind-up).
  m.var = std::min(m.var + o.stiffness_drift_Nm_per_rad_sqrt_s * o.stiffness_drift_Nm_per_rad_sqrt_s * dt,
                   max_var_);
  m.out.stiffness_sigma_Nm_per_rad = std::sqrt(m.var);
  if (s.time_s < m.settle_until_s) return Count(&m, SpringStatus::kHeldSettling);

  const double phi = m.deflection.Value();  // G[delta - delta_0]
  const double motor_torque = m.torque.Value();
  const double dynamic = o.motor_damping_Nms_per_rad * m.motor.Rate(w) +
                         o.reflected_inertia_kgm2 * m.motor.Accel(w) +
                         o.spring_damping_Nms_per_rad * m.deflection.Rate(w);
  const double y = motor_torque - dynamic;  // G[k_s (delta - delta_0)] from the motor side
  if (std::abs(phi) < o.min_deflection_rad) return Count(&m, SpringStatus::kHeldNotExcited);
  if (std::abs(dynamic) > o.max_dynamic_fraction * std::abs(motor_torque)) {
    return Count(&m, SpringStatus::kHeldDynamic);
  }
  if (std::abs(m.motor.Rate(w)) < o.min_motor_rate_rad_s) return Count(&m, SpringStatus::kHeldMotorStill);

  // Scalar Kalman update. The filtered equation error is correlated over about 3/w, so its
  // variance per sample is scaled by (3/w)/dt: the information gathered per second, and with it
  // the tracking speed, does not depend on the host's sample rate.
  const double r = o.torque_sigma_Nm * o.torque_sigma_Nm * std::max(1.0, 3.0 / (w * dt));
  const double innovation_var = phi * phi * m.var + r;
  const double gain = m.var * phi / innovation_var;
  m.k = std::clamp(m.k + gain * (y - phi * m.k), o.min_stiffness_Nm_per_rad, o.max_stiffness_Nm_per_rad);
  m.var = std::max((1 - gain * phi) * m.var, 1e-12);
  m.out.stiffness_Nm_per_rad = m.k;
  m.out.stiffness_sigma_Nm_per_rad = std::sqrt(m.var);
  m.out.torque_Nm = m.k * deflection;
  ++m.out.updates;
  return Count(&m, SpringStatus::kOk);
}

std::size_t SpringStiffnessEstimator::Update(std::span<const SpringSample> samples) {
  if (samples.size() != modules_.size()) {
    ++counts_[static_cast<std::size_t>(SpringStatus::kRejectedSpanSize)];
    return 0;
  }
  std::size_t accepted = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (Accepted(Update(i, samples[i]))) ++accepted;
  }
  return accepted;
}

}  // namespace snake::estimators
