#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string_view>
#include <thread>
#include <vector>

#include "snake/common/stack_thread.h"
#include "snake/daemon/mission_host.h"
#include "snake/daemon/supervisor.h"
#include "snake/drivers/group_io.h"
#include "snake/estimators/gait_parameter_ekf.h"
#include "snake/estimators/pose_filter.h"
#include "snake/estimators/thermal.h"
#include "snake/gaits/compliant_controller.h"
#include "snake/gaits/gait_generator.h"
#include "snake/gaits/low_impedance.h"
#include "snaked/v1/config.pb.h"

// The computation of one control cycle of one chain, between the group I/O's feedback and the
// commands it writes (issue 8: "read feedback, estimate, run the gait or controller and the
// safety limits, then write commands"):
//
//   feedback -> pose filter (every estimator_divider-th cycle) -> gait generator, or the
//   compliant controller with its gait-parameter EKF -> thermal model -> Supervisor::Cycle
//   -> commands
//
// Everything is allocated in the constructor; Apply() and Step() are real-time safe (no
// allocation, lock, throw or blocking call; tests/daemon/control_cycle_test.cc runs them under
// a malloc guard). Control thread only, apart from the constructor.
namespace snake::daemon {

struct ControlCycleOptions {
  int module_count = 16;
  double rate_hz = 500;
  gaits::GaitGeneratorOptions gait;  // joint_count is set to module_count
  gaits::GaitParameters initial_gait = gaits::DefaultParameters(gaits::GaitKind::kSerpenoid);
  SupervisorOptions safety;          // module_count and rate_hz are set from the above
  bool estimator_enabled = true;
  estimators::PoseFilterOptions pose;  // module counts are set from module_count
  int estimator_divider = 1;           // the pose filter runs every N-th cycle
  /// The estimator counts as unhealthy when its last accepted update is older than this, or a
  /// divergence reset happened within it.
  double estimator_stale_s = 0.5;
  /// Run the pose filter on a thread of its own (StartEstimatorThread()): the cycle hands it
  /// each divider-th cycle's readings through an SPSC queue and uses its latest estimate from a
  /// seqlock, so a filter step (0.35 ms for 16 modules, 1.6 ms for 32) never lengthens a
  /// cycle. false: the cycle steps the filter itself (tests in simulated time).
  bool estimator_thread = false;
  /// The host thermal model (config estimator.thermal_model): num_modules, warn_C and max_C are
  /// set from module_count and the safety temperature limits.
  bool thermal_enabled = true;
  estimators::ThermalOptions thermal;
  /// The module gains position gaits run with (config gaits.module_*): sent again when a torque
  /// motion ends; a mission's `gains` replaces the position loop's.
  drivers::GainsRequest position_gains{5.0f, 0.0f, 0.5f};
};

/// The pose estimate as the cycle uses and publishes it (trivially copyable, for the seqlock).
struct EstimateView {
  bool valid = false;  // the filter has started
  bool healthy = false;
  const char* reason = "not started";  // a static string: why not healthy ("" when healthy)
  double time_s = 0;
  double roll_rad = 0, pitch_rad = 0, yaw_rad = 0;
  std::array<double, 4> quaternion_wxyz{1, 0, 0, 0};  // the head in the world
  int outliers = 0;        // of the last update
  double nis_per_row = 0;  // the last update's NIS over its measurement rows (~1 when consistent)
  long outliers_total = 0;
  long resets = 0;
  estimators::PoseFilterStatus last_reset = estimators::PoseFilterStatus::kOk;  // the reason of the last one
  uint64_t steps = 0;
  uint64_t inputs_dropped = 0;  // threaded: readings the estimator thread had no room for
};

/// The snake's options from a validated configuration (control, estimator, gaits, safety):
/// every chain, in order, is one segment of it (module_count is all their modules).
/// @throws std::invalid_argument as the libraries' Validate().
ControlCycleOptions ControlCycleOptionsFromConfig(const snaked::v1::DaemonConfig& config);

/// What the gait in force is doing.
enum class MotionMode : uint8_t {
  kIdle,       // no gait: the chain holds the posture it was last commanded (or is unpowered)
  kGait,       // the gait generator runs
  kCompliant,  // the compliant controller runs the gait, with the gait-parameter EKF
  kReleased,   // zero torque
  kTorque,     // a Ch. 9 torque motion (roll_in_shape, sliding) commands joint torques
};
std::string_view ToString(MotionMode mode);

/// What a reload changes in the running cycle (the reload plan's live fields that reach the
/// control thread): the supervisor's limits (and the thermal model's derating levels with the
/// temperature limits), the gaits' joint speed limit and the estimator's rate divider. Trivially copyable (a SeqLock).
struct LiveSettings {
  SupervisorLimits limits;
  int estimator_divider = 1;
  double gait_max_joint_velocity_rad_s = 1;  // the generator's and the compliant controllers'
};
/// From a validated configuration. @throws std::invalid_argument as FromConfig.
LiveSettings LiveSettingsFromConfig(const snaked::v1::DaemonConfig& config);

struct ControlCycleStatus {
  SupervisorStatus supervisor;
  MotionMode mode = MotionMode::kIdle;
  gaits::GaitStatus gait = gaits::GaitStatus::kOk;
  estimators::PoseFilterStatus estimator = estimators::PoseFilterStatus::kNotInitialized;
  bool estimator_ran = false;
  int fresh_modules = 0;
  gaits::LowImpedanceStatus torque_motion = gaits::LowImpedanceStatus::kOk;  // kTorque
};

class ControlCycle {
 public:
  /// Setup: allocates everything. @throws std::invalid_argument for bad options.
  explicit ControlCycle(const ControlCycleOptions& options);
  ~ControlCycle();
  ControlCycle(const ControlCycle&) = delete;
  ControlCycle& operator=(const ControlCycle&) = delete;

