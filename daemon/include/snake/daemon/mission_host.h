#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "snake/daemon/seqlock.h"
#include "snake/daemon/spsc_queue.h"
#include "snake/gaits/gait_parameters.h"
#include "snake/scripting/host.h"
#include "snake/scripting/schema.h"

// Where a running mission meets the control thread. The control thread publishes a
// TelemetrySnapshot through a seqlock once per cycle; the mission thread reads it (one copy per
// interpreter tick, so a tick sees one consistent cycle) and sends ControlCommands through an
// SPSC queue. Every command is validated here, off the control thread, against the gaits
// library (names, units, ranges), so the control thread only applies values that are known good.
namespace snake::daemon {

inline constexpr int kMaxModules = 64;

/// Gaits the daemon's compliant controller has a model for: the helix gaits (rolling_helix,
/// pole_climbing) and pipe_crawl, all [gamma, A, nu] (control_cycle.cc).
bool HasCompliantModel(gaits::GaitKind kind);

/// What the control thread publishes each cycle (trivially copyable, for the seqlock).
struct TelemetrySnapshot {
  struct Module {
    double position_rad = 0, velocity_rad_s = 0, torque_Nm = 0, current_A = 0;
    double temperature_degC = 0, winding_temperature_degC = 0;
    double winding_estimate_degC = 0;  // the host thermal model's (0: none yet, or disabled)
    double derating = 1;               // its torque derating, [0, 1]
    bool present = false, faulted = false;
  };
  int64_t cycle = 0;
  double time_s = 0;
  int module_count = 0;
  int expected_modules = 0;
  std::array<Module, kMaxModules> modules{};
  bool estimate_valid = false;
  double roll_rad = 0, pitch_rad = 0, yaw_rad = 0;
  bool estimator_healthy = false;
  double outliers = 0;
  double bus_loss = 0;
  int bus_state = 0;  // index into the schema's bus.state values (ok, warning, passive, bus_off, lost)
  double loop_period_s = 0, loop_period_error_p99_s = 0, loop_overruns = 0;
  bool compliance_on = false;
  bool gait_running = false;
  gaits::GaitParameters gait = gaits::DefaultParameters(gaits::GaitKind::kSlithering);
  /// The sequence number of the last ControlCommand the control thread applied.
  uint64_t applied_command = 0;
  int lifecycle_state = 0;  // LifecycleState (supervisor.h)
  int motion_mode = 0;      // MotionMode (control_cycle.h)
  char torque_motion[24] = {};  // the Ch. 9 torque motion in force ("" when none)
  bool estopped = false;
};

/// What the mission thread asks of the control thread: already validated.
struct ControlCommand {
  enum class Kind : uint8_t { kGait, kSet, kComplianceOn, kComplianceOff, kMotion, kHold, kStop, kRelease, kGains, kLifetime };
  Kind kind = Kind::kStop;
  uint64_t sequence = 0;  // 1, 2, ... in the order the mission sent them
  gaits::GaitParameters gait = gaits::DefaultParameters(gaits::GaitKind::kSlithering);  // kGait; kSet: the target
  double over_s = 0.0;  // kSet: ramp time
  static constexpr int kMaxValues = 8;
  struct Name {
    char text[32] = {};
  };
  std::array<Name, kMaxValues> names{};  // kComplianceOn (rho per library parameter), kMotion, kGains
  std::array<double, kMaxValues> values{};
  int value_count = 0;
  char motion[24] = {};
  double value = 0.0;  // kLifetime: s
};

struct MissionHostOptions {
  /// log/mark lines and mission events, to the daemon's log (any thread but the control one).
  std::function<void(std::string_view kind, std::string_view text)> log;
  /// What the control thread can run. snaked's ControlCycle runs compliance only for gaits with
  /// a compliant model (HasCompliantModel) and no torque motions yet, and module gains only on
  /// a chain whose group I/O sends them (GroupIo::SupportsGains): it sets these false where it
  /// cannot, so such a command is refused here, with the reason, not dropped later.
  bool compliance_any_gait = true;
  bool torque_motions = true;
  bool module_gains = true;
  /// Why module gains are refused when module_gains is false ("" : a generic reason).
  std::string module_gains_refusal;
  /// The control rate: `lifetime` must be at least 3 periods (0: only [10 ms, 60 s]).
  double rate_hz = 0;
  /// The chain a torque motion is checked for (TorqueMotionProblem), as the control cycle
  /// will build it.
  int module_count = 16;
  bool head_joint_lateral = true;
  /// Asked before every motion command (gait, set, compliance, motion, gains): "" lets it
  /// through, anything else refuses it with that reason (snaked: the chain is not armed).
  std::function<std::string()> motion_refusal;
};

class MissionHost final : public scripting::CommandSink, public scripting::TelemetryView {
 public:
  /// `schema` must be daemon::MissionSchema() (the group and field indices are its).
  MissionHost(const scripting::Schema& schema, const SeqLock<TelemetrySnapshot>& telemetry,
              SpscQueue<ControlCommand>& commands, MissionHostOptions options = {});

  /// Takes this tick's snapshot: call before each Interpreter::Tick(). Until the control thread
  /// has applied every command sent, the gait the mission sees (for `set`, `compliance`,
  /// `gait.name`, `gait.<parameter>`) is the one it commanded, not the one still running.
  void Refresh();
  const TelemetrySnapshot& snapshot() const { return snapshot_; }

  scripting::SinkResult Submit(const scripting::Command& command) override;
  scripting::Reading Read(int group, int field, int index) const override;
  int Count(int group) const override;
  int CurrentGait() const override;
  scripting::Reading ReadGaitParameter(std::string_view parameter) const override;

 private:
  scripting::SinkResult Refuse(std::string reason);
  scripting::SinkResult Push(const ControlCommand& command);
  const scripting::ParameterSpec* GaitSpec(gaits::GaitKind kind, std::string_view parameter) const;

  const scripting::Schema& schema_;
  const SeqLock<TelemetrySnapshot>& telemetry_;
  SpscQueue<ControlCommand>& commands_;
  MissionHostOptions options_;
  TelemetrySnapshot snapshot_;
  std::string reason_;
  uint64_t sent_ = 0;          // sequence of the last command pushed
  bool gait_running_ = false;  // the gait as commanded (see Refresh())
  gaits::GaitParameters gait_ = gaits::DefaultParameters(gaits::GaitKind::kSlithering);
  bool commanded_view() const { return snapshot_.applied_command < sent_; }
  // The schema's group/field indices, resolved once.
  int module_group_ = -1, chain_group_ = -1, estimate_group_ = -1, bus_group_ = -1, loop_group_ = -1,
      compliance_group_ = -1;
};

}  // namespace snake::daemon
