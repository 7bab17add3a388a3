#include "snake/daemon/control_cycle.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <chrono>

#include <Eigen/Geometry>

#include "snake/daemon/torque_motion.h"

namespace snake::daemon {
namespace {

bool Finite(float v) { return std::isfinite(v); }

gaits::GaitKind GaitKindByLibraryName(const std::string& name) {
  for (int k = 0; k < gaits::kGaitKindCount; ++k) {
    const auto kind = static_cast<gaits::GaitKind>(k);
    if (gaits::ToString(kind) == name) return kind;
  }
  throw std::invalid_argument("gaits.default_gait: '" + name + "' is not a gait of the gaits library");
}

// The compliant models of the gaits the daemon runs compliantly: the helix gaits ([gamma, A,
// nu] in cycles, rad, cycles/module) and base pipe crawling ([gamma, A, nu] in cycles, rad/SL,
// cycles/SL). The other gaits have no compliant model in the library (gaits/README.md).
bool CompliantModelOf(gaits::GaitKind kind, common::GaitModel* model) {
  switch (kind) {
    case gaits::GaitKind::kRollingHelix:
    case gaits::GaitKind::kPoleClimbing: *model = common::GaitModel::kHelix; return true;
    case gaits::GaitKind::kPipeCrawl: *model = common::GaitModel::kPipeCrawl; return true;
    default: return false;
  }
}

// [gamma, A, nu] and the temporal frequency of a helix or pipe gait.
void HelixVector(const gaits::GaitParameters& g, double phase_cycles, std::array<double, 3>* alpha, double* omega) {
  if (const auto* p = std::get_if<gaits::PoleClimbingParameters>(&g)) {
    *alpha = {phase_cycles, p->amplitude_rad, p->spatial_frequency_cycles_per_module};
    *omega = p->temporal_frequency_cycles_s;
  } else if (const auto* h = std::get_if<gaits::RollingHelixParameters>(&g)) {
    *alpha = {phase_cycles, h->amplitude_rad, h->spatial_frequency_cycles_per_module};
    *omega = h->temporal_frequency_cycles_s;
  } else if (const auto* c = std::get_if<gaits::PipeCrawlParameters>(&g)) {
    *alpha = {phase_cycles, c->amplitude_rad_per_SL, c->spatial_frequency_cycles_per_SL};
    *omega = c->temporal_frequency_cycles_s;
  }
}

// The gait's parameters with the compliant controller's commanded A and nu (for telemetry and
// for handing back to the generator when compliance ends).
void WithHelixCommand(gaits::GaitParameters* g, std::span<const double> cmd) {
  if (auto* p = std::get_if<gaits::PoleClimbingParameters>(g)) {
    p->amplitude_rad = std::clamp(cmd[1], 0.0, 1.5707963267948966);
    p->spatial_frequency_cycles_per_module = std::clamp(cmd[2], -0.5, 0.5);
  } else if (auto* h = std::get_if<gaits::RollingHelixParameters>(g)) {
    h->amplitude_rad = std::clamp(cmd[1], 0.0, 1.5707963267948966);
    h->spatial_frequency_cycles_per_module = std::clamp(cmd[2], -0.5, 0.5);
  } else if (auto* c = std::get_if<gaits::PipeCrawlParameters>(g)) {
    c->amplitude_rad_per_SL = std::clamp(cmd[1], 0.0, 40.0);
    c->spatial_frequency_cycles_per_SL = std::clamp(cmd[2], -4.0, 4.0);
  }
}

// Library parameter name -> index in [gamma, A, nu] (-1: not a compliant parameter).
int HelixIndex(std::string_view name) {
  if (name.rfind("temporal_frequency", 0) == 0) return 0;
  if (name.rfind("amplitude", 0) == 0) return 1;
  if (name.rfind("spatial_frequency", 0) == 0) return 2;
  return -1;
}

}  // namespace

bool HasCompliantModel(gaits::GaitKind kind) {
  common::GaitModel model{};
  return CompliantModelOf(kind, &model);
}

std::string_view ToString(MotionMode mode) {
  switch (mode) {
    case MotionMode::kIdle: return "idle";
    case MotionMode::kGait: return "gait";
    case MotionMode::kCompliant: return "compliant";
    case MotionMode::kReleased: return "released";
    case MotionMode::kTorque: return "torque";
  }
  return "?";
}

ControlCycleOptions ControlCycleOptionsFromConfig(const snaked::v1::DaemonConfig& config) {
  std::vector<ChainExtent> chains;
  for (const auto& c : config.chains()) chains.push_back({c.name(), static_cast<int>(c.expected_modules())});
  ControlCycleOptions o;
  o.safety = FromConfig(config.safety(), config.control().rate_hz(), chains);
  o.module_count = o.safety.module_count;  // the whole snake: every chain, the first's head first
  o.rate_hz = config.control().rate_hz();
  o.gait.joint_count = o.module_count;
  o.gait.blend_time_s = config.gaits().blend_time_s();
  o.gait.max_joint_velocity_rad_s = config.gaits().max_joint_velocity_rad_s();
  // The generator keeps inside the safety range itself, so the supervisor's clamp is the
  // second line, not the only one.
  o.gait.min_joint_angle_rad = config.safety().joint_position().min_rad();
  o.gait.max_joint_angle_rad = config.safety().joint_position().max_rad();
  o.initial_gait = gaits::DefaultParameters(GaitKindByLibraryName(config.gaits().default_gait()));
  o.pose = estimators::RefinedPoseFilter({});
  switch (config.estimator().filter()) {
    case snaked::v1::Estimator::EKF: o.pose.kind = estimators::PoseFilterKind::kEkf; break;
    case snaked::v1::Estimator::UKF: o.pose.kind = estimators::PoseFilterKind::kUkf; break;
    default: o.pose.kind = estimators::PoseFilterKind::kSsukf; break;
  }
  o.pose.outlier_detection = config.estimator().outlier_detection();
  o.pose.outlier.threshold = config.estimator().outlier_threshold();
  o.pose.divergence_nis_per_row = config.estimator().divergence_nis_per_row();
  o.pose.divergence_after_s = config.estimator().divergence_after_s();
  o.estimator_divider = static_cast<int>(config.estimator().rate_divider());
  // The pose filter needs at least 3 modules (the virtual chassis's SVD).
  o.estimator_enabled = o.module_count >= 3;
  o.thermal_enabled = !config.estimator().has_thermal_model() || config.estimator().thermal_model();
  o.position_gains.position_kp_Nm_rad = static_cast<float>(config.gaits().module_position_kp_nm_per_rad());
  o.position_gains.position_kd_Nms_rad = static_cast<float>(config.gaits().module_position_kd_nms_per_rad());
  o.position_gains.velocity_kp_Nms_rad = static_cast<float>(config.gaits().module_velocity_kp_nms_per_rad());
  return o;
}

LiveSettings LiveSettingsFromConfig(const snaked::v1::DaemonConfig& config) {
  LiveSettings s;
  s.limits = LimitsOf(ControlCycleOptionsFromConfig(config).safety);
  s.estimator_divider = static_cast<int>(config.estimator().rate_divider());
  s.gait_max_joint_velocity_rad_s = config.gaits().max_joint_velocity_rad_s();
  return s;
}

uint64_t ControlCycle::RequestLiveSettings(const LiveSettings& settings) noexcept {
  live_.Write(settings);
  return live_requested_.fetch_add(1, std::memory_order_acq_rel) + 1;
}

void ControlCycle::ApplyLiveSettings() noexcept {
  const uint64_t g = live_requested_.load(std::memory_order_acquire);
  if (g == live_seen_) return;
  LiveSettings s;
  if (!live_.TryRead(&s, 4)) return;  // a write under way: the next cycle takes it
  live_seen_ = g;
  const bool divider_ok = s.estimator_divider >= 1 && s.estimator_divider <= 100 && s.gait_max_joint_velocity_rad_s > 0;
  const bool thermal_ok = !thermal_ || (s.limits.warn_temperature_C >= 0 &&
                                        s.limits.warn_temperature_C < s.limits.max_temperature_C);
  // All or nothing: the supervisor checks its limits before it takes any.
  if (!divider_ok || !thermal_ok || !supervisor_.SetLimits(s.limits)) {
    live_refused_.fetch_add(1, std::memory_order_acq_rel);
    return;
  }
  if (thermal_) thermal_->SetLevels(s.limits.warn_temperature_C, s.limits.max_temperature_C);
  options_.estimator_divider = s.estimator_divider;
  // The gaits keep inside the supervisor's range themselves (as configured at start), so the
  // supervisor's clamp stays the second line after a reload too.
  const gaits::JointLimits joint{s.limits.min_position_rad, s.limits.max_position_rad, s.gait_max_joint_velocity_rad_s};
  generator_.SetJointLimits(joint);
  for (gaits::CompliantController* c : {helix_ctl_.get(), pipe_ctl_.get()}) {
    if (c != nullptr) c->SetJointLimits(joint);
  }
  live_applied_.store(g, std::memory_order_release);
}

ControlCycle::ControlCycle(const ControlCycleOptions& options)
    : options_(options),
      n_(options.module_count),
      dt_s_(1.0 / options.rate_hz),
      supervisor_([&] {
        SupervisorOptions s = options.safety;
        s.module_count = options.module_count;
        s.rate_hz = options.rate_hz;
        return s;
      }()),
      generator_([&] {
        gaits::GaitGeneratorOptions g = options.gait;
        g.joint_count = options.module_count;
        return g;
      }(), options.initial_gait),
      gait_now_(options.initial_gait),
      ramp_from_(options.initial_gait),
      ramp_to_(options.initial_gait) {
  if (options_.estimator_divider < 1 || options_.estimator_divider > 100) {
    throw std::invalid_argument("ControlCycleOptions::estimator_divider = " + std::to_string(options_.estimator_divider) +
                                " is outside [1, 100]");
  }
  const auto size = static_cast<std::size_t>(n_);
  joints_.assign(size, 0.0);
  setpoints_.assign(size, gaits::JointSetpoint{});
  position_gains_ = options_.position_gains;
  // The modules run with the configured gains from the start, not with what they last held
  // (a restart during a torque motion would leave its gains in them).
  if (position_gains_.any()) QueueGains(position_gains_);
  measured_.assign(size, 0.0);
  hold_.assign(size, 0.0);
  prev_cmd_.assign(size, 0.0);
  rates_.assign(size, 0.0);
  readings_.assign(size, estimators::ModuleReading{});
  estimators::PoseFilterOptions p = options_.pose;
  p.model.kinematics.module_count = n_;
  p.model.chassis.module_count = n_;
  if (options_.estimator_enabled) pose_ = std::make_unique<estimators::PoseFilter>(p);
  supervised_.assign(size, drivers::JointFeedback{});
  if (options_.thermal_enabled) {
    // Derating from the supervisor's warning level to its trip level (spec 8.4, reading A12,
    // with the levels of safety.temperature); the over-temperature level clears below warn.
    estimators::ThermalOptions t = options_.thermal;
    t.num_modules = n_;
    t.warn_C = supervisor_.options().warn_temperature_C;
    t.max_C = supervisor_.options().max_temperature_C;
    t.clear_C = std::min(t.clear_C, t.warn_C);
    thermal_ = std::make_unique<estimators::ThermalEstimator>(t);
  }
  if (pose_ && options_.estimator_thread) estimator_queue_ = std::make_unique<SpscQueue<EstimatorInput>>(8);
  // The compliant controllers over the generator's own gait functions, so a switch between
  // them and the generator is continuous.
  const auto make = [&](common::GaitModel model, std::unique_ptr<gaits::CompliantController>* ctl,
                        std::unique_ptr<estimators::GaitParameterEkf>* ekf) {
    gaits::CompliantControllerOptions c;
    c.gait = gaits::GaitFunctionOptionsFor(generator_.options(), model);
    c.operator_slew_per_s = gaits::DefaultOperatorSlew(model);
    c.limits = generator_.limits();
    c.initial_command = {0.0, 0.0, 0.0};
    *ctl = std::make_unique<gaits::CompliantController>(c);
    estimators::GaitParameterEkfOptions e;
    e.gait = c.gait;
    *ekf = std::make_unique<estimators::GaitParameterEkf>(e);
  };
  if (n_ >= 2) {
    make(common::GaitModel::kHelix, &helix_ctl_, &helix_ekf_);
    make(common::GaitModel::kPipeCrawl, &pipe_ctl_, &pipe_ekf_);
  }
}

void ControlCycle::SetReason(const char* a, std::string_view b) noexcept {
  std::snprintf(reason_.data(), reason_.size(), "%s%.*s", a, static_cast<int>(b.size()), b.data());
}

bool ControlCycle::Apply(const ControlCommand& c) noexcept {
  reason_[0] = '\0';
  using K = ControlCommand::Kind;
  switch (c.kind) {
    case K::kGait:
    case K::kSet: {
      const bool same_gait = gait_running() && gaits::KindOf(c.gait) == gaits::KindOf(gait_now_);
      if (mode_ == MotionMode::kCompliant && !same_gait) StopCompliance();
      if (mode_ == MotionMode::kTorque) EndTorqueMotion();  // a gait replaces the torque motion
      try {
        if (c.kind == K::kSet && same_gait && c.over_s > 0) {
          ramp_from_ = gait_now_;
          ramp_to_ = c.gait;
          ramp_s_ = c.over_s;
          ramp_elapsed_s_ = 0;
          ramping_ = true;
        } else {
          ramping_ = false;
          if (mode_ != MotionMode::kCompliant) generator_.SetGait(c.gait);
          gait_now_ = c.gait;
        }
      } catch (const std::exception&) {
        // MissionHost validated it; a throw here would be a bug, and the cycle must not throw.
        SetReason("the gait parameters were refused by the generator");
        return false;
      }
      if (mode_ == MotionMode::kIdle || mode_ == MotionMode::kReleased) {
        mode_ = MotionMode::kGait;
        reset_pending_ = true;  // start from the measured pose
      }
      return true;
    }
    case K::kComplianceOn: {
      common::GaitModel model{};
      if (!gait_running() || !CompliantModelOf(gaits::KindOf(gait_now_), &model) || !helix_ctl_) {
        SetReason("compliance has no model for the gait ", gaits::ToString(gaits::KindOf(gait_now_)));
        return false;
      }
      pending_compliance_ = c;
      compliance_pending_ = true;
      return true;
    }
    case K::kComplianceOff:
      if (mode_ == MotionMode::kCompliant) StopCompliance();
      compliance_pending_ = false;
      return true;
    case K::kStop:
    case K::kHold:
      if (mode_ == MotionMode::kTorque) {
        // Hold where the motion left the chain: the next Step captures the measured posture.
        EndTorqueMotion();
        compliance_pending_ = false;
        return true;
      }
      if (mode_ == MotionMode::kCompliant) StopCompliance();
      // Hold the posture last commanded: the chain stops where the gait had it.
      for (int i = 0; i < n_; ++i) hold_[static_cast<std::size_t>(i)] = joints_[static_cast<std::size_t>(i)];
      hold_valid_ = mode_ != MotionMode::kReleased;
      mode_ = MotionMode::kIdle;
      ramping_ = false;
      compliance_pending_ = false;
      return true;
    case K::kRelease:
      if (mode_ == MotionMode::kCompliant) StopCompliance();
      if (mode_ == MotionMode::kTorque) EndTorqueMotion();
      mode_ = MotionMode::kReleased;
      ramping_ = false;
      hold_valid_ = false;
      return true;
    case K::kLifetime:
      supervisor_.set_command_lifetime_ns(static_cast<int64_t>(std::llround(c.value * 1e9)));
      return true;
    case K::kGains: {
      // The mission's gains (daemon::MissionSchema): the position loop's kp (N*m/rad) and kd
      // (N*m*s/rad), the modules' own units (meta.proto LoopGains).
      drivers::GainsRequest g;
      for (int k = 0; k < c.value_count; ++k) {
        const std::string_view name = c.names[static_cast<std::size_t>(k)].text;
        const auto v = static_cast<float>(c.values[static_cast<std::size_t>(k)]);
        if (name == "kp") {
          g.position_kp_Nm_rad = v;
        } else if (name == "kd") {
          g.position_kd_Nms_rad = v;
        } else {
          SetReason("no module gain is called ", name);
          return false;
        }
      }
      if (!g.any()) {
        SetReason("gains: none given");
        return false;
      }
      if (mode_ == MotionMode::kTorque) {
        SetReason("gains during a torque motion, which set its own: stop it first");
        return false;
      }
      position_gains_.Merge(g);
      // The whole set: a gain left out keeps what snaked runs with, and a set still waiting
      // (say, the one that ends a torque motion) is not cut down to the fields given here.
      QueueGains(position_gains_);
      return true;
    }
    case K::kMotion: return StartTorqueMotion(c);
  }
  return false;
}

void ControlCycle::QueueGains(const drivers::GainsRequest& g) noexcept {
  gains_ = g;
  gains_new_ = true;
}

std::string_view ControlCycle::torque_motion() const {
  if (mode_ != MotionMode::kTorque) return "";
  return roll_ ? "roll_in_shape" : "sliding";
}

// The Ch. 9 torque motions (gaits/low_impedance.h, daemon/torque_motion.h). MissionHost has
// checked the options (TorqueMotionProblem); the construction's throw is the last line only.
bool ControlCycle::StartTorqueMotion(const ControlCommand& c) noexcept {
  TorqueMotionOptions o;
  const TorqueMotionError e = BuildTorqueMotion(c, n_, options_.gait.head_joint_lateral, &o);
  if (!e.ok()) {
    SetReason(e.what, e.name);
    return false;
  }
  const gaits::ModuleGains* gains = nullptr;
  try {
    if (o.roll_in_shape) {
      const gaits::RollInShape motion(o.roll);  // validates (throws) before anything changes
      sliding_.reset();
      roll_.emplace(motion);
      gains = &roll_->module_gains();
    } else {
      const gaits::Sliding motion(o.sliding);
      roll_.reset();
      sliding_.emplace(motion);
      gains = &sliding_->module_gains();
    }
  } catch (const std::exception& ex) {
    SetReason(ex.what());
    return false;
  }
  if (mode_ == MotionMode::kCompliant) StopCompliance();
  ramping_ = false;
  compliance_pending_ = false;
  hold_valid_ = false;
  torque_start_s_ = std::numeric_limits<double>::quiet_NaN();  // the motion's first Step sets it
  mode_ = MotionMode::kTorque;
  // The motion's module gains (9.1.2): no position loop, a small velocity gain for damping.
  drivers::GainsRequest g;
  g.position_kp_Nm_rad = static_cast<float>(gains->position_Nm_rad);
  g.velocity_kp_Nms_rad = static_cast<float>(gains->velocity_Nms_rad);
  QueueGains(g);
  return true;
}

void ControlCycle::EndTorqueMotion() noexcept {
  if (mode_ != MotionMode::kTorque) return;
  mode_ = MotionMode::kIdle;
  hold_valid_ = false;  // the next Step holds the measured posture
  roll_.reset();
  sliding_.reset();
  QueueGains(position_gains_);
}

bool ControlCycle::TakeGains(drivers::GainsRequest* out) noexcept {
  if (!gains_new_) return false;
  *out = gains_;
  gains_new_ = false;
  return true;
}

bool ControlCycle::StartCompliance(const ControlCommand& c) noexcept {
  common::GaitModel model{};
  if (!CompliantModelOf(gaits::KindOf(gait_now_), &model)) return false;
  gaits::CompliantController* ctl = model == common::GaitModel::kHelix ? helix_ctl_.get() : pipe_ctl_.get();
  estimators::GaitParameterEkf* ekf = model == common::GaitModel::kHelix ? helix_ekf_.get() : pipe_ekf_.get();
  std::array<double, 3> alpha{};
  double omega = 0;
  // The controller continues from the generator's current (low-passed) values.
  HelixVector(generator_.state().current, generator_.state().phase, &alpha, &omega);
  try {
    ctl->Reset(alpha, generator_.last_command_rad());
    // gamma runs at the gait's frequency unless it is made compliant; A and nu stay fixed.
    std::array<gaits::ParameterControl, 3> controls{};
    controls[0].manual_rate_per_s = omega;
    for (int k = 0; k < c.value_count; ++k) {
      const int index = HelixIndex(c.names[static_cast<std::size_t>(k)].text);
      if (index < 0) {
        SetReason("compliance has no compliant parameter ", c.names[static_cast<std::size_t>(k)].text);
        return false;
      }
      controls[static_cast<std::size_t>(index)].mode = gaits::ParameterMode::kCompliant;
      controls[static_cast<std::size_t>(index)].rho = c.values[static_cast<std::size_t>(k)];
    }
    for (int k = 0; k < 3; ++k) ctl->SetControl(k, controls[static_cast<std::size_t>(k)]);
  } catch (const std::exception&) {
    SetReason("the compliant controller refused the settings");
    return false;
  }
  std::array<double, 3> rates{omega, 0.0, 0.0};
  ekf->Reset(last_step_s_, alpha, rates);  // this cycle: its Update starts with the next one
  active_compliant_ = ctl;
  active_ekf_ = ekf;
  mode_ = MotionMode::kCompliant;
  return true;
}

void ControlCycle::StopCompliance() noexcept {
  if (active_compliant_ == nullptr) return;
  WithHelixCommand(&gait_now_, active_compliant_->command());
  try {
    generator_.SetGait(gait_now_);
    generator_.Reset(active_compliant_->last_joint_command_rad());
  } catch (const std::exception&) {
  }
  mode_ = MotionMode::kGait;
  active_compliant_ = nullptr;
  active_ekf_ = nullptr;
}

void ControlCycle::CaptureHold(std::span<const drivers::JointFeedback> feedback) noexcept {
  for (int i = 0; i < n_; ++i) {
    const auto& f = feedback[static_cast<std::size_t>(i)];
    hold_[static_cast<std::size_t>(i)] = Finite(f.position_rad) ? static_cast<double>(f.position_rad) : 0.0;
  }
  hold_valid_ = true;
}

void ControlCycle::RunEstimator(double time_s, std::span<const drivers::JointFeedback> feedback,
                                ControlCycleStatus* st) noexcept {
  if (!pose_) {
    estimator_healthy_ = true;
    estimator_reason_ = "";
    return;
  }
  if (cycles_ % static_cast<uint64_t>(options_.estimator_divider) == 0) {
    in_.time_s = time_s;
    const double dt = time_s - last_estimator_s_;
    in_.use_rates = gait_running() && last_estimator_s_ > 0 && dt > 0;
    for (int i = 0; i < n_; ++i) {
      const auto k = static_cast<std::size_t>(i);
      const auto& f = feedback[k];
      uint8_t missing = 0;
      const bool lost = supervisor_.module_lost(i) || !f.fresh;
      if (lost || !Finite(f.position_rad)) missing |= estimators::kMissingEncoder;
      if (lost || !Finite(f.accel_m_s2[0]) || !Finite(f.accel_m_s2[1]) || !Finite(f.accel_m_s2[2]))
        missing |= estimators::kMissingAccel;
      if (lost || !Finite(f.gyro_rad_s[0]) || !Finite(f.gyro_rad_s[1]) || !Finite(f.gyro_rad_s[2]))
        missing |= estimators::kMissingGyro;
      in_.missing[k] = missing;
      in_.joint_rad[k] = Finite(f.position_rad) ? static_cast<double>(f.position_rad) : 0.0;
      for (std::size_t a = 0; a < 3; ++a) {
        in_.accel_m_s2[k][a] = Finite(f.accel_m_s2[a]) ? static_cast<double>(f.accel_m_s2[a]) : 0.0;
        in_.gyro_rad_s[k][a] = Finite(f.gyro_rad_s[a]) ? static_cast<double>(f.gyro_rad_s[a]) : 0.0;
      }
      in_.rates_rad_s[k] = in_.use_rates ? (joints_[k] - prev_cmd_[k]) / dt : 0.0;
      prev_cmd_[k] = joints_[k];
    }
    last_estimator_s_ = time_s;
    if (estimator_queue_) {
      if (!estimator_queue_->TryPush(in_)) inputs_dropped_.fetch_add(1, std::memory_order_relaxed);
    } else {
      st->estimator = StepFilter(in_);
      st->estimator_ran = true;
    }
  }
  // The cycle's verdict from the latest estimate (the thread's, or the step just made), read
  // once per cycle: FillSnapshot and the daemon's log use this copy.
  cycle_view_ = estimate_.Read();
  const EstimateView& v = cycle_view_;
  if (estimator_queue_ && v.valid && time_s - v.time_s > options_.estimator_stale_s) {
    estimator_healthy_ = false;
    estimator_reason_ = "the pose filter's thread is behind the control loop";
  } else {
    estimator_healthy_ = v.healthy;
    estimator_reason_ = v.reason;
  }
}

estimators::PoseFilterStatus ControlCycle::StepFilter(const EstimatorInput& in) noexcept {
  int present = 0;
  for (int i = 0; i < n_; ++i) {
    const auto k = static_cast<std::size_t>(i);
    estimators::ModuleReading& r = readings_[k];
    r.missing = in.missing[k];
    r.joint_rad = in.joint_rad[k];
    r.accel_m_s2 = Eigen::Vector3d(in.accel_m_s2[k][0], in.accel_m_s2[k][1], in.accel_m_s2[k][2]);
    r.gyro_rad_s = Eigen::Vector3d(in.gyro_rad_s[k][0], in.gyro_rad_s[k][1], in.gyro_rad_s[k][2]);
    rates_[k] = in.rates_rad_s[k];
    present += r.missing != estimators::kMissingAll;
  }
  estimators::PoseFilterStatus s = estimators::PoseFilterStatus::kNotInitialized;
  const double time_s = in.time_s;
  if (!pose_->initialized()) {
    // Start once most modules answer with their IMU (the roll and pitch come from gravity).
    if (present * 4 >= n_ * 3) s = pose_->Initialize(time_s, readings_);
    if (s == estimators::PoseFilterStatus::kOk) last_good_update_s_ = time_s;
  } else {
    s = pose_->Step(time_s, readings_, in.use_rates ? std::span<const double>(rates_) : std::span<const double>{});
    if (s == estimators::PoseFilterStatus::kOk) last_good_update_s_ = time_s;
  }
  if (pose_->resets() != resets_seen_) {
    resets_seen_ = pose_->resets();
    last_reset_s_ = time_s;
  }
  EstimateView& v = view_;
  v.valid = pose_->initialized();
  v.time_s = time_s;
  if (!v.valid) {
    v.healthy = false;
    v.reason = "the pose filter has not started (too few modules with IMU data)";
  } else if (time_s - last_reset_s_ < options_.estimator_stale_s) {
    v.healthy = false;
    v.reason = "the pose filter diverged and was reset";
  } else if (time_s - last_good_update_s_ > options_.estimator_stale_s) {
    v.healthy = false;
    v.reason = "the pose filter has had no accepted update recently";
  } else {
    v.healthy = true;
    v.reason = "";
  }
  if (v.valid) {
    const Eigen::Matrix3d r = pose_->HeadOrientation();
    // Z-Y-X (yaw, pitch, roll) of the head in the world.
    v.roll_rad = std::atan2(r(2, 1), r(2, 2));
    v.pitch_rad = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
    v.yaw_rad = std::atan2(r(1, 0), r(0, 0));
    const Eigen::Quaterniond q(r);
    v.quaternion_wxyz = {q.w(), q.x(), q.y(), q.z()};
    v.outliers = pose_->last_outlier_count();
    const int rows = pose_->last_measurement_dimension();
    v.nis_per_row = rows > 0 ? pose_->last_nis() / rows : 0.0;
  }
  v.outliers_total = pose_->outliers_flagged();
  v.resets = pose_->resets();
  if (const estimators::PoseFilterResetEvent* r = pose_->last_reset()) v.last_reset = r->reason;
  ++v.steps;
  v.inputs_dropped = inputs_dropped_.load(std::memory_order_relaxed);
  estimate_.Write(v);
  return s;
}

void ControlCycle::EstimatorLoop() {
  EstimatorInput in;
  while (!estimator_stop_.load(std::memory_order_acquire)) {
    bool any = false;
    while (estimator_queue_->TryPop(&in)) {
      StepFilter(in);
      any = true;
    }
    // The cycle never signals (no system call on the control thread): poll at 1 kHz, well
    // above the filter's 50 Hz.
    if (!any) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

void ControlCycle::StartEstimatorThread() {
  if (!options_.estimator_thread || !pose_ || estimator_thread_.joinable()) return;
  estimator_stop_ = false;
  estimator_thread_ = StackThread(StackThread::kEstimatorStackBytes, [this] { EstimatorLoop(); });
}

void ControlCycle::StopEstimatorThread() {
  estimator_stop_ = true;
  if (estimator_thread_.joinable()) estimator_thread_.join();
}

ControlCycle::~ControlCycle() { StopEstimatorThread(); }

ControlCycleStatus ControlCycle::Step(double time_s, std::span<const drivers::JointFeedback> feedback,
                                      std::span<drivers::JointCommand> commands, const CycleInputs& inputs) noexcept {
  ControlCycleStatus st;
  const auto n = static_cast<std::size_t>(n_);
  if (feedback.size() != n || commands.size() != n) {
    st.supervisor = supervisor_.status();
    return st;
  }
  ApplyLiveSettings();
  for (std::size_t i = 0; i < n; ++i) {
    st.fresh_modules += feedback[i].fresh;
    if (Finite(feedback[i].position_rad)) measured_[i] = feedback[i].position_rad;
  }
  RunEstimator(time_s, feedback, &st);
  // The time since the last cycle, not the nominal period: after an overrun the loop skips
  // deadlines, and the gait's phase and the compliant controller must follow the time that
  // passed, as the EKF (which is stamped) does.
  double dt = last_step_s_ > 0 ? time_s - last_step_s_ : dt_s_;
  if (!(dt > 0) || dt > 0.1) dt = dt_s_;
  last_step_s_ = time_s;

  // Motion runs only while armed; anything else stops the gait (no implicit resume: a new
  // gait command is needed after a disarm, an e-stop or a fault).
  const bool armed = supervisor_.state() == LifecycleState::kArmed;
  if (!armed) {
    if (mode_ == MotionMode::kCompliant) StopCompliance();
    if (mode_ == MotionMode::kTorque) EndTorqueMotion();
    if (mode_ != MotionMode::kIdle) mode_ = MotionMode::kIdle;
    hold_valid_ = false;
    reset_pending_ = true;
    ramping_ = false;
    compliance_pending_ = false;
  }
  if (armed && mode_ == MotionMode::kGait && reset_pending_) {
    try {
      generator_.Reset(measured_);
    } catch (const std::exception&) {
    }
    reset_pending_ = false;
  }
  if (ramping_) {
    ramp_elapsed_s_ += dt;
    const double f = std::min(1.0, ramp_elapsed_s_ / ramp_s_);
    const gaits::GaitKind kind = gaits::KindOf(ramp_to_);
    gaits::GaitParameters g = ramp_to_;
    for (const gaits::ParameterRange& r : gaits::Ranges(kind)) {
      const auto a = gaits::GetParameter(ramp_from_, r.name), b = gaits::GetParameter(ramp_to_, r.name);
      if (a && b) gaits::SetParameter(g, r.name, *a + (*b - *a) * f);
    }
    gait_now_ = g;
    if (mode_ == MotionMode::kGait) {
      try {
        generator_.SetGait(g);
      } catch (const std::exception&) {
      }
    }
    if (f >= 1.0) ramping_ = false;
  }
  if (armed && compliance_pending_ && mode_ == MotionMode::kGait) {
    compliance_pending_ = false;
    StartCompliance(pending_compliance_);
  }

  switch (mode_) {
    case MotionMode::kIdle:
      if (!hold_valid_) CaptureHold(feedback);
      std::copy(hold_.begin(), hold_.end(), joints_.begin());
      break;
    case MotionMode::kGait: st.gait = generator_.Evaluate(dt, joints_).status; break;
    case MotionMode::kCompliant: {
      estimators::GaitMeasurement z;
      z.time_s = time_s;
      z.joint_angles_rad = measured_;
      estimators::GaitCommand gc;
      gc.rates_per_s = active_compliant_->commanded_rates_per_s();
      if (time_s > active_ekf_->time_s()) active_ekf_->Update(z, gc);
      gaits::CompliantInput in;
      in.estimate = active_ekf_->params();
      in.dt_s = dt;
      st.gait = active_compliant_->Update(in, joints_).status;
      WithHelixCommand(&gait_now_, active_compliant_->command());
      break;
    }
    case MotionMode::kReleased: break;
    case MotionMode::kTorque:
      if (std::isnan(torque_start_s_)) torque_start_s_ = time_s;
      // The measured angles (the last known where a module is missing, 0 before any).
      st.torque_motion = roll_ ? roll_->Update(measured_, setpoints_)
                               : sliding_->Update(time_s - torque_start_s_, measured_, setpoints_);
      break;
  }
  for (std::size_t i = 0; i < n; ++i) {
    drivers::JointCommand& c = commands[i];
    c = drivers::JointCommand{};
    if (mode_ == MotionMode::kReleased) {
      c.torque_Nm = 0.0f;
    } else if (mode_ == MotionMode::kTorque) {
      const gaits::JointSetpoint& sp = setpoints_[i];
      if (sp.has_position) c.position_rad = static_cast<float>(sp.position_rad);
      c.velocity_rad_s = static_cast<float>(sp.velocity_rad_s);
      c.torque_Nm = static_cast<float>(sp.torque_Nm);
    } else {
      c.position_rad = static_cast<float>(joints_[i]);
    }
  }
  st.mode = mode_;
  RunThermal(time_s, feedback);
  st.supervisor = supervisor_.Cycle(thermal_ ? std::span<const drivers::JointFeedback>(supervised_) : feedback,
                                    commands, inputs);
  // An e-stop or disarm in this very cycle: the supervisor's hold goes out now, so the position
  // gains must go with it, not a cycle later (the torque motion runs without a position loop).
  if (mode_ == MotionMode::kTorque && supervisor_.state() != LifecycleState::kArmed) EndTorqueMotion();
  ++cycles_;
  return st;
}

// The host thermal model on every fresh sample (current and board sensor); the supervisor sees
// the hotter of the module's own winding temperature and this estimate, and derates the
// commanded torque. Without the model the supervisor sees the feedback unchanged.
void ControlCycle::RunThermal(double time_s, std::span<const drivers::JointFeedback> feedback) noexcept {
  if (!thermal_) return;
  for (std::size_t i = 0; i < feedback.size(); ++i) {
    drivers::JointFeedback& f = supervised_[i];
    f = feedback[i];
    if (f.fresh && Finite(f.motor_current_A) && Finite(f.board_temperature_C)) {
      estimators::ThermalSample smp;
      smp.time_s = time_s;
      smp.current_A = f.motor_current_A;
      smp.sensor_C = f.board_temperature_C;
      thermal_->Update(i, smp);  // a refused sample (counted) leaves the last estimate
    }
    const estimators::ThermalEstimate& e = thermal_->estimate(i);
    if (!e.initialized) continue;
    const auto w = static_cast<float>(e.winding_C);
    if (!Finite(f.winding_temperature_C) || w > f.winding_temperature_C) f.winding_temperature_C = w;
    supervisor_.SetTorqueLimitScale(static_cast<int>(i), static_cast<float>(e.derating));
  }
}

void ControlCycle::FillSnapshot(std::span<const drivers::JointFeedback> feedback,
                                TelemetrySnapshot* s) const noexcept {
  s->time_s = 0;
  s->module_count = n_;
  s->expected_modules = n_;
  for (int i = 0; i < n_ && i < kMaxModules; ++i) {
    const auto& f = feedback[static_cast<std::size_t>(i)];
    TelemetrySnapshot::Module& m = s->modules[static_cast<std::size_t>(i)];
    const auto v = [](float x) { return std::isfinite(x) ? static_cast<double>(x) : 0.0; };
    m.present = !supervisor_.module_lost(i) && (f.fresh || f.missed_cycles < 3) && f.rx_ns != 0;
    m.position_rad = v(f.position_rad);
    m.velocity_rad_s = v(f.velocity_rad_s);
    m.torque_Nm = v(f.torque_Nm);
    m.current_A = v(f.motor_current_A);
    m.temperature_degC = v(f.board_temperature_C);
    m.winding_temperature_degC = v(f.winding_temperature_C);
    if (thermal_) {
      const estimators::ThermalEstimate& e = thermal_->estimate(static_cast<std::size_t>(i));
      if (e.initialized) {
        m.winding_estimate_degC = e.winding_C;
        m.derating = e.derating;
      }
    }
    m.faulted = (supervisor_.module_flags(i) & kModuleFaultLatched) != 0 || f.fault_flags != 0;
  }
  s->estimator_healthy = estimator_healthy_;
  const EstimateView& v = cycle_view_;
  s->estimate_valid = v.valid;
  if (v.valid) {
    s->roll_rad = v.roll_rad;
    s->pitch_rad = v.pitch_rad;
    s->yaw_rad = v.yaw_rad;
    s->outliers = v.outliers;
  }
  s->compliance_on = mode_ == MotionMode::kCompliant;
  s->gait_running = gait_running();
  const std::string_view tm = torque_motion();
  std::snprintf(s->torque_motion, sizeof s->torque_motion, "%.*s", static_cast<int>(tm.size()), tm.data());
  s->gait = gait_now_;
}

}  // namespace snake::daemon