  const ControlCycleOptions& options() const { return options_; }
  Supervisor& supervisor() { return supervisor_; }
  const Supervisor& supervisor() const { return supervisor_; }

  /// Applies a command validated by MissionHost (or the CLI through it). Real-time safe.
  /// Returns false, with reason(), when it cannot apply now (e.g. compliance for a gait
  /// without a compliant model); nothing changed then.
  bool Apply(const ControlCommand& command) noexcept;
  std::string_view reason() const { return std::string_view(reason_.data()); }

  /// One cycle at `time_s` (the cycle's deadline on the daemon's clock) with this cycle's
  /// feedback; writes module_count commands. Real-time safe.
  ControlCycleStatus Step(double time_s, std::span<const drivers::JointFeedback> feedback,
                          std::span<drivers::JointCommand> commands, const CycleInputs& inputs) noexcept;

  /// The published view of this cycle (everything but the loop statistics and applied_command,
  /// which the caller fills in). Real-time safe.
  void FillSnapshot(std::span<const drivers::JointFeedback> feedback, TelemetrySnapshot* snapshot) const noexcept;

  /// Why the estimator is not healthy ("" when it is), for ArmConditions.
  bool estimator_healthy() const { return estimator_healthy_; }
  std::string_view estimator_reason() const { return std::string_view(estimator_reason_.load(std::memory_order_relaxed)); }
  /// The latest estimate (the cycle's view; any thread may call it).
  EstimateView estimate() const { return estimate_.Read(); }
  /// The copy this cycle used (control thread only; no seqlock read).
  const EstimateView& cycle_estimate() const { return cycle_view_; }
  /// With options.estimator_thread: starts the filter's thread (setup, after construction).
  void StartEstimatorThread();
  void StopEstimatorThread();
  /// Module gains a mission asked for (kGains), once: true and `out` set when there are new
  /// ones for the group I/O to send (GroupIo::SetGains). Real-time safe.
  bool TakeGains(drivers::GainsRequest* out) noexcept;
  /// A reload's settings, from one thread that is not the control thread (the daemon's main
  /// thread): the next Step() applies them. Returns their generation; live_settings_applied()
  /// reaches it once applied, live_settings_refused() counts sets out of range (none applied).
  uint64_t RequestLiveSettings(const LiveSettings& settings) noexcept;
  uint64_t live_settings_applied() const { return live_applied_.load(std::memory_order_acquire); }
  uint64_t live_settings_refused() const { return live_refused_.load(std::memory_order_acquire); }
  MotionMode mode() const { return mode_; }
  /// The torque motion in force ("" unless kTorque): "roll_in_shape" or "sliding".
  std::string_view torque_motion() const;
  /// The gait as published (the ramp's value; the generator low-passes toward it).
  const gaits::GaitParameters& gait() const { return gait_now_; }
  bool gait_running() const { return mode_ == MotionMode::kGait || mode_ == MotionMode::kCompliant; }
  /// The compliant controller's commanded A (etc.) when compliant, for telemetry.
  const gaits::CompliantController* compliant() const {
    return mode_ == MotionMode::kCompliant ? active_compliant_ : nullptr;
  }
  /// The host thermal model (null when disabled); control thread.
  const estimators::ThermalEstimator* thermal() const { return thermal_.get(); }
  const estimators::GaitParameterEkf* gait_ekf() const {
    return mode_ == MotionMode::kCompliant ? active_ekf_ : nullptr;
  }

