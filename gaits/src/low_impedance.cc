#include "snake/gaits/low_impedance.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace snake::gaits {
namespace {

[[noreturn]] void BadOption(std::string_view who, const char* name, double value, const char* valid) {
  char buf[240];
  std::snprintf(buf, sizeof buf, "%.*s::%s = %.9g is outside the valid range %s", static_cast<int>(who.size()),
                who.data(), name, value, valid);
  throw std::invalid_argument(buf);
}

void CheckJointCount(std::string_view who, int joint_count, int min_count) {
  if (joint_count < min_count || joint_count > kMaxJoints) {
    BadOption(who, "joint_count", joint_count, min_count == 1 ? "[1, 64]" : "[2, 64]");
  }
}

void CheckTaper(std::string_view who, const TaperOptions& t) {
  if (!std::isfinite(t.end_weight) || t.end_weight < 0 || t.end_weight > 1) {
    BadOption(who, "taper.end_weight", t.end_weight, "[0, 1]");
  }
  if (t.joints < 1) BadOption(who, "taper.joints", t.joints, ">= 1");
}

void CheckMaxTorque(std::string_view who, double max_torque_Nm) {
  if (!std::isfinite(max_torque_Nm) || max_torque_Nm <= 0 || max_torque_Nm > 12) {
    BadOption(who, "max_torque_Nm", max_torque_Nm, "(0, 12] N*m");
  }
}

void CheckGains(std::string_view who, const ModuleGains& g) {
  if (!std::isfinite(g.position_Nm_rad) || g.position_Nm_rad < 0 || g.position_Nm_rad > 100) {
    BadOption(who, "module_gains.position_Nm_rad", g.position_Nm_rad, "[0, 100] N*m/rad");
  }
  if (!std::isfinite(g.velocity_Nms_rad) || g.velocity_Nms_rad < 0 || g.velocity_Nms_rad > 10) {
    BadOption(who, "module_gains.velocity_Nms_rad", g.velocity_Nms_rad, "[0, 10] N*m*s/rad");
  }
}

// Linear from end_weight at each end to 1 over t.joints joints (reading A17).
void FillWeights(const TaperOptions& t, int n, std::array<double, kMaxJoints>* w) {
  for (int i = 0; i < n; ++i) {
    const int d = std::min(i, n - 1 - i);
    (*w)[static_cast<size_t>(i)] = d >= t.joints ? 1.0 : t.end_weight + (1.0 - t.end_weight) * d / t.joints;
  }
}

bool AllFinite(std::span<const double> x) {
  for (double v : x) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

// Damping only on every joint: what a torque motion falls back to on a bad input.
void Damp(std::span<JointSetpoint> out) {
  for (JointSetpoint& s : out) s = JointSetpoint{};
}

// Clamps |tau| to the limit; returns whether it acted.
bool Clamp(double* tau_Nm, double max_Nm) {
  if (std::abs(*tau_Nm) <= max_Nm) return false;
  *tau_Nm = std::copysign(max_Nm, *tau_Nm);
  return true;
}

double Sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

}  // namespace

std::string_view ToString(LowImpedanceStatus status) {
  switch (status) {
    case LowImpedanceStatus::kOk:
      return "ok";
    case LowImpedanceStatus::kLimited:
      return "limited";
    case LowImpedanceStatus::kWrongSize:
      return "wrong_size";
    case LowImpedanceStatus::kNonFinite:
      return "non_finite";
    case LowImpedanceStatus::kFinished:
      return "finished";
  }
  return "unknown";
}

// ---- roll-in-shape ----

TorqueJointLayout::TorqueJointLayout(std::string_view who, int joint_count, bool head_joint_lateral,
                                     const TaperOptions& taper)
    : joint_count_(joint_count), head_joint_lateral_(head_joint_lateral) {
  CheckJointCount(who, joint_count, 2);
  CheckTaper(who, taper);
  FillWeights(taper, joint_count, &weights_);
}

RollInShape::RollInShape(const RollInShapeOptions& o)
    : TorqueJointLayout("RollInShapeOptions", o.joint_count, o.head_joint_lateral, o.taper), options_(o) {
  constexpr std::string_view kWho = "RollInShapeOptions";
  if (!std::isfinite(o.nu_Nm_rad) || o.nu_Nm_rad == 0) {
    BadOption(kWho, "nu_Nm_rad", o.nu_Nm_rad, "finite and non-zero N*m/rad (its sign is the rolling direction)");
  }
  CheckMaxTorque(kWho, o.max_torque_Nm);
  CheckGains(kWho, o.module_gains);
}

LowImpedanceStatus RollInShape::Update(std::span<const double> angles_rad,
                                       std::span<JointSetpoint> out) const noexcept {
  const int n = options_.joint_count;
  if (static_cast<int>(angles_rad.size()) != n || static_cast<int>(out.size()) != n) {
    return LowImpedanceStatus::kWrongSize;
  }
  if (!AllFinite(angles_rad)) {
    Damp(out);
    return LowImpedanceStatus::kNonFinite;
  }
  bool limited = false;
  for (int i = 0; i < n; ++i) {
    // (9.5): the orthogonal angle from the neighbours, which are of the other type; the single
    // neighbour's value at the ends (reading A16).
    double orth = 0;
    if (i == 0) {
      orth = angles_rad[1];
    } else if (i == n - 1) {
      orth = angles_rad[static_cast<size_t>(n - 2)];
    } else {
      orth = 0.5 * (angles_rad[static_cast<size_t>(i - 1)] + angles_rad[static_cast<size_t>(i + 1)]);
    }
    // (9.4): tau_x = -nu theta_y, tau_y = +nu theta_x.
    double tau = (IsLateral(i) ? -1.0 : 1.0) * options_.nu_Nm_rad * orth * Weight(i);
    limited |= Clamp(&tau, options_.max_torque_Nm);
    out[static_cast<size_t>(i)] = JointSetpoint{tau, 0.0, false, 0.0};
  }
  return limited ? LowImpedanceStatus::kLimited : LowImpedanceStatus::kOk;
}

// ---- sliding ----

Sliding::Sliding(const SlidingOptions& o)
    : TorqueJointLayout("SlidingOptions", o.joint_count, o.head_joint_lateral, o.taper), options_(o) {
  constexpr std::string_view kWho = "SlidingOptions";
  if (!std::isfinite(o.lambda) || o.lambda == 0) {
    BadOption(kWho, "lambda", o.lambda, "finite and non-zero (its sign is the propagation direction)");
  }
  if (o.law != SlidingLaw::kSquareRoot && o.law != SlidingLaw::kLinear) {
    BadOption(kWho, "law", static_cast<int>(o.law), "{0 = square root (9.9), 1 = linear (9.8)}");
  }
  if (o.unit != BackboneUnit::kModule && o.unit != BackboneUnit::kMetre) {
    BadOption(kWho, "unit", static_cast<int>(o.unit), "{0 = module, 1 = metre}");
  }
  if (!std::isfinite(o.module_length_m) || o.module_length_m <= 0 || o.module_length_m > 1) {
    BadOption(kWho, "module_length_m", o.module_length_m, "(0, 1] m");
  }
  CheckMaxTorque(kWho, o.max_torque_Nm);
  if (!std::isfinite(o.head_amplitude_Nm) || o.head_amplitude_Nm < 0 || o.head_amplitude_Nm > o.max_torque_Nm) {
    BadOption(kWho, "head_amplitude_Nm", o.head_amplitude_Nm, "[0, max_torque_Nm] N*m");
  }
  if (!std::isfinite(o.head_frequency_rad_s)) {
    BadOption(kWho, "head_frequency_rad_s", o.head_frequency_rad_s, "finite rad/s");
  }
  CheckGains(kWho, o.module_gains);
  ds_ = o.unit == BackboneUnit::kMetre ? o.module_length_m : 1.0;
}

double Sliding::Derivative(std::span<const double> a, int i) const noexcept {
  const int n = options_.joint_count;
  const bool before = i - 2 >= 0, after = i + 2 < n;
  const auto at = [&](int k) { return a[static_cast<size_t>(k)]; };
  // Same-type joints are 2 indices (2 Delta s) apart; the interior difference spans 4.
  if (before && after) return (at(i + 2) - at(i - 2)) / (4 * ds_);
  if (after) return (at(i + 2) - at(i)) / (2 * ds_);
  if (before) return (at(i) - at(i - 2)) / (2 * ds_);
  return 0;
}

double Sliding::Law(double d) const noexcept {
  return options_.law == SlidingLaw::kLinear ? options_.lambda * d
                                               : options_.lambda * Sign(d) * std::sqrt(std::abs(d));
}

double Sliding::HeadTorque(double time_s) const noexcept {
  return options_.head_amplitude_Nm * std::sin(options_.head_frequency_rad_s * time_s);
}

LowImpedanceStatus Sliding::Update(double time_s, std::span<const double> angles_rad,
                                   std::span<JointSetpoint> out) const noexcept {
  const int n = options_.joint_count;
  if (static_cast<int>(angles_rad.size()) != n || static_cast<int>(out.size()) != n) {
    return LowImpedanceStatus::kWrongSize;
  }
  if (!std::isfinite(time_s) || !AllFinite(angles_rad)) {
    Damp(out);
    return LowImpedanceStatus::kNonFinite;
  }
  bool limited = false;
  for (int i = 0; i < n; ++i) {
    // The head drive replaces the law on joint 0 and is not tapered (T35, T37).
    double tau = (i == 0 && options_.head_drive) ? HeadTorque(time_s) : Law(Derivative(angles_rad, i)) * Weight(i);
    limited |= Clamp(&tau, options_.max_torque_Nm);
    out[static_cast<size_t>(i)] = JointSetpoint{tau, 0.0, false, 0.0};
  }
  return limited ? LowImpedanceStatus::kLimited : LowImpedanceStatus::kOk;
}

// ---- empirical gaits ----

void Validate(const SmoothingOptions& o, std::string_view who) {
  // Matlab reduces an even span by one; a silent change is not taken here.
  if (o.span_samples < 1 || o.span_samples % 2 == 0) {
    BadOption(who, "span_samples", o.span_samples, "odd and >= 1");
  }
  if (o.ends != SmoothingEnds::kShrinking && o.ends != SmoothingEnds::kCircular) {
    BadOption(who, "ends", static_cast<int>(o.ends), "{0 = shrinking (Matlab), 1 = circular}");
  }
}

void SmoothZeroLag(std::span<const double> x, const SmoothingOptions& o, std::span<double> y) {
  Validate(o, "SmoothingOptions");
  const int n = static_cast<int>(x.size());
  if (y.size() != x.size()) {
    throw std::invalid_argument("SmoothZeroLag: y has " + std::to_string(y.size()) + " entries, x has " +
                                std::to_string(x.size()));
  }
  if (o.ends == SmoothingEnds::kCircular && o.span_samples > n) {
    throw std::invalid_argument("SmoothZeroLag: span_samples = " + std::to_string(o.span_samples) +
                                " exceeds the " + std::to_string(n) + " samples of a circular series");
  }
  const int h = o.span_samples / 2;
  const auto xs = [&](int k) { return x[static_cast<size_t>(k)]; };
  if (o.ends == SmoothingEnds::kCircular) {
    // Running sum over the wrapped window [k - h, k + h] (h < n: span <= n).
    double sum = 0;
    for (int d = -h; d <= h; ++d) sum += xs(d < 0 ? d + n : d % n);
    int in = h + 1 < n ? h + 1 : h + 1 - n, out = n - h;  // the samples entering and leaving next
    if (out == n) out = 0;
    for (int k = 0; k < n; ++k) {
      y[static_cast<size_t>(k)] = sum / o.span_samples;
      sum += xs(in) - xs(out);
      if (++in == n) in = 0;
      if (++out == n) out = 0;
    }
    return;
  }
  // Matlab: the half-width shrinks to the distance to the nearer end. Sums are recomputed per
  // sample (spans are a few samples) so no running-sum error accumulates over long series.
  for (int k = 0; k < n; ++k) {
    const int hk = std::min({h, k, n - 1 - k});
    double sum = 0;
    for (int j = k - hk; j <= k + hk; ++j) sum += xs(j);
    y[static_cast<size_t>(k)] = sum / (2 * hk + 1);
  }
}

GaitRecorder::GaitRecorder(const GaitRecorderOptions& o) : options_(o) {
  constexpr std::string_view kWho = "GaitRecorderOptions";
  CheckJointCount(kWho, o.joint_count, 1);
  if (!std::isfinite(o.sample_rate_Hz) || o.sample_rate_Hz <= 0 || o.sample_rate_Hz > 1000) {
    BadOption(kWho, "sample_rate_Hz", o.sample_rate_Hz, "(0, 1000] Hz");
  }
  const double per_cycle = o.cycle_period_s * o.sample_rate_Hz;
  if (!std::isfinite(o.cycle_period_s) || o.cycle_period_s <= 0 || std::round(per_cycle) < 1 ||
      std::abs(per_cycle - std::round(per_cycle)) > 1e-6 || per_cycle > 1e6) {
    BadOption(kWho, "cycle_period_s", o.cycle_period_s,
              "> 0 s with cycle_period_s x sample_rate_Hz a whole number of samples (<= 1e6)");
  }
  if (o.cycles < 1 || o.cycles > 1000) BadOption(kWho, "cycles", o.cycles, "[1, 1000]");
  if (!std::isfinite(o.settle_s) || o.settle_s < 0) BadOption(kWho, "settle_s", o.settle_s, "[0, inf) s");
  samples_per_cycle_ = static_cast<int>(std::round(per_cycle));
  settle_samples_ = static_cast<int>(std::round(o.settle_s * o.sample_rate_Hz));
  recording_.joint_count = o.joint_count;
  recording_.samples = samples_per_cycle_ * o.cycles;
  recording_.sample_rate_Hz = o.sample_rate_Hz;
  const size_t size = static_cast<size_t>(recording_.samples) * static_cast<size_t>(o.joint_count);
  recording_.angle_rad.assign(size, 0.0);
  recording_.velocity_rad_s.assign(size, 0.0);
  recording_.torque_Nm.assign(size, 0.0);
}

RecordStatus GaitRecorder::Record(std::span<const double> angle_rad, std::span<const double> velocity_rad_s,
                                  std::span<const double> torque_Nm) noexcept {
  const size_t n = static_cast<size_t>(options_.joint_count);
  if (angle_rad.size() != n || velocity_rad_s.size() != n || torque_Nm.size() != n) {
    return RecordStatus::kWrongSize;
  }
  if (!AllFinite(angle_rad) || !AllFinite(velocity_rad_s) || !AllFinite(torque_Nm)) {
    return RecordStatus::kNonFinite;
  }
  if (seen_ < settle_samples_) {
    ++seen_;
    return RecordStatus::kSettling;
  }
  if (complete()) return RecordStatus::kComplete;
  for (size_t j = 0; j < n; ++j) {
    const size_t at = j * static_cast<size_t>(recording_.samples) + static_cast<size_t>(stored_);
    recording_.angle_rad[at] = angle_rad[j];
    recording_.velocity_rad_s[at] = velocity_rad_s[j];
    recording_.torque_Nm[at] = torque_Nm[j];
  }
  ++stored_;
  return RecordStatus::kRecorded;
}

EmpiricalGaitPlayer::EmpiricalGaitPlayer(const GaitRecording& r, const EmpiricalPlaybackOptions& o)
    : options_(o), smoothed_(r) {
  constexpr std::string_view kWho = "EmpiricalPlaybackOptions";
  Validate(o.smoothing, "EmpiricalPlaybackOptions::smoothing");
  CheckGains(kWho, o.module_gains);
  if (r.joint_count < 1 || r.joint_count > kMaxJoints || r.samples < 1 || !std::isfinite(r.sample_rate_Hz) ||
      r.sample_rate_Hz <= 0) {
    throw std::invalid_argument("EmpiricalGaitPlayer: recording has joint_count = " +
                                std::to_string(r.joint_count) + " (valid [1, 64]), samples = " +
                                std::to_string(r.samples) + " (valid >= 1), sample_rate_Hz = " +
                                std::to_string(r.sample_rate_Hz) + " (valid > 0)");
  }
  const size_t size = static_cast<size_t>(r.joint_count) * static_cast<size_t>(r.samples);
  if (r.angle_rad.size() != size || r.velocity_rad_s.size() != size || r.torque_Nm.size() != size) {
    throw std::invalid_argument("EmpiricalGaitPlayer: recording series sizes (" + std::to_string(r.angle_rad.size()) +
                                ", " + std::to_string(r.velocity_rad_s.size()) + ", " +
                                std::to_string(r.torque_Nm.size()) + ") are not joint_count x samples = " +
                                std::to_string(size));
  }
  if (!AllFinite(r.angle_rad) || !AllFinite(r.velocity_rad_s) || !AllFinite(r.torque_Nm)) {
    throw std::invalid_argument("EmpiricalGaitPlayer: the recording holds a non-finite sample");
  }
  const size_t m = static_cast<size_t>(r.samples);
  for (size_t j = 0; j < static_cast<size_t>(r.joint_count); ++j) {
    const std::span<const double> w(r.velocity_rad_s.data() + j * m, m), t(r.torque_Nm.data() + j * m, m);
    SmoothZeroLag(w, o.smoothing, std::span<double>(smoothed_.velocity_rad_s.data() + j * m, m));
    SmoothZeroLag(t, o.smoothing, std::span<double>(smoothed_.torque_Nm.data() + j * m, m));
  }
}

LowImpedanceStatus EmpiricalGaitPlayer::Update(double time_s, std::span<JointSetpoint> out) const noexcept {
  const GaitRecording& r = smoothed_;
  if (static_cast<int>(out.size()) != r.joint_count) return LowImpedanceStatus::kWrongSize;
  if (!std::isfinite(time_s) || time_s < 0) {
    Damp(out);
    return LowImpedanceStatus::kNonFinite;
  }
  // Sample position u in [0, samples); the next sample wraps when looping.
  double u = time_s * r.sample_rate_Hz;
  bool finished = false;
  if (options_.loop) {
    u = std::fmod(u, static_cast<double>(r.samples));
  } else if (u >= r.samples - 1) {
    u = r.samples - 1;
    finished = true;
  }
  const int k0 = std::min(static_cast<int>(u), r.samples - 1);
  const int k1 = (k0 + 1) % r.samples;
  const double f = u - k0;
  const auto lerp = [&](const std::vector<double>& s, int j) {
    return (1 - f) * r.at(s, j, k0) + f * r.at(s, j, k1);
  };
  for (int j = 0; j < r.joint_count; ++j) {
    out[static_cast<size_t>(j)] =
        JointSetpoint{lerp(r.torque_Nm, j), lerp(r.velocity_rad_s, j), true, lerp(r.angle_rad, j)};
  }
  return finished ? LowImpedanceStatus::kFinished : LowImpedanceStatus::kOk;
}

}  // namespace snake::gaits
