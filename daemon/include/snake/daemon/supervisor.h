#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "snake/daemon/seqlock.h"
#include "snake/daemon/spsc_queue.h"
#include "snake/drivers/group_io.h"
#include "snaked/v1/config.pb.h"

// The safety supervisor (issue 8): the last stage of every control cycle, after the controller
// (and after the gait library's own joint-limit clamp, gaits/joint_limits.h) and before the
// commands are written to the modules. It enforces the configured joint position, velocity,
// torque and temperature limits with their strategies, the e-stop, module loss and the bus
// state, latches faults until an explicit Clear, stamps every command with its lifetime and
// withholds motion commands while the loop is unhealthy. The daemon's lifecycle
// (configure, discover, ready, armed, e-stopped, faulted, shutting down) lives here too.
//
// Threads: Cycle() runs on the control thread only and is real-time safe (no allocation, lock,
// throw or blocking call; every buffer is allocated in the constructor). RequestEStop() is
// async-signal-safe (one lock-free atomic operation) and may be called from a signal handler
// or any thread. The other Request*() calls are lock-free atomic stores from any non-RT
// thread; the next Cycle() performs them. Events go to a single-producer/single-consumer ring
// that one non-RT thread drains (PopEvent()).
namespace snake::daemon {

inline constexpr int kSupervisorMaxModules = 64;  // config.proto: a chain has 1..64 modules

enum class LimitStrategy : uint8_t { kClamp, kHold, kStop, kRelease };
enum class EStopAction : uint8_t { kHold, kRelease };
enum class ModuleLossPolicy : uint8_t { kDegrade, kStopChain };
/// The bus the chain is on, as the drivers' bus-state machine reports it (CAN error states;
/// other transports report kOk, or kBusOff when their link is down).
enum class BusState : uint8_t { kOk, kWarning, kPassive, kBusOff };

const char* ToString(LimitStrategy s);  // "CLAMP", "HOLD", "STOP", "RELEASE"
const char* ToString(EStopAction a);    // "HOLD", "RELEASE"
const char* ToString(ModuleLossPolicy p);
const char* ToString(BusState b);       // "ok", "warning", "passive", "bus_off"

struct SupervisorOptions {
  int module_count = 16;  // 1..64
  double rate_hz = 500;   // the control rate, [100, 1000]

  double min_position_rad = -1.5707963267948966;  // joint_position, within [-pi, pi], min < max
  double max_position_rad = 1.5707963267948966;
  LimitStrategy position_strategy = LimitStrategy::kClamp;
  double max_velocity_rad_s = 33.0 * 2.0 * 3.14159265358979323846 / 60.0;  // (0, 10]; 33 rpm
  LimitStrategy velocity_strategy = LimitStrategy::kClamp;
  double max_torque_Nm = 7;  // (0, 12]
  LimitStrategy torque_strategy = LimitStrategy::kClamp;
  double warn_temperature_C = 85;  // warning flag above this
  double max_temperature_C = 95;   // strategy above this, (warn, 100]
  LimitStrategy temperature_strategy = LimitStrategy::kStop;  // not kClamp

  EStopAction estop_action = EStopAction::kHold;
  /// Per-module overrides of estop_action (module index, action); each module at most once.
  std::vector<std::pair<int, EStopAction>> estop_overrides;

  /// Every command written expires this long after its cycle's deadline (the modules'
  /// watchdog). [10 ms, 60 s] and at least 3 control periods.
  int64_t command_lifetime_ns = 250'000'000;
  ModuleLossPolicy module_loss = ModuleLossPolicy::kStopChain;
  int module_loss_cycles = 10;  // 1..1000

