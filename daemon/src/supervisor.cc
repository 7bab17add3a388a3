#include "snake/daemon/supervisor.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "snake/protocol/fault_codes.h"

namespace snake::daemon {
namespace {

// Appends to a fixed, always NUL-terminated buffer; truncates silently. Real-time safe
// (std::to_chars does not allocate).
class Text {
 public:
  Text(char* buffer, std::size_t size) : buffer_(buffer), size_(size) { buffer_[0] = '\0'; }
  Text& operator<<(std::string_view s) {
    const std::size_t n = std::min(s.size(), size_ - 1 - length_);
    std::memcpy(buffer_ + length_, s.data(), n);
    length_ += n;
    buffer_[length_] = '\0';
    return *this;
  }
  Text& operator<<(const char* s) { return *this << std::string_view(s); }
  Text& operator<<(int v) {
    char tmp[24];
    const auto r = std::to_chars(tmp, tmp + sizeof tmp, v);
    return *this << std::string_view(tmp, static_cast<std::size_t>(r.ptr - tmp));
  }
  Text& Fixed(float v, int precision) { return Fixed(static_cast<double>(v), precision); }
  Text& Fixed(double v, int precision) {
    char tmp[48];
    const auto r = std::to_chars(tmp, tmp + sizeof tmp, v, std::chars_format::fixed, precision);
    if (r.ec != std::errc()) return *this << "?";
    return *this << std::string_view(tmp, static_cast<std::size_t>(r.ptr - tmp));
  }