 private:
  void SetReason(const char* a, std::string_view b = {}) noexcept;
  void RunEstimator(double time_s, std::span<const drivers::JointFeedback> feedback, ControlCycleStatus* st) noexcept;
  // One filter input: plain arrays (the SPSC queue holds trivially copyable values).
  struct EstimatorInput {
    double time_s = 0;
    bool use_rates = false;
    std::array<double, kMaxModules> joint_rad{};
    std::array<std::array<double, 3>, kMaxModules> accel_m_s2{};
    std::array<std::array<double, 3>, kMaxModules> gyro_rad_s{};
    std::array<uint8_t, kMaxModules> missing{};
    std::array<double, kMaxModules> rates_rad_s{};
  };
  // One filter step and the health verdict (the cycle's thread or the estimator's).
  estimators::PoseFilterStatus StepFilter(const EstimatorInput& in) noexcept;
  void EstimatorLoop();
  void CaptureHold(std::span<const drivers::JointFeedback> feedback) noexcept;
  bool StartCompliance(const ControlCommand& c) noexcept;
  void StopCompliance() noexcept;
  bool StartTorqueMotion(const ControlCommand& c) noexcept;
  /// Leaves kTorque (any cause): the position gaits' module gains go out again.
  void EndTorqueMotion() noexcept;
  void QueueGains(const drivers::GainsRequest& g) noexcept;

  void RunThermal(double time_s, std::span<const drivers::JointFeedback> feedback) noexcept;
  void ApplyLiveSettings() noexcept;

  ControlCycleOptions options_;
  int n_;
  double dt_s_;
  Supervisor supervisor_;
  gaits::GaitGenerator generator_;
  std::unique_ptr<estimators::PoseFilter> pose_;
  // One compliant controller and EKF per compliant model (helix, pipe crawl), built here.
  std::unique_ptr<gaits::CompliantController> helix_ctl_, pipe_ctl_;
  std::unique_ptr<estimators::GaitParameterEkf> helix_ekf_, pipe_ekf_;
  gaits::CompliantController* active_compliant_ = nullptr;
  estimators::GaitParameterEkf* active_ekf_ = nullptr;

  MotionMode mode_ = MotionMode::kIdle;
  bool reset_pending_ = true;  // the generator starts from the measured pose
  bool compliance_pending_ = false;
  ControlCommand pending_compliance_;
  gaits::GaitParameters gait_now_;
  // kSet ramp: linear from ramp_from_ to ramp_to_ over ramp_s_.
  bool ramping_ = false;
  gaits::GaitParameters ramp_from_, ramp_to_;
  double ramp_s_ = 0, ramp_elapsed_s_ = 0;
  std::unique_ptr<estimators::ThermalEstimator> thermal_;
  std::vector<drivers::JointFeedback> supervised_;  // feedback with the host winding estimate
  std::vector<double> joints_;        // this cycle's joint position commands
  std::vector<double> measured_;      // feedback positions (0 where missing)
  std::vector<double> hold_;          // the held posture (kIdle)
  bool hold_valid_ = false;
  drivers::GainsRequest gains_;  // kGains, until TakeGains()
  bool gains_new_ = false;
  drivers::GainsRequest position_gains_;  // restored when a torque motion ends
  // The torque motion in force (kTorque): one of the two, built by Apply (no heap).
  std::optional<gaits::RollInShape> roll_;
  std::optional<gaits::Sliding> sliding_;
  double torque_start_s_ = 0;  // the motion's clock (sliding's head drive)
  std::vector<gaits::JointSetpoint> setpoints_;
  std::vector<double> prev_cmd_;      // command at the last estimator step, for the rates
  std::vector<double> rates_;
  std::vector<estimators::ModuleReading> readings_;  // the filter's side
  EstimatorInput in_;                                // the cycle's side
  std::unique_ptr<SpscQueue<EstimatorInput>> estimator_queue_;
  SeqLock<EstimateView> estimate_;
  EstimateView view_;  // the filter's side
  EstimateView cycle_view_;  // the cycle's copy, read once per cycle in RunEstimator
  StackThread estimator_thread_;  // the pose filter's Eigen buffers live on its stack
  std::atomic<bool> estimator_stop_{false};
  std::atomic<uint64_t> inputs_dropped_{0};  // the cycle counts, the filter thread reports
  double filter_last_s_ = 0;
  bool estimator_healthy_ = false;
  // Read by other threads (status, arming): a static string, swapped atomically.
  std::atomic<const char*> estimator_reason_{"not started"};
  double last_good_update_s_ = -1e9;
  long resets_seen_ = 0;
  double last_reset_s_ = -1e9;
  double last_estimator_s_ = 0;
  double last_step_s_ = 0;
  uint64_t cycles_ = 0;
  std::array<char, 160> reason_{};
  // Reload -> control thread: the settings, and their generation (requested, applied).
  SeqLock<LiveSettings> live_;
  std::atomic<uint64_t> live_requested_{0};
  std::atomic<uint64_t> live_applied_{0};
  std::atomic<uint64_t> live_refused_{0};
  uint64_t live_seen_ = 0;  // control thread
};

}  // namespace snake::daemon