  /// Capacity of the event ring (events beyond it are counted in events_dropped).
  int event_capacity = 1024;
};

/// The limits a reload may change while the loop runs (config.cc's live safety fields; the
/// reload plan lets only tightening through).
struct SupervisorLimits {
  double min_position_rad = 0;
  double max_position_rad = 0;
  double max_velocity_rad_s = 0;
  double max_torque_Nm = 0;
  double warn_temperature_C = 0;
  double max_temperature_C = 0;
  ModuleLossPolicy module_loss = ModuleLossPolicy::kStopChain;
  int module_loss_cycles = 10;
};
SupervisorLimits LimitsOf(const SupervisorOptions& options);

/// One chain of the snake as the configuration names it. The chains, in order, make one snake
/// (the first holds the head): chain k's module m is the snake's module m plus the modules of
/// the chains before k.
struct ChainExtent {
  std::string name;
  int modules = 0;
};

/// The snake's options from the validated configuration's safety section: module_count is the
/// chains' modules together, and each estop_override's (chain, module) becomes its snake index.
/// An override naming no chain of `chains` is an error. @throws std::invalid_argument as Validate.
SupervisorOptions FromConfig(const snaked::v1::Safety& safety, double rate_hz, const std::vector<ChainExtent>& chains);

/// @throws std::invalid_argument naming the first bad field and its valid range, e.g.
/// "SupervisorOptions::max_velocity_rad_s = 0 is outside (0, 10]".
void Validate(const SupervisorOptions& options);

// ---------------------------------------------------------------------------------------------
// The lifecycle

enum class LifecycleState : uint8_t {
  kConfiguring,   // building everything (all allocation happens here)
  kDiscovering,   // discovering and numbering the chain
  kReady,         // disarmed: nothing moves, no command is written
  kArmed,         // running: the controller's commands go out (through the limits)
  kEStopped,      // e-stop engaged: every module gets its e-stop action
  kFaulted,       // a latched fault: the chain holds until Clear()
  kShuttingDown,
};
const char* ToString(LifecycleState s);  // "configuring", "discovering", "ready", "armed", ...

/// What arming depends on that the supervisor does not see itself. Views: the text must
/// outlive the call.
struct ArmConditions {
  /// Empty when discovery agrees with the accepted manifest; otherwise what differs
  /// ("module 3: serial 1234 where the manifest has 1240").
  std::string_view discovery_mismatch;
  /// A module that reports a fault: its index and fault_flags (bit c-1 per fault code c).
  int faulted_module = -1;
  uint32_t fault_flags = 0;
  bool estimator_healthy = true;
  std::string_view estimator_reason;  // why not
  bool loop_may_arm = true;
  std::string_view loop_reason;  // ControlLoop::MayArm's text
  /// A module alone with a latched limit or loss (the supervisor fills this in): its index
  /// and what ("joint_position (HOLD)", "lost").
  int latched_module = -1;
  std::string_view latched_what;
};

/// The daemon's state machine, pure and single-threaded (the supervisor owns one and touches
/// it only on the control thread). Every transition goes to the observer, if any. Real-time
/// safe: the refusal text is formatted into a fixed buffer.
class Lifecycle {
 public:
  using Observer = void (*)(void* context, LifecycleState from, LifecycleState to) noexcept;
  void set_observer(Observer observer, void* context) {
    observer_ = observer;
    observer_context_ = context;
  }

  LifecycleState state() const { return state_; }
  bool fault_latched() const { return fault_latched_; }
  bool estop_engaged() const { return estop_; }

  /// kConfiguring -> kDiscovering. False in any other state.
  bool ConfigureDone() noexcept;
  /// kDiscovering -> kReady (kEStopped if an e-stop arrived meanwhile, kFaulted if a fault
  /// latched). False in any other state.
  bool DiscoveryDone() noexcept;
  /// kReady -> kArmed when nothing stands against it. Returns "" when armed, otherwise the
  /// refusal ("cannot arm: ..."), valid until the next call. Checked in this order: the state
  /// (a latched fault awaiting clear, an engaged e-stop, not ready), the discovery, a faulted
  /// module, a module's latched limit or loss, the estimator, the loop.
  std::string_view TryArm(const ArmConditions& conditions) noexcept;
  /// kArmed -> kReady. False in any other state.
  bool Disarm() noexcept;
  /// Engages the e-stop: kReady, kArmed, kFaulted -> kEStopped (remembered while configuring
  /// or discovering). Idempotent.
  void EStop() noexcept;
  /// kEStopped -> kReady, or kFaulted when a fault is latched. Never re-arms.
  bool ReleaseEStop() noexcept;
  /// Latches a fault (the first one's module and name are kept for the refusal text; `what`
  /// must be a static string): kReady, kArmed -> kFaulted; in kEStopped it waits for the release.
  void Fault(int module, const char* what) noexcept;
  /// Clears the latched fault: kFaulted -> kReady. Never re-arms.
  bool Clear() noexcept;
  /// Any state -> kShuttingDown.
  void Shutdown() noexcept;

