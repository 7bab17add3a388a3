#pragma once

#include <array>
#include <cstdint>
#include <numbers>
#include <span>
#include <string_view>
#include <vector>

#include "snake/gaits/gait_generator.h"

// The torque-controlled low-impedance motions of thesis Chapter 9 (spec thesis_sea_control.md
// section 10): host-side controllers that command joint torques, so that the shape changes come
// from the commanded torques and the environment rather than from joint angles.
//
//   RollInShape      (9.1-9.5)  tau_x = -nu theta_y, tau_y = +nu theta_x; the missing orthogonal
//                               angle is the mean of the two neighbours (one at the ends).
//   Sliding          (9.6-9.10) tau = lambda sign(theta') sqrt|theta'| (or the linear 9.8), theta'
//                               from the same-type joints two indices apart; the head joint is
//                               driven by A sin(omega t) instead.
//   EmpiricalGait    (9.3)      record (theta, omega, tau) of a position gait at 100 Hz, smooth
//                               omega and tau with a zero-lag moving average, play back
//                               {theta_rec, omega_smooth, tau_smooth} with a low position gain.
//
// Each writes one JointSetpoint per joint for the module firmware's cascade (spec 5, Fig. 8.6):
//   tau_ref = tau_ff + K_theta (theta_d - theta) [if has_position] + K_v (omega_d - omega).
// Roll-in-shape and sliding send no position, velocity 0 (viscous damping through the module's
// small velocity gain, 9.1.2) and the torque. The gains the modules should run with are part of
// each controller's options (module_gains()); the host sets them once, before the motion.
//
// Joint numbering follows the gait generator: index i = 0 .. N-1 from the head, joint i lateral
// (x) when (i even) == head_joint_lateral (Fig. 2.3; reading A15). Update() is noexcept and
// allocation-free; options are validated at construction (std::invalid_argument naming the
// field, its value and the valid range).
namespace snake::gaits {

/// One joint's setpoints, in the firmware's units.
struct JointSetpoint {
  double torque_Nm = 0;       // feed-forward torque tau_ff
  double velocity_rad_s = 0;  // velocity setpoint; 0 = damping toward rest
  /// false: the position loop is off. On a firmware that holds setpoints until replaced (spec
  /// 5.3, vcan_sim) send a present NaN position, not an absent field.
  bool has_position = false;
  double position_rad = 0;    // used only when has_position
};

/// The module loop gains a motion expects (position and velocity loops are P only, spec 5.1).
struct ModuleGains {
  double position_Nm_rad = 0;     // 0: the motion sends no position
  double velocity_Nms_rad = 0.1;  // the "small velocity P gain" of 9.1.2 / 9.2.2
};

/// The module's torque reference for a setpoint and a measured state (Fig. 8.6, spec 5.3,
/// without the firmware's clamps): what the host expects the torque loop to track (T39).
inline double ModuleTorqueReference(const JointSetpoint& s, const ModuleGains& g, double angle_rad,
                                    double velocity_rad_s) noexcept {
  double tau = s.torque_Nm + g.velocity_Nms_rad * (s.velocity_rad_s - velocity_rad_s);
  if (s.has_position) tau += g.position_Nm_rad * (s.position_rad - angle_rad);
  return tau;
}

enum class LowImpedanceStatus : uint8_t {
  kOk = 0,
  kLimited = 1,    // setpoints written; some torque was clamped to max_torque_Nm
  kWrongSize = 2,  // an input or output span has the wrong size: nothing written
  kNonFinite = 3,  // a non-finite input (angle or time): every joint gets damping only (0, 0)
  kFinished = 4,   // playback without looping past the recording's end: its last sample held
};
std::string_view ToString(LowImpedanceStatus status);

/// The 2/3 reduction "at the head and tail" (9.1.2, reading A17): the end joints are weighted
/// end_weight and the weight rises linearly to 1 over `joints` joints from each end (joints = 1:
/// only the two end joints are reduced). end_weight = 1 switches the taper off.
struct TaperOptions {
  double end_weight = 2.0 / 3.0;  // [0, 1]
  int joints = 1;                 // >= 1
};

/// Curvature in what unit of backbone length (sliding's derivative, spec 10.2): per module
/// (Delta s = 1) or per metre (Delta s = module_length_m).
enum class BackboneUnit : uint8_t { kModule = 0, kMetre = 1 };

struct RollInShapeOptions {
  int joint_count = 16;            // 2 ... kMaxJoints
  bool head_joint_lateral = true;  // joint 0 is an x (lateral) joint
  /// nu, N*m/rad, finite and non-zero. Its sign is the rolling direction: nu > 0 turns the
  /// clocking angle phi = atan2(kappa_y, kappa_x) positive (counter-clockwise seen from the
  /// head's x/y axes), nu < 0 the other way.
  double nu_Nm_rad = 1.0;
  TaperOptions taper;
  /// |tau| clamp, (0, 12] N*m (the firmware's tau_ref clamp is 12; Table B.1's max is 7).
  double max_torque_Nm = 7.0;
  /// What the modules run with: no position loop, a small velocity gain (9.1.2).
  ModuleGains module_gains{0.0, 0.1};
};

/// The joint types and taper weights the torque motions share.
class TorqueJointLayout {
 public:
  /// @throws std::invalid_argument naming `who`'s joint_count or taper when bad.
  TorqueJointLayout(std::string_view who, int joint_count, bool head_joint_lateral, const TaperOptions& taper);
  int joint_count() const noexcept { return joint_count_; }
  /// Whether joint i is an x (lateral) joint.
  bool IsLateral(int i) const noexcept { return ((i % 2) == 0) == head_joint_lateral_; }
  /// The taper weight of joint i.
  double Weight(int i) const noexcept { return weights_[static_cast<size_t>(i)]; }