 private:
  char* buffer_;
  std::size_t size_;
  std::size_t length_ = 0;
};

uint8_t Bit(SafetyLimit l) { return static_cast<uint8_t>(1u << static_cast<unsigned>(l)); }

bool Present(float v) { return !std::isnan(v); }

// An expired command is the modules' watchdog doing its job (after a disarm, or while motion is
// withheld), not a fault that stops the motor (vcan_sim's firmware and faults.proto agree); it
// is reported (kCommandExpired), never latched.
constexpr uint32_t kExpiredBit = protocol::FaultMaskBit(protocol::FaultCode::kCommandExpired);
uint32_t HardFaults(uint32_t flags) { return flags & ~kExpiredBit; }

// The first fault code set in `flags` (bit c-1 per code c).
protocol::FaultCode FirstFault(uint32_t flags) {
  for (unsigned c = 1; c < protocol::kFirstLimitCode; ++c) {
    if ((flags & (1u << (c - 1))) != 0) return static_cast<protocol::FaultCode>(c);
  }
  return protocol::FaultCode::kNone;
}

const char* FaultText(uint32_t flags) {
  const protocol::FaultCode c = FirstFault(flags);
  // FaultName returns views of string literals (NUL-terminated).
  return c == protocol::FaultCode::kNone ? "unknown_fault" : protocol::FaultName(c).data();
}

LimitStrategy FromProto(snaked::v1::LimitStrategy s, LimitStrategy fallback) {
  switch (s) {
    case snaked::v1::CLAMP: return LimitStrategy::kClamp;
    case snaked::v1::HOLD: return LimitStrategy::kHold;
    case snaked::v1::STOP: return LimitStrategy::kStop;
    case snaked::v1::RELEASE: return LimitStrategy::kRelease;
    default: return fallback;
  }
}

EStopAction FromProto(snaked::v1::EStopAction a) {
  return a == snaked::v1::ESTOP_RELEASE ? EStopAction::kRelease : EStopAction::kHold;
}

std::string Num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

[[noreturn]] void Bad(const std::string& field, double value, const std::string& range) {
  throw std::invalid_argument("SupervisorOptions::" + field + " = " + Num(value) + " is outside " + range);
}

// The commands the supervisor writes itself.
drivers::JointCommand HoldCommand(float position_rad) {
  drivers::JointCommand c;
  // Every loop set explicitly: the modules keep setpoints that a command leaves out.
  c.position_rad = position_rad;
  c.velocity_rad_s = 0.0f;
  c.torque_Nm = 0.0f;
  c.feedforward_torque_Nm = 0.0f;
  return c;
}

drivers::JointCommand ReleaseCommand() {
  drivers::JointCommand c;
  c.torque_Nm = 0.0f;
  c.feedforward_torque_Nm = 0.0f;
  return c;
}

bool Commanded(const drivers::JointCommand& c) {
  return Present(c.position_rad) || Present(c.velocity_rad_s) || Present(c.torque_Nm) ||
         Present(c.feedforward_torque_Nm);
}

}  // namespace

const char* ToString(LimitStrategy s) {
  switch (s) {
    case LimitStrategy::kClamp: return "CLAMP";
    case LimitStrategy::kHold: return "HOLD";
    case LimitStrategy::kStop: return "STOP";
    case LimitStrategy::kRelease: return "RELEASE";
  }
  return "?";
}

const char* ToString(EStopAction a) { return a == EStopAction::kHold ? "HOLD" : "RELEASE"; }

const char* ToString(ModuleLossPolicy p) { return p == ModuleLossPolicy::kDegrade ? "DEGRADE" : "STOP_CHAIN"; }

const char* ToString(BusState b) {
  switch (b) {
    case BusState::kOk: return "ok";
    case BusState::kWarning: return "warning";
    case BusState::kPassive: return "passive";
    case BusState::kBusOff: return "bus_off";
  }
  return "?";
}

const char* ToString(LifecycleState s) {
  switch (s) {
    case LifecycleState::kConfiguring: return "configuring";
    case LifecycleState::kDiscovering: return "discovering";
    case LifecycleState::kReady: return "ready";
    case LifecycleState::kArmed: return "armed";
    case LifecycleState::kEStopped: return "estopped";
    case LifecycleState::kFaulted: return "faulted";
    case LifecycleState::kShuttingDown: return "shutting_down";
  }
  return "?";
}

const char* ToString(SafetyLimit l) {
  switch (l) {
    case SafetyLimit::kNone: return "none";
    case SafetyLimit::kPosition: return "joint_position";
    case SafetyLimit::kVelocity: return "joint_velocity";
    case SafetyLimit::kTorque: return "joint_torque";
    case SafetyLimit::kTemperature: return "temperature";
  }
  return "?";
}

const char* ToString(SupervisorEventKind k) {
  switch (k) {
    case SupervisorEventKind::kStateChange: return "state_change";
    case SupervisorEventKind::kLimitClamped: return "limit_clamped";
    case SupervisorEventKind::kLimitTripped: return "limit_tripped";
    case SupervisorEventKind::kLimitExceededMeasured: return "limit_exceeded_measured";
    case SupervisorEventKind::kTemperatureWarning: return "temperature_warning";
    case SupervisorEventKind::kModuleFault: return "module_fault";
    case SupervisorEventKind::kCommandExpired: return "command_expired";
    case SupervisorEventKind::kModuleLost: return "module_lost";
    case SupervisorEventKind::kBusState: return "bus_state";
    case SupervisorEventKind::kEStop: return "estop";
    case SupervisorEventKind::kEStopReleased: return "estop_released";
    case SupervisorEventKind::kCleared: return "cleared";
    case SupervisorEventKind::kArmRefused: return "arm_refused";
    case SupervisorEventKind::kLoopUnhealthy: return "loop_unhealthy";
    case SupervisorEventKind::kLoopHealthy: return "loop_healthy";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------
// Options

void Validate(const SupervisorOptions& o) {
  if (o.module_count < 1 || o.module_count > kSupervisorMaxModules)
    Bad("module_count", o.module_count, "[1, 64]");
  if (!(o.rate_hz >= 100 && o.rate_hz <= 1000)) Bad("rate_hz", o.rate_hz, "[100, 1000]");
  const double pi = std::numbers::pi;
  if (!(o.min_position_rad >= -pi && o.min_position_rad <= pi)) Bad("min_position_rad", o.min_position_rad, "[-pi, pi]");
  if (!(o.max_position_rad >= -pi && o.max_position_rad <= pi)) Bad("max_position_rad", o.max_position_rad, "[-pi, pi]");
  if (!(o.min_position_rad < o.max_position_rad)) {
    throw std::invalid_argument("SupervisorOptions::min_position_rad = " + Num(o.min_position_rad) +
                                " is not below max_position_rad = " + Num(o.max_position_rad));
  }
  if (!(o.max_velocity_rad_s > 0 && o.max_velocity_rad_s <= 10)) Bad("max_velocity_rad_s", o.max_velocity_rad_s, "(0, 10]");
  if (!(o.max_torque_Nm > 0 && o.max_torque_Nm <= 12)) Bad("max_torque_Nm", o.max_torque_Nm, "(0, 12]");
  if (!(o.max_temperature_C > 0 && o.max_temperature_C <= 100)) Bad("max_temperature_C", o.max_temperature_C, "(0, 100]");
  if (!(o.warn_temperature_C >= 0 && o.warn_temperature_C < o.max_temperature_C)) {
    throw std::invalid_argument("SupervisorOptions::warn_temperature_C = " + Num(o.warn_temperature_C) +
                                " is outside [0, max_temperature_C = " + Num(o.max_temperature_C) + ")");
  }
  if (o.temperature_strategy == LimitStrategy::kClamp) {
    throw std::invalid_argument(
        "SupervisorOptions::temperature_strategy = CLAMP does not apply to a temperature; use HOLD, STOP or RELEASE");
  }
  const int64_t period_ns = static_cast<int64_t>(std::llround(1e9 / o.rate_hz));
  if (o.command_lifetime_ns < 10'000'000 || o.command_lifetime_ns > 60'000'000'000) {
    throw std::invalid_argument("SupervisorOptions::command_lifetime_ns = " + std::to_string(o.command_lifetime_ns) +
                                " is outside [1e7, 6e10] (10 ms .. 60 s)");
  }
  if (o.command_lifetime_ns < 3 * period_ns) {
    throw std::invalid_argument("SupervisorOptions::command_lifetime_ns = " + std::to_string(o.command_lifetime_ns) +
                                " is shorter than 3 control periods (" + std::to_string(3 * period_ns) + " ns)");
  }
  if (o.module_loss_cycles < 1 || o.module_loss_cycles > 1000) Bad("module_loss_cycles", o.module_loss_cycles, "[1, 1000]");
  if (o.event_capacity < 1 || o.event_capacity > 1'000'000) Bad("event_capacity", o.event_capacity, "[1, 1000000]");
  std::vector<bool> seen(static_cast<std::size_t>(o.module_count), false);
  for (std::size_t k = 0; k < o.estop_overrides.size(); ++k) {
    const int m = o.estop_overrides[k].first;
    const std::string field = "estop_overrides[" + std::to_string(k) + "].module";
    if (m < 0 || m >= o.module_count) Bad(field, m, "[0, " + std::to_string(o.module_count - 1) + "]");
    if (seen[static_cast<std::size_t>(m)]) {
      throw std::invalid_argument("SupervisorOptions::" + field + " = " + std::to_string(m) + " is overridden twice");
    }
    seen[static_cast<std::size_t>(m)] = true;
  }
}

SupervisorOptions FromConfig(const snaked::v1::Safety& s, double rate_hz, const std::vector<ChainExtent>& chains) {
  SupervisorOptions o;
  o.module_count = 0;
  for (const ChainExtent& c : chains) o.module_count += c.modules;
  o.rate_hz = rate_hz;
  if (s.joint_position().has_min_rad()) o.min_position_rad = s.joint_position().min_rad();
  if (s.joint_position().has_max_rad()) o.max_position_rad = s.joint_position().max_rad();
  o.position_strategy = FromProto(s.joint_position().strategy(), LimitStrategy::kClamp);
  if (s.joint_velocity().has_max_rad_s()) o.max_velocity_rad_s = s.joint_velocity().max_rad_s();
  o.velocity_strategy = FromProto(s.joint_velocity().strategy(), LimitStrategy::kClamp);
  if (s.joint_torque().has_max_nm()) o.max_torque_Nm = s.joint_torque().max_nm();
  o.torque_strategy = FromProto(s.joint_torque().strategy(), LimitStrategy::kClamp);
  if (s.temperature().has_warn_c()) o.warn_temperature_C = s.temperature().warn_c();
  if (s.temperature().has_max_c()) o.max_temperature_C = s.temperature().max_c();
  o.temperature_strategy = FromProto(s.temperature().strategy(), LimitStrategy::kStop);
  o.estop_action = FromProto(s.estop_action());
  for (const auto& ov : s.estop_overrides()) {
    int offset = 0;
    const ChainExtent* chain = nullptr;
    for (const ChainExtent& c : chains) {
      if (c.name == ov.chain()) {
        chain = &c;
        break;
      }
      offset += c.modules;
    }
    if (chain == nullptr) throw std::invalid_argument("safety.estop_overrides: '" + ov.chain() + "' is not a chain");
    if (static_cast<int>(ov.module()) >= chain->modules) {
      throw std::invalid_argument("safety.estop_overrides: module " + std::to_string(ov.module()) + " is not in chain '" +
                                  ov.chain() + "' (" + std::to_string(chain->modules) + " modules)");
    }
    o.estop_overrides.emplace_back(offset + static_cast<int>(ov.module()), FromProto(ov.action()));
  }
  if (s.has_command_lifetime_ms()) o.command_lifetime_ns = static_cast<int64_t>(s.command_lifetime_ms()) * 1'000'000;
  o.module_loss = s.module_loss() == snaked::v1::DEGRADE ? ModuleLossPolicy::kDegrade : ModuleLossPolicy::kStopChain;
  if (s.has_module_loss_cycles()) o.module_loss_cycles = static_cast<int>(s.module_loss_cycles());
  Validate(o);
  return o;
}

// ---------------------------------------------------------------------------------------------
// Lifecycle

void Lifecycle::Go(LifecycleState to) noexcept {
  const LifecycleState from = state_;
  if (from == to) return;
  state_ = to;
  if (observer_ != nullptr) observer_(observer_context_, from, to);
}

bool Lifecycle::ConfigureDone() noexcept {
  if (state_ != LifecycleState::kConfiguring) return false;
  Go(LifecycleState::kDiscovering);
  return true;
}

bool Lifecycle::DiscoveryDone() noexcept {
  if (state_ != LifecycleState::kDiscovering) return false;
  Go(estop_ ? LifecycleState::kEStopped : fault_latched_ ? LifecycleState::kFaulted : LifecycleState::kReady);
  return true;
}

std::string_view Lifecycle::TryArm(const ArmConditions& c) noexcept {
  Text t(reason_.data(), reason_.size());
  t << "cannot arm: ";
  switch (state_) {
    case LifecycleState::kReady: break;
    case LifecycleState::kFaulted:
      t << "a latched fault awaits clear (";
      if (fault_module_ >= 0) {
        t << "module " << fault_module_ << ": ";
      } else {
        t << "chain: ";
      }
      t << fault_what_ << ")";
      return {reason_.data()};
    case LifecycleState::kEStopped:
      t << "the e-stop is engaged (release it, then arm)";
      return {reason_.data()};
    case LifecycleState::kArmed:
      t << "already armed";
      return {reason_.data()};
    default:
      t << "the daemon is " << ToString(state_) << ", not ready";
      return {reason_.data()};
  }
  if (!c.discovery_mismatch.empty()) {
    t << "discovery disagrees with the manifest: " << c.discovery_mismatch;
  } else if (c.faulted_module >= 0 && c.fault_flags != 0) {
    t << "module " << c.faulted_module << " reports a fault:";
    const char* sep = " ";
    for (unsigned code = 1; code < protocol::kFirstLimitCode; ++code) {
      if ((c.fault_flags & (1u << (code - 1))) == 0) continue;
      const auto fc = static_cast<protocol::FaultCode>(code);
      t << sep << (protocol::IsKnownFaultCode(code) ? protocol::FaultName(fc) : std::string_view("unknown_fault"));
      sep = ", ";
    }
  } else if (c.latched_module >= 0) {
    t << "module " << c.latched_module << " has a latched " << c.latched_what << "; clear it first";
  } else if (!c.estimator_healthy) {
    t << "the estimator is unhealthy: " << (c.estimator_reason.empty() ? "no reason given" : c.estimator_reason);
  } else if (!c.loop_may_arm) {
    t << "the loop lacks real time: " << (c.loop_reason.empty() ? "no reason given" : c.loop_reason);
  } else {
    reason_[0] = '\0';
    Go(LifecycleState::kArmed);
    return {};
  }
  return {reason_.data()};
}

bool Lifecycle::Disarm() noexcept {
  if (state_ != LifecycleState::kArmed) return false;
  Go(LifecycleState::kReady);
  return true;
}

void Lifecycle::EStop() noexcept {
  estop_ = true;
  if (state_ == LifecycleState::kReady || state_ == LifecycleState::kArmed || state_ == LifecycleState::kFaulted) {
    Go(LifecycleState::kEStopped);
  }
}

bool Lifecycle::ReleaseEStop() noexcept {
  if (!estop_) return false;
  estop_ = false;
  if (state_ == LifecycleState::kEStopped) Go(fault_latched_ ? LifecycleState::kFaulted : LifecycleState::kReady);
  return true;
}

void Lifecycle::Fault(int module, const char* what) noexcept {
  if (!fault_latched_) {
    fault_module_ = module;
    fault_what_ = what;
  }
  fault_latched_ = true;
  if (state_ == LifecycleState::kReady || state_ == LifecycleState::kArmed) Go(LifecycleState::kFaulted);
}

bool Lifecycle::Clear() noexcept {
  const bool was = fault_latched_;
  fault_latched_ = false;
  fault_module_ = -1;
  fault_what_ = "";
  if (state_ == LifecycleState::kFaulted) Go(LifecycleState::kReady);
  return was;
}

void Lifecycle::Shutdown() noexcept { Go(LifecycleState::kShuttingDown); }

// ---------------------------------------------------------------------------------------------
// Supervisor

Supervisor::Supervisor(const SupervisorOptions& options)
    : options_((Validate(options), options)),
      modules_(static_cast<std::size_t>(options.module_count)),
      events_(static_cast<std::size_t>(options.event_capacity)) {
  for (auto& m : modules_) m.estop_action = options_.estop_action;
  for (const auto& [module, action] : options_.estop_overrides) modules_[static_cast<std::size_t>(module)].estop_action = action;
  lifecycle_.set_observer(&Supervisor::OnTransition, this);
}

void Supervisor::OnTransition(void* self, LifecycleState from, LifecycleState to) noexcept {
  static_cast<Supervisor*>(self)->Emit(SupervisorEventKind::kStateChange, -1, static_cast<uint16_t>(to),
                                       static_cast<float>(from));
}

void Supervisor::Emit(SupervisorEventKind kind, int module, uint16_t code, float value) noexcept {
  SupervisorEvent e;
  e.time_ns = now_ns_;
  e.kind = kind;
  e.module = static_cast<int16_t>(module);
  e.code = code;
  e.value = value;
  if (!events_.TryPush(e)) ++status_.events_dropped;
}

void Supervisor::SetReason(const char* text) noexcept {
  if (reason_set_) return;
  Text t(status_.reason.data(), status_.reason.size());
  t << text;
  reason_set_ = true;
}

void Supervisor::RequestClear(int module) noexcept {
  if (module < 0 || module >= options_.module_count) return;
  clear_mask_.fetch_or(uint64_t{1} << module, std::memory_order_release);
}

std::string Supervisor::RequestArm(const ArmConditions& conditions) {
  // The caller's conditions, checked with the lifecycle's words on a scratch lifecycle in kReady
  // (the real state is the control thread's; the cycle checks it).
  Lifecycle scratch;
  scratch.ConfigureDone();
  scratch.DiscoveryDone();
  const std::string_view why = scratch.TryArm(conditions);
  if (!why.empty()) return std::string(why);
  arm_request_.store(true, std::memory_order_release);
  return {};
}

void Supervisor::ClearModule(int i) noexcept {
  ModuleState& m = modules_[static_cast<std::size_t>(i)];
  m.lost = false;
  m.fault_latched = false;
  m.fault_flags = 0;
  m.limit_latched = false;
  m.stop_chain = false;
  m.expired_seen = false;
  m.hold_position_rad = drivers::kNotCommanded;
  status_.clear_fault_mask |= uint64_t{1} << i;
}

bool Supervisor::ChainHeld() const noexcept {
  if (bus_off_latched_ || telemetry_latched_) return true;
  for (const ModuleState& m : modules_) {
    if (m.fault_latched || m.stop_chain) return true;
  }
  return false;
}

void Supervisor::ConsumeRequests(std::span<const drivers::JointFeedback> feedback) noexcept {
  if (shutdown_request_.exchange(false, std::memory_order_acq_rel)) lifecycle_.Shutdown();

  // Clear first, so that a condition still present latches again in this very cycle.
  const bool clear_all = clear_all_.exchange(false, std::memory_order_acq_rel);
  const uint64_t clear_mask = clear_mask_.exchange(0, std::memory_order_acq_rel);
  if (clear_all || clear_mask != 0) {
    for (int i = 0; i < options_.module_count; ++i) {
      if (clear_all || (clear_mask & (uint64_t{1} << i)) != 0) {
        ClearModule(i);
        if (!clear_all) Emit(SupervisorEventKind::kCleared, i, 0, 0);
      }
    }
    if (clear_all) {
      bus_off_latched_ = false;
      telemetry_latched_ = false;
      Emit(SupervisorEventKind::kCleared, -1, 0, 0);
    }
    if (!ChainHeld()) {
      lifecycle_.Clear();
      reason_set_ = false;
      status_.reason[0] = '\0';
    }
  }

  if (release_request_.exchange(false, std::memory_order_acq_rel)) {
    if (lifecycle_.ReleaseEStop()) Emit(SupervisorEventKind::kEStopReleased, -1, 0, 0);
  }
  const uint64_t estops = estop_requests_.load(std::memory_order_acquire);
  if (estops != seen_estop_requests_) {
    seen_estop_requests_ = estops;
    const bool was = lifecycle_.estop_engaged();
    lifecycle_.EStop();
    if (!was) {
      Emit(SupervisorEventKind::kEStop, -1, 0, 0);
      // Each module holds where it is now (the last measured position).
      for (std::size_t i = 0; i < modules_.size(); ++i) modules_[i].estop_position_rad = feedback[i].position_rad;
    }
  }

  if (disarm_request_.exchange(false, std::memory_order_acq_rel)) lifecycle_.Disarm();
  if (arm_request_.exchange(false, std::memory_order_acq_rel)) {
    ArmConditions own;
    char what[48];
    for (int i = 0; i < options_.module_count; ++i) {
      const auto& fb = feedback[static_cast<std::size_t>(i)];
      const ModuleState& m = modules_[static_cast<std::size_t>(i)];
      if (fb.fresh && HardFaults(fb.fault_flags) != 0 && own.faulted_module < 0) {
        own.faulted_module = i;
        own.fault_flags = HardFaults(fb.fault_flags);
      }
      if ((m.lost || m.limit_latched) && own.latched_module < 0) {
        own.latched_module = i;
        Text t(what, sizeof what);
        if (m.lost) {
          t << "loss";
        } else {
          t << "limit (" << ToString(m.limit_action) << ")";
        }
        own.latched_what = std::string_view(what);
      }
    }
    const std::string_view why = lifecycle_.TryArm(own);
    if (!why.empty()) {
      Emit(SupervisorEventKind::kArmRefused, -1, static_cast<uint16_t>(lifecycle_.state()), 0);
      Text t(status_.reason.data(), status_.reason.size());
      t << why;
      reason_set_ = true;
    } else {
      reason_set_ = false;
      status_.reason[0] = '\0';
    }
  }
}

void Supervisor::LatchFault(int i, uint32_t flags) noexcept {
  ModuleState& m = modules_[static_cast<std::size_t>(i)];
  const uint32_t fresh_bits = flags & ~m.fault_flags;
  if (fresh_bits == 0) return;
  m.fault_latched = true;
  m.fault_flags |= flags;
  Emit(SupervisorEventKind::kModuleFault, i, static_cast<uint16_t>(FirstFault(fresh_bits)), static_cast<float>(flags));
  char text[96];
  Text t(text, sizeof text);
  t << "module " << i << ": fault " << FaultText(fresh_bits) << " (the chain holds until clear)";
  SetReason(text);
  lifecycle_.Fault(i, FaultText(fresh_bits));
}

void Supervisor::LatchLoss(int i, uint32_t missed) noexcept {
  ModuleState& m = modules_[static_cast<std::size_t>(i)];
  if (m.lost) return;
  m.lost = true;
  Emit(SupervisorEventKind::kModuleLost, i, static_cast<uint16_t>(options_.module_loss), static_cast<float>(missed));
  char text[112];
  Text t(text, sizeof text);
  t << "module " << i << ": lost (no feedback for " << static_cast<int>(missed) << " cycles; "
    << ToString(options_.module_loss) << ")";
  SetReason(text);
  if (options_.module_loss == ModuleLossPolicy::kStopChain) {
    m.stop_chain = true;
    lifecycle_.Fault(i, "module_lost");
  }
}

void Supervisor::Trip(int i, SafetyLimit limit, LimitStrategy strategy, float value, float bound,
                      const drivers::JointFeedback& fb) noexcept {
  ModuleState& m = modules_[static_cast<std::size_t>(i)];
  const bool first = !m.limit_latched;
  if (first) {
    m.limit_latched = true;
    m.limit_action = strategy;
    m.hold_position_rad = fb.position_rad;
  } else if (strategy == LimitStrategy::kStop || (strategy == LimitStrategy::kRelease && m.limit_action == LimitStrategy::kHold)) {
    m.limit_action = strategy;  // the stronger action wins
  } else {
    return;
  }
  Emit(SupervisorEventKind::kLimitTripped, i, static_cast<uint16_t>(limit), value);
  char text[160];
  Text t(text, sizeof text);
  t << "module " << i << ": " << ToString(limit) << " ";
  switch (limit) {
    case SafetyLimit::kPosition:
      t.Fixed(value, 3) << " rad outside [";
      t.Fixed(options_.min_position_rad, 3) << ", ";
      t.Fixed(options_.max_position_rad, 3) << "]";
      break;
    case SafetyLimit::kVelocity: t.Fixed(value, 3) << " rad/s above "; t.Fixed(bound, 3); break;
    case SafetyLimit::kTorque: t.Fixed(value, 3) << " Nm above "; t.Fixed(bound, 3); break;
    case SafetyLimit::kTemperature: t.Fixed(value, 1) << " degC above "; t.Fixed(bound, 1) << " degC"; break;
    case SafetyLimit::kNone: break;
  }
  t << " (" << ToString(strategy) << ")";
  SetReason(text);
  if (strategy == LimitStrategy::kStop) {
    m.stop_chain = true;
    lifecycle_.Fault(i, ToString(limit));
  }
}

void Supervisor::SetTorqueLimitScale(int module, float scale) noexcept {
  if (module < 0 || module >= static_cast<int>(modules_.size())) return;
  modules_[static_cast<std::size_t>(module)].torque_scale = std::isfinite(scale) ? std::clamp(scale, 0.0f, 1.0f) : 0.0f;
}

void Supervisor::CheckLimits(int i, const drivers::JointFeedback& fb, drivers::JointCommand* cmd,
                             bool check_command) noexcept {
  ModuleState& m = modules_[static_cast<std::size_t>(i)];
  // Disarmed, the controller's commands are dropped anyway: only the measurements count.
  drivers::JointCommand ignored;
  if (!check_command) cmd = &ignored;
  uint8_t clamped = 0;
  uint8_t measured = 0;
  const auto lo = static_cast<float>(options_.min_position_rad);
  const auto hi = static_cast<float>(options_.max_position_rad);
  const auto vmax = static_cast<float>(options_.max_velocity_rad_s);
  const auto tmax = static_cast<float>(options_.max_torque_Nm);

  // Position.
  {
    const LimitStrategy s = options_.position_strategy;
    if (Present(cmd->position_rad) && (cmd->position_rad < lo || cmd->position_rad > hi)) {
      if (s == LimitStrategy::kClamp) {
        clamped |= Bit(SafetyLimit::kPosition);
        if ((m.clamp_edges & Bit(SafetyLimit::kPosition)) == 0)
          Emit(SupervisorEventKind::kLimitClamped, i, static_cast<uint16_t>(SafetyLimit::kPosition), cmd->position_rad);
        cmd->position_rad = std::clamp(cmd->position_rad, lo, hi);
      } else {
        Trip(i, SafetyLimit::kPosition, s, cmd->position_rad, hi, fb);
      }
    }
    if (fb.fresh && Present(fb.position_rad) && (fb.position_rad < lo || fb.position_rad > hi)) {
      if (s == LimitStrategy::kClamp) {
        measured |= Bit(SafetyLimit::kPosition);
      } else {
        Trip(i, SafetyLimit::kPosition, s, fb.position_rad, hi, fb);
      }
    }
  }
  // Velocity.
  {
    const LimitStrategy s = options_.velocity_strategy;
    if (Present(cmd->velocity_rad_s) && std::abs(cmd->velocity_rad_s) > vmax) {
      if (s == LimitStrategy::kClamp) {
        clamped |= Bit(SafetyLimit::kVelocity);
        if ((m.clamp_edges & Bit(SafetyLimit::kVelocity)) == 0)
          Emit(SupervisorEventKind::kLimitClamped, i, static_cast<uint16_t>(SafetyLimit::kVelocity), cmd->velocity_rad_s);
        cmd->velocity_rad_s = std::clamp(cmd->velocity_rad_s, -vmax, vmax);
      } else {
        Trip(i, SafetyLimit::kVelocity, s, cmd->velocity_rad_s, vmax, fb);
      }
    }
    if (fb.fresh && Present(fb.velocity_rad_s) && std::abs(fb.velocity_rad_s) > vmax) {
      if (s == LimitStrategy::kClamp) {
        measured |= Bit(SafetyLimit::kVelocity);
      } else {
        Trip(i, SafetyLimit::kVelocity, s, fb.velocity_rad_s, vmax, fb);
      }
    }
  }
  // Thermal derating first: a clamp to the derated limit, below the full one.
  if (m.torque_scale < 1.0f) {
    const float td = tmax * m.torque_scale;
    if (Present(cmd->torque_Nm) && std::abs(cmd->torque_Nm) > td) cmd->torque_Nm = std::clamp(cmd->torque_Nm, -td, td);
    if (Present(cmd->feedforward_torque_Nm)) {
      const float tau = Present(cmd->torque_Nm) ? cmd->torque_Nm : 0.0f;
      cmd->feedforward_torque_Nm = std::clamp(tau + cmd->feedforward_torque_Nm, -td, td) - tau;
    }
  }
  // Torque: tau_d and the sum tau_d + feed-forward are each within +-max.
  {
    const LimitStrategy s = options_.torque_strategy;
    const float tau = Present(cmd->torque_Nm) ? cmd->torque_Nm : 0.0f;
    const float ff = Present(cmd->feedforward_torque_Nm) ? cmd->feedforward_torque_Nm : 0.0f;
    const bool any = Present(cmd->torque_Nm) || Present(cmd->feedforward_torque_Nm);
    if (any && (std::abs(tau) > tmax || std::abs(tau + ff) > tmax)) {
      if (s == LimitStrategy::kClamp) {
        clamped |= Bit(SafetyLimit::kTorque);
        if ((m.clamp_edges & Bit(SafetyLimit::kTorque)) == 0)
          Emit(SupervisorEventKind::kLimitClamped, i, static_cast<uint16_t>(SafetyLimit::kTorque), tau + ff);
        const float tau_c = std::clamp(tau, -tmax, tmax);
        if (Present(cmd->torque_Nm)) cmd->torque_Nm = tau_c;
        if (Present(cmd->feedforward_torque_Nm)) {
          cmd->feedforward_torque_Nm = std::clamp(tau_c + ff, -tmax, tmax) - tau_c;
        }
      } else {
        Trip(i, SafetyLimit::kTorque, s, std::abs(tau) > tmax ? tau : tau + ff, tmax, fb);
      }
    }
    if (fb.fresh && Present(fb.torque_Nm) && std::abs(fb.torque_Nm) > tmax) {
      if (s == LimitStrategy::kClamp) {
        measured |= Bit(SafetyLimit::kTorque);
      } else {
        Trip(i, SafetyLimit::kTorque, s, fb.torque_Nm, tmax, fb);
      }
    }
  }
  for (SafetyLimit l : {SafetyLimit::kPosition, SafetyLimit::kVelocity, SafetyLimit::kTorque}) {
    if ((measured & Bit(l)) != 0 && (m.measured_edges & Bit(l)) == 0) {
      const float v = l == SafetyLimit::kPosition ? fb.position_rad : l == SafetyLimit::kVelocity ? fb.velocity_rad_s : fb.torque_Nm;
      Emit(SupervisorEventKind::kLimitExceededMeasured, i, static_cast<uint16_t>(l), v);
    }
  }
  m.clamp_edges = clamped;
  m.measured_edges = measured;
  if (clamped != 0) m.flags |= kModuleClamped;
}

namespace {

// The fields SupervisorLimits shares with SupervisorOptions, copied either way.
template <class From, class To>
void CopyLimits(const From& f, To* t) noexcept {
  t->min_position_rad = f.min_position_rad;
  t->max_position_rad = f.max_position_rad;
  t->max_velocity_rad_s = f.max_velocity_rad_s;
  t->max_torque_Nm = f.max_torque_Nm;
  t->warn_temperature_C = f.warn_temperature_C;
  t->max_temperature_C = f.max_temperature_C;
  t->module_loss = f.module_loss;
  t->module_loss_cycles = f.module_loss_cycles;
}

}  // namespace

SupervisorLimits LimitsOf(const SupervisorOptions& o) {
  SupervisorLimits l;
  CopyLimits(o, &l);
  return l;
}

bool Supervisor::SetLimits(const SupervisorLimits& l) noexcept {
  // Validate()'s ranges, without its messages (they allocate): the reload checked them first.
  const double pi = std::numbers::pi;
  const bool ok = l.min_position_rad >= -pi && l.max_position_rad <= pi && l.min_position_rad < l.max_position_rad &&
                  l.max_velocity_rad_s > 0 && l.max_velocity_rad_s <= 10 && l.max_torque_Nm > 0 &&
                  l.max_torque_Nm <= 12 && l.max_temperature_C > 0 && l.max_temperature_C <= 100 &&
                  l.warn_temperature_C >= 0 && l.warn_temperature_C < l.max_temperature_C &&
                  l.module_loss_cycles >= 1 && l.module_loss_cycles <= 1000;
  if (!ok) return false;
  CopyLimits(l, &options_);
  return true;
}

void Supervisor::set_command_lifetime_ns(int64_t lifetime_ns) noexcept {
  const auto period_ns = static_cast<int64_t>(1e9 / options_.rate_hz);
  options_.command_lifetime_ns = std::clamp<int64_t>(lifetime_ns, std::max<int64_t>(10'000'000, 3 * period_ns),
                                                     60'000'000'000);
}

SupervisorStatus Supervisor::Cycle(std::span<const drivers::JointFeedback> feedback,
                                   std::span<drivers::JointCommand> commands, const CycleInputs& in) noexcept {
  const std::size_t n = modules_.size();
  now_ns_ = in.deadline_ns;
  status_.clear_fault_mask = 0;
  if (feedback.size() < n || commands.size() < n) {
    // A wiring error of the caller: write nothing (the modules' lifetimes run out).
    for (auto& c : commands) c = drivers::JointCommand{};
    SetReason("supervisor: feedback or commands shorter than module_count; nothing written");
    ++status_.cycles;
    published_.Write(status_);
    return status_;
  }

  ConsumeRequests(feedback);
  const bool armed_at_start = lifecycle_.state() == LifecycleState::kArmed;

  // The bus.
  if (in.bus != last_bus_) {
    Emit(SupervisorEventKind::kBusState, -1, static_cast<uint16_t>(in.bus), static_cast<float>(last_bus_));
    last_bus_ = in.bus;
  }
  const bool bus_off = in.bus == BusState::kBusOff;

  for (std::size_t k = 0; k < n; ++k) {
    const int i = static_cast<int>(k);
    ModuleState& m = modules_[k];
    const drivers::JointFeedback& fb = feedback[k];
    m.flags = 0;

    // Loss: module_loss_cycles consecutive cycles without feedback, or the bus is off.
    const uint32_t loss_cycles = static_cast<uint32_t>(options_.module_loss_cycles);
    if (!fb.fresh && (fb.missed_cycles >= loss_cycles || bus_off)) LatchLoss(i, fb.missed_cycles);

    if (fb.fresh) {
      // Faults latch; nothing resumes when the module's flags go away.
      if (HardFaults(fb.fault_flags) != 0) LatchFault(i, HardFaults(fb.fault_flags));
      const bool expired = fb.command_expired || (fb.fault_flags & kExpiredBit) != 0;
      if (expired && !m.expired_seen) Emit(SupervisorEventKind::kCommandExpired, i, 0, 0);
      m.expired_seen = expired;

      // Temperature: the hotter of the winding and the board.
      float temp = fb.winding_temperature_C;
      if (!Present(temp) || (Present(fb.board_temperature_C) && fb.board_temperature_C > temp)) temp = fb.board_temperature_C;
      if (Present(temp)) {
        const bool warn = temp > static_cast<float>(options_.warn_temperature_C);
        if (warn) m.flags |= kModuleTemperatureWarning;
        if (warn && !m.warn_seen) Emit(SupervisorEventKind::kTemperatureWarning, i, 0, temp);
        m.warn_seen = warn;
        if (temp > static_cast<float>(options_.max_temperature_C)) {
          Trip(i, SafetyLimit::kTemperature, options_.temperature_strategy, temp,
               static_cast<float>(options_.max_temperature_C), fb);
        }
      }
    }
    CheckLimits(i, fb, &commands[k], armed_at_start);
  }
  if (bus_off && !bus_off_latched_ && options_.module_loss == ModuleLossPolicy::kStopChain) {
    bus_off_latched_ = true;
    SetReason("the bus is off (STOP_CHAIN)");
    lifecycle_.Fault(-1, "bus_off");
  }

  if (in.telemetry_events_overflowed && !telemetry_latched_) {
    telemetry_latched_ = true;
    SetReason("the telemetry log refused events (events_overflowed); the chain holds until clear");
    lifecycle_.Fault(-1, "telemetry_events_overflowed");
  }

  // The chain's hold begins: every module holds where it is now.
  const bool chain_held = ChainHeld();
  if (chain_held && !chain_was_held_) {
    for (std::size_t k = 0; k < n; ++k) modules_[k].chain_hold_position_rad = feedback[k].position_rad;
    // A chain that was not moving (disarmed, e-stopped) is not started holding by a fault.
    hold_chain_ = armed_at_start;
  }
  if (!chain_held) hold_chain_ = false;
  chain_was_held_ = chain_held;

  if (in.loop_healthy != last_loop_healthy_) {
    Emit(in.loop_healthy ? SupervisorEventKind::kLoopHealthy : SupervisorEventKind::kLoopUnhealthy, -1, 0, 0);
    last_loop_healthy_ = in.loop_healthy;
  }

  // The commands, by precedence: the e-stop, a lost module (nothing), the chain's hold, the
  // module's own latched limit, the controller's command (clamped above). Motion (the
  // controller's commands) is written only while armed and the loop is healthy.
  const LifecycleState state = lifecycle_.state();
  const bool estopped = state == LifecycleState::kEStopped;
  const bool armed = state == LifecycleState::kArmed;
  const bool faulted = state == LifecycleState::kFaulted;
  // Holds and releases are written while armed, or faulted from armed (the chain was moving).
  const bool powered = armed || (faulted && hold_chain_);
  const int64_t expires = in.deadline_ns + options_.command_lifetime_ns;
  SupervisorStatus& st = status_;
  st.lost_mask = st.fault_mask = st.held_mask = st.released_mask = 0;
  st.lost_modules = st.degraded_modules = st.latched_faults = st.temperature_warnings = 0;
  for (std::size_t k = 0; k < n; ++k) {
    ModuleState& m = modules_[k];
    drivers::JointCommand& cmd = commands[k];
    const uint64_t bit = uint64_t{1} << k;
    enum class Wrote { kController, kHold, kRelease, kNothing } wrote = Wrote::kController;
    if (estopped) {
      const float p = Present(m.estop_position_rad) ? m.estop_position_rad : feedback[k].position_rad;
      wrote = m.estop_action == EStopAction::kHold && Present(p) ? Wrote::kHold : Wrote::kRelease;
      cmd = wrote == Wrote::kHold ? HoldCommand(p) : ReleaseCommand();
    } else if (m.lost && options_.module_loss == ModuleLossPolicy::kDegrade) {
      wrote = Wrote::kNothing;
    } else if (powered && chain_held) {
      const float p = Present(m.chain_hold_position_rad) ? m.chain_hold_position_rad : feedback[k].position_rad;
      wrote = Present(p) ? Wrote::kHold : Wrote::kNothing;
      if (wrote == Wrote::kHold) cmd = HoldCommand(p);
    } else if (powered && m.limit_latched) {
      const float p = Present(m.hold_position_rad) ? m.hold_position_rad : feedback[k].position_rad;
      wrote = m.limit_action == LimitStrategy::kRelease ? Wrote::kRelease : Present(p) ? Wrote::kHold : Wrote::kNothing;
      if (wrote == Wrote::kRelease) cmd = ReleaseCommand();
      if (wrote == Wrote::kHold) cmd = HoldCommand(p);
    } else if (!armed || !in.loop_healthy) {
      wrote = Wrote::kNothing;
    }
    if (wrote == Wrote::kNothing) cmd = drivers::JointCommand{};
    if (Commanded(cmd)) {
      cmd.expires_ns = expires;
      if (wrote == Wrote::kRelease) {
        m.flags |= kModuleReleased;
        st.released_mask |= bit;
      } else if (wrote == Wrote::kHold) {
        m.flags |= kModuleHeld;
        st.held_mask |= bit;
      }
    } else {
      cmd.expires_ns = 0;
      m.flags |= kModuleNotCommanded;
    }
    if (m.lost) {
      m.flags |= kModuleLost;
      st.lost_mask |= bit;
      ++st.lost_modules;
    }
    if (m.fault_latched) {
      m.flags |= kModuleFaultLatched;
      st.fault_mask |= bit;
    }
    if (m.limit_latched) m.flags |= kModuleLimitLatched;
    if (m.fault_latched || m.limit_latched || (m.lost && options_.module_loss == ModuleLossPolicy::kStopChain)) {
      ++st.latched_faults;
    }
    if (!chain_held && (m.limit_latched || (m.lost && options_.module_loss == ModuleLossPolicy::kDegrade))) {
      ++st.degraded_modules;
    }
    if ((m.flags & kModuleTemperatureWarning) != 0) ++st.temperature_warnings;
  }
  if (bus_off_latched_) ++st.latched_faults;
  if (telemetry_latched_) ++st.latched_faults;
  st.state = state;
  st.armed = armed;
  st.estopped = estopped;
  st.chain_held = chain_held;
  st.loop_healthy = in.loop_healthy;
  st.motion_withheld = armed && !in.loop_healthy;
  st.bus = in.bus;
  ++st.cycles;
  published_.Write(st);
  return st;
}

}  // namespace snake::daemon