 private:
  void Go(LifecycleState to) noexcept;
  LifecycleState state_ = LifecycleState::kConfiguring;
  bool fault_latched_ = false;
  bool estop_ = false;
  int fault_module_ = -1;
  const char* fault_what_ = "";
  std::array<char, 192> reason_{};
  Observer observer_ = nullptr;
  void* observer_context_ = nullptr;
};

// ---------------------------------------------------------------------------------------------
// The supervisor

/// What a limit concerns.
enum class SafetyLimit : uint8_t { kNone, kPosition, kVelocity, kTorque, kTemperature };
const char* ToString(SafetyLimit l);  // "joint_position", "joint_velocity", "joint_torque", "temperature"

enum class SupervisorEventKind : uint8_t {
  kStateChange,         // code: the new LifecycleState, value: the old one
  kLimitClamped,        // a command clamped (rising edge); code: SafetyLimit, value: the commanded value
  kLimitTripped,        // a non-CLAMP limit acted; code: SafetyLimit, value: the offending value
  kLimitExceededMeasured,  // a CLAMP limit's measurement out of range (rising edge); code, value
  kTemperatureWarning,  // above warn_c (rising edge); value: degC
  kModuleFault,         // fault_flags latched (not command_expired); code: the first new fault code, value: the flags
  kCommandExpired,      // the module's lifetime watchdog fired (rising edge)
  kModuleLost,          // missed module_loss_cycles cycles; value: missed cycles
  kBusState,            // the bus state changed; code: BusState
  kEStop,               // engaged
  kEStopReleased,
  kCleared,             // module -1: all
  kArmRefused,          // an arm request was refused in the cycle (status().reason says why)
  kLoopUnhealthy,       // motion commands withheld (rising edge)
  kLoopHealthy,
};
const char* ToString(SupervisorEventKind k);

struct SupervisorEvent {
  int64_t time_ns = 0;  // the cycle's deadline
  SupervisorEventKind kind = SupervisorEventKind::kStateChange;
  int16_t module = -1;  // -1: the chain
  uint16_t code = 0;
  float value = 0;
};

struct CycleInputs {
  int64_t deadline_ns = 0;  // this cycle's deadline (ControlLoop's deadline_ns)
  bool loop_healthy = true; // false: motion commands are withheld (their lifetimes not extended)
  BusState bus = BusState::kOk;
  /// TelemetryLog::stats().events_overflowed: events were lost, so the record of what the
  /// robot did is incomplete. Latches a chain fault (the chain holds) until ClearAll.
  bool telemetry_events_overflowed = false;
};

/// Per-module flags (bits) the estimator and the controller read: data of a module with
/// kModuleLost is missing, and its command is not sent.
enum ModuleSafetyFlag : uint16_t {
  kModuleOk = 0,
  kModuleLost = 1 << 0,            // missing for module_loss_cycles (latched until Clear)
  kModuleHeld = 1 << 1,            // commanded a position hold (any cause)
  kModuleReleased = 1 << 2,        // commanded zero torque (any cause)
  kModuleFaultLatched = 1 << 3,    // fault_flags seen (latched until Clear)
  kModuleLimitLatched = 1 << 4,    // a HOLD/STOP/RELEASE limit tripped (latched until Clear)
  kModuleClamped = 1 << 5,         // a command was clamped this cycle
  kModuleTemperatureWarning = 1 << 6,  // above warn_c this cycle
  kModuleNotCommanded = 1 << 7,    // nothing was written this cycle (expires_ns = 0)
};

struct SupervisorStatus {
  LifecycleState state = LifecycleState::kConfiguring;
  bool armed = false;
  bool estopped = false;
  /// A latched chain-wide condition (STOP, STOP_CHAIN loss, a fault, bus off). The hold is
  /// written when it began while armed; a chain that was disarmed stays unpowered.
  bool chain_held = false;
  bool loop_healthy = true;
  bool motion_withheld = false; // the loop is unhealthy: the controller's commands were dropped
  BusState bus = BusState::kOk;
  int degraded_modules = 0;     // lost, held or released alone while the rest runs
  int lost_modules = 0;
  int latched_faults = 0;       // modules with a latched fault, tripped limit or STOP_CHAIN loss (+1 each for bus off and telemetry overflow)
  int temperature_warnings = 0;
  uint64_t lost_mask = 0;       // bit i: module i
  uint64_t fault_mask = 0;
  uint64_t held_mask = 0;
  uint64_t released_mask = 0;
  /// Modules to send a clear-fault request to this cycle (Clear() was consumed).
  uint64_t clear_fault_mask = 0;
  uint64_t cycles = 0;
  uint64_t events_dropped = 0;  // the ring was full
  /// The first reason since the last Clear / arm ("module 3: temperature 96.2 degC above
  /// 95 degC (STOP)"), or the latest arm refusal; empty when there is none.
  std::array<char, 160> reason{};
  std::string_view reason_text() const { return std::string_view(reason.data()); }
};

class Supervisor {
 public:
  /// Setup (allocates). @throws std::invalid_argument as Validate(). Starts in kConfiguring.
  explicit Supervisor(const SupervisorOptions& options);
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  const SupervisorOptions& options() const { return options_; }
  /// A mission's `lifetime`: the commands written from the next cycle on expire this long after
  /// their deadline, clamped into [10 ms, 60 s] and at least 3 control periods (MissionHost
  /// refuses values outside that first). Control thread; real-time safe.
  void set_command_lifetime_ns(int64_t lifetime_ns) noexcept;
  /// The host thermal model's derating of one module, in [0, 1] (estimators::ThermalEstimator,
  /// spec 8.4): commanded torques are clamped to scale * max_torque_Nm, whatever the torque
  /// strategy (a warm module is limited, not stopped); the measured torque and the strategy
  /// still apply at the full limit. Real-time safe; out-of-range values are clamped.
  void SetTorqueLimitScale(int module, float scale) noexcept;
  /// A reload's limits, checked from this cycle on (a module past a tightened limit meets its
  /// strategy then). False, and nothing changes, when they are outside Validate()'s ranges.
  /// Control thread; real-time safe.
  bool SetLimits(const SupervisorLimits& limits) noexcept;
  float torque_limit_scale(int module) const { return modules_[static_cast<size_t>(module)].torque_scale; }