 private:
  int joint_count_;
  bool head_joint_lateral_;
  std::array<double, kMaxJoints> weights_{};
};

/// Compliant roll-in-shape (9.1). Stateless: each Update maps the measured angles to torques.
class RollInShape : public TorqueJointLayout {
 public:
  /// @throws std::invalid_argument naming a bad option.
  explicit RollInShape(const RollInShapeOptions& options);
  const RollInShapeOptions& options() const { return options_; }
  const ModuleGains& module_gains() const { return options_.module_gains; }

  /// angles_rad and out have joint_count entries. Real-time safe.
  LowImpedanceStatus Update(std::span<const double> angles_rad, std::span<JointSetpoint> out) const noexcept;

 private:
  RollInShapeOptions options_;
};

enum class SlidingLaw : uint8_t {
  kSquareRoot = 0,  // (9.9), the one the thesis used
  kLinear = 1,      // (9.8): kinked at 90 deg and propagated small angles poorly
};

struct SlidingOptions {
  int joint_count = 16;            // 2 ... kMaxJoints
  bool head_joint_lateral = true;
  /// lambda, finite and non-zero, N*m/sqrt(rad/unit) for the square-root law (N*m/(rad/unit) for
  /// the linear one). Its sign is the propagation direction. With the module's damping the
  /// joints move as d theta/dt ~ lambda g(theta'), an advection: lambda > 0 carries a curvature
  /// pattern toward the head (decreasing index), lambda < 0 toward the tail. Default -1:
  /// tailward, the direction the thesis's sliding propagates curvature (9.2.1); no thesis value.
  double lambda = -1.0;
  SlidingLaw law = SlidingLaw::kSquareRoot;
  BackboneUnit unit = BackboneUnit::kModule;
  double module_length_m = 0.064;  // Delta s for kMetre, (0, 1] m
  /// Head drive (9.10) on joint 0, instead of the law (reading of spec 10.2): A sin(omega t).
  bool head_drive = true;
  double head_amplitude_Nm = 1.0;                        // [0, max_torque_Nm]
  double head_frequency_rad_s = std::numbers::pi;        // finite (0.5 Hz; no thesis value)
  TaperOptions taper;  // not applied to the head drive
  double max_torque_Nm = 7.0;  // (0, 12]
  ModuleGains module_gains{0.0, 0.1};
};

/// Low-impedance sliding (9.2). Stateless apart from the options; the head drive's time is an
/// input.
class Sliding : public TorqueJointLayout {
 public:
  /// @throws std::invalid_argument naming a bad option.
  explicit Sliding(const SlidingOptions& options);
  const SlidingOptions& options() const { return options_; }
  const ModuleGains& module_gains() const { return options_.module_gains; }

  /// theta'(i) from the same-type joints (spec 10.2's discretization): interior
  /// (theta(i+2) - theta(i-2)) / 4, one-sided (.. ) / 2 at the ends, 0 with one same-type joint;
  /// divided by Delta s.
  double Derivative(std::span<const double> angles_rad, int i) const noexcept;
  /// The law alone (9.8 or 9.9) for a curvature derivative.
  double Law(double derivative) const noexcept;
  /// (9.10): A sin(omega t).
  double HeadTorque(double time_s) const noexcept;

  /// time_s is the motion's clock (the head drive's t). Real-time safe.
  LowImpedanceStatus Update(double time_s, std::span<const double> angles_rad,
                            std::span<JointSetpoint> out) const noexcept;

