#include "snake/estimators/thermal.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "snake/common/assert.h"

namespace snake::estimators {
namespace {

bool Finite(const ThermalSample& s) {
  return std::isfinite(s.time_s) && std::isfinite(s.current_A) && std::isfinite(s.sensor_C);
}

}  // namespace

std::string_view ToString(ThermalStatus s) {
  switch (s) {
    case ThermalStatus::kOk: return "ok";
    case ThermalStatus::kInitialized: return "initialized";
    case ThermalStatus::kRestarted: return "restarted after a gap";
    case ThermalStatus::kRejectedNaN: return "rejected: NaN or infinite input";
    case ThermalStatus::kRejectedDt: return "rejected: time went backwards";
    case ThermalStatus::kRejectedDuplicateTimestamp: return "rejected: duplicated timestamp";
    case ThermalStatus::kRejectedModule: return "rejected: no such module";
    case ThermalStatus::kRejectedSpanSize: return "rejected: not one sample per module";
  }
  return "unknown";
}

std::string_view ToString(ThermalLevel l) {
  switch (l) {
    case ThermalLevel::kUnknown: return "unknown";
    case ThermalLevel::kNormal: return "normal";
    case ThermalLevel::kWarning: return "warning";
    case ThermalLevel::kOverTemperature: return "over-temperature";
  }
  return "unknown";
}

ThermalEstimator::ThermalEstimator(const ThermalOptions& options) : options_(options) {
  const ThermalOptions& o = options_;
  ThrowUnless(o.num_modules > 0, "thermal estimator: num_modules must be positive, got " +
                                     std::to_string(o.num_modules));
  ThrowUnless(o.winding_resistance_20C_ohm > 0 && o.winding_to_housing_K_per_W > 0 &&
                  o.winding_capacitance_J_per_K > 0 && o.housing_to_sensor_K_per_W > 0 &&
                  o.housing_capacitance_J_per_K > 0,
              "thermal estimator: resistances and capacitances must be positive");
  ThrowUnless(o.copper_coefficient_per_K >= 0, "thermal estimator: copper_coefficient_per_K < 0");
  ThrowUnless(o.power_sigma_fraction >= 0 && o.power_error_correlation_s >= 0 &&
                  o.winding_process_sigma_K_per_sqrt_s >= 0 && o.housing_process_sigma_K_per_sqrt_s >= 0 &&
                  o.sensor_node_sigma_K_per_sqrt_s >= 0 && o.initial_winding_sigma_K >= 0 &&
                  o.initial_housing_sigma_K >= 0,
              "thermal estimator: noise sigmas must not be negative");
  // A zero sensor sigma with a zero sensor-node sigma would make the innovation variance 0.
  ThrowUnless(o.sensor_sigma_K > 0, "thermal estimator: sensor_sigma_K must be positive");
  ThrowUnless(o.warn_C < o.max_C && o.clear_C <= o.max_C,
              "thermal estimator: thresholds must satisfy warn_C < max_C and clear_C <= max_C");
  ThrowUnless(o.derate_sigma_margin >= 0, "thermal estimator: derate_sigma_margin < 0");
  ThrowUnless(o.max_substep_s > 0 && o.max_gap_s > 0, "thermal estimator: max_substep_s and max_gap_s must be positive");
  modules_.resize(static_cast<std::size_t>(o.num_modules));
}

bool ThermalEstimator::SetLevels(double warn_C, double max_C) noexcept {
  if (!(warn_C >= 0 && warn_C < max_C && std::isfinite(max_C))) return false;
  options_.warn_C = warn_C;
  options_.max_C = max_C;
  options_.clear_C = std::min(options_.clear_C, warn_C);
  return true;
}

double ThermalEstimator::Derating(double winding_C, double warn_C, double max_C) {
  if (winding_C <= warn_C) return 1.0;
  if (winding_C >= max_C) return 0.0;
  return (max_C - winding_C) / (max_C - warn_C);
}

ThermalStatus ThermalEstimator::Count(ModuleState* m, ThermalStatus s) {
  const auto i = static_cast<std::size_t>(s);
  ++counts_[i];
  ++m->counts[i];
  m->last = s;
  return s;
}

void ThermalEstimator::Reset(std::size_t module) {
  if (module >= modules_.size()) return;
  ModuleState& m = modules_[module];
  m.out = ThermalEstimate{};
}

void ThermalEstimator::Reset(std::size_t module, double time_s, double winding_C, double housing_C,
                             double sensor_C) {
  if (module >= modules_.size()) return;
  Initialize(&modules_[module], time_s, winding_C, housing_C, sensor_C, options_.initial_winding_sigma_K,
             options_.initial_housing_sigma_K);
}

void ThermalEstimator::Initialize(ModuleState* m, double time_s, double winding_C, double housing_C,
                                  double sensor_C, double sigma_w, double sigma_h) {
  m->x = {winding_C, housing_C, sensor_C};
  m->p = {};
  m->p[0] = sigma_w * sigma_w;
  m->p[4] = sigma_h * sigma_h;
  m->p[8] = options_.sensor_sigma_K * options_.sensor_sigma_K;
  m->last_time_s = time_s;
  m->out.initialized = true;
  m->out.power_W = 0;
  m->out.level = ThermalLevel::kUnknown;  // Publish() sets it from the new state
  Publish(m);
}

void ThermalEstimator::Predict(ModuleState* m, double current_A, double dt) {
  const ThermalOptions& o = options_;
  const double i2r = current_A * current_A * o.winding_resistance_20C_ohm;
  const double rwh = o.winding_to_housing_K_per_W, rhs = o.housing_to_sensor_K_per_W;
  const double cw = o.winding_capacitance_J_per_K, ch = o.housing_capacitance_J_per_K;
  const int n = std::max(1, static_cast<int>(std::ceil(dt / o.max_substep_s - 1e-9)));
  const double h = dt / n;
  auto& x = m->x;
  auto& p = m->p;
  for (int step = 0; step < n; ++step) {
    const double power = i2r * (1.0 + o.copper_coefficient_per_K * (x[0] - 20.0));
    const double q_wh = (x[0] - x[1]) / rwh;
    const double q_hs = (x[1] - x[2]) / rhs;
    // Jacobian of the Euler step (linear but for the copper term's dP/dT_w = I^2 R_w20 alpha).
    const double f00 = 1.0 + h * (i2r * o.copper_coefficient_per_K - 1.0 / rwh) / cw;
    const double f01 = h / (rwh * cw);
    const double f10 = h / (rwh * ch);
    const double f11 = 1.0 - h * (1.0 / rwh + 1.0 / rhs) / ch;
    const double f12 = h / (rhs * ch);
    x[0] += (power - q_wh) * h / cw;
    x[1] += (q_wh - q_hs) * h / ch;
    // P = F P F^T + Q with F = [f00 f01 0; f10 f11 f12; 0 0 1], written out (3x3).
    double a[9];  // F P
    for (int c = 0; c < 3; ++c) {
      a[0 + c] = f00 * p[static_cast<std::size_t>(c)] + f01 * p[static_cast<std::size_t>(3 + c)];
      a[3 + c] = f10 * p[static_cast<std::size_t>(c)] + f11 * p[static_cast<std::size_t>(3 + c)] +
                 f12 * p[static_cast<std::size_t>(6 + c)];
      a[6 + c] = p[static_cast<std::size_t>(6 + c)];
    }
    for (int r = 0; r < 3; ++r) {  // (F P) F^T
      const double* ar = a + 3 * r;
      p[static_cast<std::size_t>(3 * r + 0)] = ar[0] * f00 + ar[1] * f01;
      p[static_cast<std::size_t>(3 * r + 1)] = ar[0] * f10 + ar[1] * f11 + ar[2] * f12;
      p[static_cast<std::size_t>(3 * r + 2)] = ar[2];
    }
    const double heat_sigma = o.power_sigma_fraction * power / cw;  // K/s
    const double qw = o.winding_process_sigma_K_per_sqrt_s * o.winding_process_sigma_K_per_sqrt_s +
                      heat_sigma * heat_sigma * o.power_error_correlation_s;
    p[0] += qw * h;
    p[4] += o.housing_process_sigma_K_per_sqrt_s * o.housing_process_sigma_K_per_sqrt_s * h;
    p[8] += o.sensor_node_sigma_K_per_sqrt_s * o.sensor_node_sigma_K_per_sqrt_s * h;
    m->out.power_W = power;
  }
}

void ThermalEstimator::Correct(ModuleState* m, double sensor_C) {
  // Scalar measurement of the sensor node: H = [0 0 1].
  auto& x = m->x;
  auto& p = m->p;
  const double r = options_.sensor_sigma_K * options_.sensor_sigma_K;
  const double s = p[8] + r;
  const double k[3] = {p[2] / s, p[5] / s, p[8] / s};
  const double innovation = sensor_C - x[2];
  const double row[3] = {p[6], p[7], p[8]};  // H P
  for (std::size_t i = 0; i < 3; ++i) {
    x[i] += k[i] * innovation;
    for (std::size_t j = 0; j < 3; ++j) p[3 * i + j] -= k[i] * row[j];
  }
  // Keep P symmetric and its diagonal positive against round-off.
  for (std::size_t i = 0; i < 3; ++i) {
    for (std::size_t j = i + 1; j < 3; ++j) {
      const double avg = 0.5 * (p[3 * i + j] + p[3 * j + i]);
      p[3 * i + j] = avg;
      p[3 * j + i] = avg;
    }
    p[4 * i] = std::max(p[4 * i], 1e-12);
  }
}

void ThermalEstimator::Publish(ModuleState* m) {
  const ThermalOptions& o = options_;
  ThermalEstimate& e = m->out;
  e.winding_C = m->x[0];
  e.housing_C = m->x[1];
  e.sensor_C = m->x[2];
  e.winding_sigma_K = std::sqrt(m->p[0]);
  e.housing_sigma_K = std::sqrt(m->p[4]);
  const double t = e.winding_C + o.derate_sigma_margin * e.winding_sigma_K;
  if (e.level == ThermalLevel::kOverTemperature && t >= o.clear_C) {
    e.derating = 0.0;  // latched until the winding has cooled below clear_C
    return;
  }
  if (t >= o.max_C) {
    e.level = ThermalLevel::kOverTemperature;
  } else if (t >= o.warn_C) {
    e.level = ThermalLevel::kWarning;
  } else {
    e.level = ThermalLevel::kNormal;
  }
  e.derating = e.level == ThermalLevel::kOverTemperature ? 0.0 : Derating(t, o.warn_C, o.max_C);
}

ThermalStatus ThermalEstimator::Update(std::size_t module, const ThermalSample& sample) {
  if (module >= modules_.size()) {
    ++counts_[static_cast<std::size_t>(ThermalStatus::kRejectedModule)];
    return ThermalStatus::kRejectedModule;
  }
  ModuleState& m = modules_[module];
  if (!Finite(sample)) return Count(&m, ThermalStatus::kRejectedNaN);
  if (!m.out.initialized) {
    Initialize(&m, sample.time_s, sample.sensor_C, sample.sensor_C, sample.sensor_C,
               options_.initial_winding_sigma_K, options_.initial_housing_sigma_K);
    return Count(&m, ThermalStatus::kInitialized);
  }
  const double dt = sample.time_s - m.last_time_s;
  if (dt == 0) return Count(&m, ThermalStatus::kRejectedDuplicateTimestamp);
  if (dt < 0) return Count(&m, ThermalStatus::kRejectedDt);
  if (dt > options_.max_gap_s) {
    // The current over the gap is unknown, so the network state is too: start again from the
    // sensor, with the wide initial winding sigma saying so.
    Initialize(&m, sample.time_s, sample.sensor_C, sample.sensor_C, sample.sensor_C,
               options_.initial_winding_sigma_K, options_.initial_housing_sigma_K);
    return Count(&m, ThermalStatus::kRestarted);
  }
  Predict(&m, sample.current_A, dt);
  Correct(&m, sample.sensor_C);
  m.last_time_s = sample.time_s;
  Publish(&m);
  return Count(&m, ThermalStatus::kOk);
}

std::size_t ThermalEstimator::Update(std::span<const ThermalSample> samples) {
  if (samples.size() != modules_.size()) {
    ++counts_[static_cast<std::size_t>(ThermalStatus::kRejectedSpanSize)];
    return 0;
  }
  std::size_t accepted = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (Accepted(Update(i, samples[i]))) ++accepted;
  }
  return accepted;
}

double ThermalEstimator::MinDerating() const {
  double d = 1.0;
  for (const ModuleState& m : modules_) {
    if (m.out.initialized) d = std::min(d, m.out.derating);
  }
  return d;
}

ThermalLevel ThermalEstimator::MaxLevel() const {
  ThermalLevel l = ThermalLevel::kUnknown;
  for (const ModuleState& m : modules_) l = std::max(l, m.out.level);
  return l;
}

double ThermalEstimator::MaxWinding_C() const {
  double t = -HUGE_VAL;
  for (const ModuleState& m : modules_) {
    if (m.out.initialized) t = std::max(t, m.out.winding_C);
  }
  return t;
}

}  // namespace snake::estimators