  // ---- setup thread, before the loop runs (or the control thread) ----
  bool ConfigureDone() noexcept { return lifecycle_.ConfigureDone(); }
  bool DiscoveryDone() noexcept { return lifecycle_.DiscoveryDone(); }

  // ---- any thread ----
  /// Async-signal-safe: one lock-free atomic increment. The next Cycle() engages the e-stop and
  /// gives every module its e-stop action in that same cycle.
  void RequestEStop() noexcept { estop_requests_.fetch_add(1, std::memory_order_release); }
  /// The next Cycle() releases the e-stop: kReady (or kFaulted with a latched fault), never
  /// armed. An e-stop requested in the same cycle wins.
  void ReleaseEStop() noexcept { release_request_.store(true, std::memory_order_release); }
  /// The next Cycle() clears module `module`'s latched fault, tripped limit and loss (or every
  /// module's and the chain's with ClearAll). A condition still present latches again at once.
  void RequestClear(int module) noexcept;
  void RequestClearAll() noexcept { clear_all_.store(true, std::memory_order_release); }
  /// Checks `conditions` on the calling thread: returns their refusal text ("cannot arm: ...")
  /// or "" after requesting the arm, which the next Cycle() performs unless its own state
  /// refuses (a latched fault, a faulted module, the e-stop, not ready): then the event
  /// kArmRefused and status().reason say why.
  std::string RequestArm(const ArmConditions& conditions);
  void RequestDisarm() noexcept { disarm_request_.store(true, std::memory_order_release); }
  void RequestShutdown() noexcept { shutdown_request_.store(true, std::memory_order_release); }