 private:
  SlidingOptions options_;
  double ds_ = 1.0;
};

// ---------------------------------------------------------------------------------------------
// Empirical gaits (9.3)

enum class SmoothingEnds : uint8_t {
  kShrinking = 0,  // Matlab smooth(): the window shrinks symmetrically (y1 = x1, y2 = mean(x1..x3))
  kCircular = 1,   // the series is one period: the window wraps (for looped playback)
};

struct SmoothingOptions {
  int span_samples = 5;  // odd, >= 1 (Matlab's default 5 = 50 ms at 100 Hz; reading A18)
  SmoothingEnds ends = SmoothingEnds::kCircular;
};
/// @throws std::invalid_argument naming a bad option (`who` prefixes the message).
void Validate(const SmoothingOptions& options, std::string_view who);

/// Zero-lag centred moving average of x into y (same size, not aliased). The window is
/// options.span_samples wide; kCircular needs span <= x.size(). O(n), allocation-free.
/// @throws std::invalid_argument on bad options or sizes.
void SmoothZeroLag(std::span<const double> x, const SmoothingOptions& options, std::span<double> y);

/// A recording: module-major, sample k of joint j at [j * samples + k].
struct GaitRecording {
  int joint_count = 0;
  int samples = 0;
  double sample_rate_Hz = 100;
  std::vector<double> angle_rad, velocity_rad_s, torque_Nm;
  double at(const std::vector<double>& series, int joint, int sample) const {
    return series[static_cast<size_t>(joint * samples + sample)];
  }
};

struct GaitRecorderOptions {
  int joint_count = 16;          // 1 ... kMaxJoints
  double sample_rate_Hz = 100;   // the thesis's 100 Hz, (0, 1000]
  /// The recorded gait's period; period x rate must be a whole number of samples (within 1e-6)
  /// so that the recording loops seamlessly (reading of spec 10.3 step 2).
  double cycle_period_s = 2.0;
  int cycles = 1;                // >= 1
  double settle_s = 0;           // samples dropped first (start-up transients), >= 0
};

enum class RecordStatus : uint8_t {
  kSettling = 0,   // sample dropped (start-up)
  kRecorded = 1,
  kComplete = 2,   // the recording is full; the sample was not stored
  kWrongSize = 3,  // nothing stored
  kNonFinite = 4,  // nothing stored
};

/// Records (theta, omega, tau) of every module at a fixed rate into preallocated storage: call
/// Record() once per sample period (10 ms at 100 Hz) with the modules' feedback.
class GaitRecorder {
 public:
  /// @throws std::invalid_argument naming a bad option.
  explicit GaitRecorder(const GaitRecorderOptions& options);
  const GaitRecorderOptions& options() const { return options_; }
  /// Real-time safe.
  RecordStatus Record(std::span<const double> angle_rad, std::span<const double> velocity_rad_s,
                      std::span<const double> torque_Nm) noexcept;
  bool complete() const { return stored_ == recording_.samples; }
  int samples_per_cycle() const { return samples_per_cycle_; }
  /// The recording so far (its `samples` is the capacity; only complete() recordings play).
  const GaitRecording& recording() const { return recording_; }

 private:
  GaitRecorderOptions options_;
  GaitRecording recording_;
  int samples_per_cycle_ = 0;
  int settle_samples_ = 0;
  int seen_ = 0;
  int stored_ = 0;
};

struct EmpiricalPlaybackOptions {
  /// Smoothing of omega and tau (the positions play as recorded, spec 10.3 step 3).
  SmoothingOptions smoothing;
  /// Loop the recording (it holds whole cycles); false holds the last sample (kFinished).
  bool loop = true;
  /// The module gains for playback: the position gain much lower than the normal 5 N*m/rad
  /// (spec 10.3 step 5 reading: 0.1-0.3 x; default 0.2 x), the velocity gain as normal.
  ModuleGains module_gains{1.0, 0.5};
};

/// Plays a smoothed recording back as {theta_rec, omega_smooth, tau_smooth} setpoints, linearly
/// interpolated between samples (the host may run at 100-200 Hz).
class EmpiricalGaitPlayer {
 public:
  /// Smooths a copy of the recording's velocities and torques.
  /// @throws std::invalid_argument naming a bad option, or for an empty or inconsistent recording.
  EmpiricalGaitPlayer(const GaitRecording& recording, const EmpiricalPlaybackOptions& options);
  const EmpiricalPlaybackOptions& options() const { return options_; }
  const ModuleGains& module_gains() const { return options_.module_gains; }
  /// The recording with omega and tau smoothed.
  const GaitRecording& smoothed() const { return smoothed_; }
  double duration_s() const { return smoothed_.samples / smoothed_.sample_rate_Hz; }

  /// time_s from the start of playback (>= 0). out has joint_count entries. Real-time safe.
  LowImpedanceStatus Update(double time_s, std::span<JointSetpoint> out) const noexcept;

 private:
  EmpiricalPlaybackOptions options_;
  GaitRecording smoothed_;
};

}  // namespace snake::gaits