  // ---- control thread ----
  /// Applied every control cycle after the controller and before the commands are written.
  /// `feedback` is this cycle's (GroupIo::Cycle's output), `commands` the controller's, both
  /// module_count long; `commands` is rewritten in place. Real-time safe.
  SupervisorStatus Cycle(std::span<const drivers::JointFeedback> feedback,
                         std::span<drivers::JointCommand> commands, const CycleInputs& in) noexcept;
  /// The last cycle's status, for any thread (status line, telemetry, the CLI). Never blocks
  /// the cycle (a seqlock the cycle writes at its end).
  SupervisorStatus published_status() const { return published_.Read(); }
  /// The last cycle's status and per-module flags (ModuleSafetyFlag bits); control thread.
  const SupervisorStatus& status() const { return status_; }
  uint16_t module_flags(int module) const { return modules_[static_cast<size_t>(module)].flags; }
  bool module_lost(int module) const { return (module_flags(module) & kModuleLost) != 0; }
  LifecycleState state() const { return lifecycle_.state(); }
  /// The lifecycle, for tests and setup code on the control thread.
  Lifecycle& lifecycle() { return lifecycle_; }

  // ---- the one thread that drains the events ----
  bool PopEvent(SupervisorEvent* out) noexcept { return events_.TryPop(out); }

 private:
  struct ModuleState {
    uint16_t flags = 0;
    uint8_t clamp_edges = 0;     // SafetyLimit bits clamped last cycle (event edges)
    uint8_t measured_edges = 0;  // SafetyLimit bits measured out of range last cycle
    bool lost = false;
    bool fault_latched = false;
    uint32_t fault_flags = 0;    // latched
    bool expired_seen = false;
    bool warn_seen = false;
    // A tripped non-CLAMP limit: kHold/kRelease for the module; kStop holds the chain.
    bool limit_latched = false;
    LimitStrategy limit_action = LimitStrategy::kHold;
    bool stop_chain = false;     // this module's latch holds the whole chain
    float hold_position_rad = drivers::kNotCommanded;  // captured when the module's hold began
    float chain_hold_position_rad = drivers::kNotCommanded;
    float estop_position_rad = drivers::kNotCommanded;
    EStopAction estop_action = EStopAction::kHold;
    float torque_scale = 1.0f;  // thermal derating of the commanded torque limit
  };

  static void OnTransition(void* self, LifecycleState from, LifecycleState to) noexcept;
  void Emit(SupervisorEventKind kind, int module, uint16_t code, float value) noexcept;
  void SetReason(const char* text) noexcept;
  void ConsumeRequests(std::span<const drivers::JointFeedback> feedback) noexcept;
  void ClearModule(int i) noexcept;
  void Trip(int i, SafetyLimit limit, LimitStrategy strategy, float value, float bound,
            const drivers::JointFeedback& fb) noexcept;
  void LatchFault(int i, uint32_t flags) noexcept;
  void LatchLoss(int i, uint32_t missed) noexcept;
  void CheckLimits(int i, const drivers::JointFeedback& fb, drivers::JointCommand* cmd, bool check_command) noexcept;
  bool ChainHeld() const noexcept;

  SupervisorOptions options_;
  Lifecycle lifecycle_;
  std::vector<ModuleState> modules_;
  SpscQueue<SupervisorEvent> events_;
  SupervisorStatus status_;
  SeqLock<SupervisorStatus> published_;
  int64_t now_ns_ = 0;
  bool chain_was_held_ = false;
  bool hold_chain_ = false;  // the chain's hold is written (it began while armed)
  bool bus_off_latched_ = false;
  bool telemetry_latched_ = false;
  BusState last_bus_ = BusState::kOk;
  bool last_loop_healthy_ = true;
  bool reason_set_ = false;
  uint64_t seen_estop_requests_ = 0;

  static_assert(std::atomic<uint64_t>::is_always_lock_free, "RequestEStop must be lock-free");
  static_assert(std::atomic<bool>::is_always_lock_free, "requests must be lock-free");
  std::atomic<uint64_t> estop_requests_{0};
  std::atomic<bool> release_request_{false};
  std::atomic<uint64_t> clear_mask_{0};
  std::atomic<bool> clear_all_{false};
  std::atomic<bool> arm_request_{false};
  std::atomic<bool> disarm_request_{false};
  std::atomic<bool> shutdown_request_{false};
};

}  // namespace snake::daemon
