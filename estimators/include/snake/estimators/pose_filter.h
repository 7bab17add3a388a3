#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "snake/estimators/outlier_detector.h"
#include "snake/estimators/pose_model.h"

// The pose-and-shape estimator of thesis Ch. 4 (spec 4.1-4.10): EKF, UKF or spherical-simplex
// UKF over the model of pose_model.h, with state-based noise adjustment (4.2.6), missing data
// (4.2.7) and outlier detection (Algorithm 1).
//
// How the numerics are kept sane (spec 4.7 "quaternion handling"): q stays 4 additive components
// (n = 13 + 3m) and is renormalised after the prediction and after every update; the covariance
// is then projected onto q's tangent space and given a tiny radial variance
// (quaternion_radial_variance), because a unit q has no radial freedom and P would otherwise
// become singular there. P is symmetrised after every step; a failed Cholesky factorisation of
// P + Q is repaired by adding a growing diagonal jitter (counted), and reset if that fails too.
//
// The update is computed in square-root form: with P- = X X^T (X the weighted sigma-point
// deviations, or F chol(P + Q) for the EKF) and the measurement deviations Z (or H X), R
// diagonal, Y = R^-1/2 Z and G = I + Y^T Y, the Kalman update is exactly
//   x = x- + X G^-1 Y^T R^-1/2 (z - z^),   P = X G^-1 X^T,
// which needs only a p x p factorisation (p = n+1 or n+2 for the SSUKF) instead of the 7m x 7m
// innovation covariance S, and gives a symmetric PSD P by construction. This needs non-negative
// covariance weights (the options are checked).
namespace snake::estimators {

enum class PoseFilterKind : uint8_t { kEkf, kUkf, kSsukf };
std::string_view PoseFilterKindName(PoseFilterKind kind);

struct PoseFilterOptions;
/// snaked's refinements beyond the spec's readings, which stay the defaults (each measured in the
/// accuracy benchmark's `--profile refined`, estimators/README.md): the blend's command sigma
/// (PoseNoiseOptions::command_rate_sigma_rad_s = 0.5 rad/s), the central gyro difference (the
/// spec's "allowed refinement" of A4) and nearby shapes 10 ms apart (A5's delta, 0.01 s instead of
/// the filter's dt: the thesis's backward difference over dt = 50 ms predicts the internal rate
/// half a step late, which biased the joints during sidewinding), and the sensor quarantine
/// (SensorQuarantineOptions, its defaults: persistent gross outliers such as sign-flipped IMUs
/// stay out, and the start-up check of the accelerometers' gravity directions quarantines them
/// from the first update on; all of it only with outlier_detection on), and joint angles
/// wrapped to (-pi, pi] and held within the SEA Snake's range (wrap_joint_angles,
/// joint_limit_rad = 1.67 rad), and a joint without its encoder for a second kept at 2.5 deg
/// sigma or more (unmeasured_joint_sigma_floor_rad).
/// Everything else is kept.
PoseFilterOptions RefinedPoseFilter(PoseFilterOptions o);

/// Missing data (spec 4.9).
enum class MissingDataMode : uint8_t {
  /// Missing rows are removed from the update (option A, the exact limit of R -> infinity).
  kRemove,
  /// The thesis's option B with the spec's cleaner reading: z := z^ (zero innovation), R = 1e6.
  kInflateZeroInnovation,
  /// The thesis's option B literally: z := 0, R = 1e6.
  kInflateZeroValue,
};

/// How the filters move the 4-component quaternion q by a deviation (spec 4.7: "q kept as 4
/// additive components, averaged linearly, renormalised" is an interpretation, after van der
/// Merwe). P's q block is a 4 x 4 covariance of deviations in q's tangent space either way.
enum class QuaternionChart : uint8_t {
  /// q + dq, renormalised: the spec's literal reading. A sigma point at a tangent distance
  /// |dq| then turns by 2 atan|dq| instead of 2 |dq|, so every prediction shrinks the
  /// quaternion variance by about 1 / (1 + spread^2 sigma^2): 13 % per step for the UKF's
  /// sqrt(61) spread at the test's 0.05 per component. The unobservable yaw loses half its
  /// sigma in 40 steps (estimators/README.md, "Known weaknesses").
  kAdditive,
  /// The geodesic chart of the unit sphere at the mean: a sigma point is Exp_q(dq) =
  /// cos|dq| q + sin|dq| dq/|dq| (dq projected onto the tangent space), deviations are
  /// Log_qbar(q_i) (the mean refined by one Karcher step), an update moves q by Exp_q(dq) and
  /// transports P's q block along that geodesic. First order equal to kAdditive; no shrinkage.
  kGeodesic,
};

/// Per-module "missing" bits of a reading.
enum ReadingMissing : uint8_t {
  kMissingEncoder = 1,
  kMissingAccel = 2,
  kMissingGyro = 4,
  kMissingImu = kMissingAccel | kMissingGyro,
  kMissingAll = 7,
};

struct ModuleReading {
  double joint_rad = 0;                                  // encoder
  Eigen::Vector3d accel_m_s2 = Eigen::Vector3d::Zero();  // accelerometer, module frame
  Eigen::Vector3d gyro_rad_s = Eigen::Vector3d::Zero();  // gyro, module frame
  uint8_t missing = 0;                                   // ReadingMissing bits
};

/// Process and measurement noise (spec 4.8's parametric reading A7; the thesis gives only the
/// encoder value). Q is per second and scaled by dt (the spec's reading, rate-independent); it
/// sits only on the highest derivatives a, w_dot, theta_ddot (spec 4.1). The gains are for the
/// default exponent 2 ("squared value"); exponent 1 reads "magnitude" linearly.
struct PoseNoiseOptions {
  double world_accel_m2_s5 = 5;          // q_a0: (m/s^2)^2 per s; steady sigma_a ~ 0.5 m/s^2 at tau = 20
  double angular_accel_rad2_s5 = 1;      // q_wdot0: (rad/s^2)^2 per s
  double joint_accel_rad2_s5 = 20;       // q_thetaddot0: (rad/s^2)^2 per s (~1 rad/s^2 per 50 ms step)
  double encoder_rad2 = 1e-4;            // r_phi0: the thesis's (Ch. 3) encoder noise
  double accel_m2_s4 = 0.09;             // r_alpha0: (0.3 m/s^2)^2 (spec 4.8: 0.2-0.5 m/s^2)
  double gyro_rad2_s2 = 9e-4;            // r_gamma0: (0.03 rad/s)^2 (spec 4.8: 0.02-0.05 rad/s)
  /// State-based adjustment (4.2.6), switchable; off reproduces Table 4.2's "without".
  bool state_based_adjustment = true;
  double exponent = 2;                   // 2: squared values (default); 1: magnitudes
  double angular_accel_gain_per_s = 0.1;     // c1 on |w_dot|^2
  double angular_rate_gain_per_s3 = 0.5;     // c2 on |w|^2
  double joint_accel_gain_per_s = 0.1;       // c3 on theta_ddot_j^2
  double joint_rate_gain_per_s3 = 2;         // c4 on theta_dot_j^2
  double accel_per_gyro_m2_s2 = 0.5;         // c5: R_alpha,i += c5 |gamma_i|^2 (measured; predicted if missing)
  /// sigma_c of the joints' actual rates about their commands. Reading: the blend (4.12) fuses
  /// the estimate with the command, so it adds lambda^2 sigma_c^2 to each joint rate's variance
  /// per step (added before F as lambda^2 sigma_c^2 / (1 - lambda)^2; needs lambda < 1). 0 = the
  /// thesis's F alone, which takes the command as exact and shrinks the rate variance by
  /// (1 - lambda)^2 a step although "the joints deviate significantly from their commands"
  /// (spec 4.3); the default, as the spec's Q is the thesis's literal form. RefinedPoseFilter
  /// sets 0.5 rad/s: the emulated series-elastic joints deviate 0.28 rad/s RMS from their
  /// commanded rates (commands 1.13 rad/s RMS; the accuracy benchmark measures it). Taken as
  /// white per step that is 0.28; a persistent deviation needs 0.28 sqrt((2 - lambda) / lambda)
  /// = 0.74 for the blend's steady rate variance to cover it. 0.5 lies between the two.
  double command_rate_sigma_rad_s = 0;
};

/// Sensor quarantine: a latch on Algorithm 1's flags (not in the thesis; off by default, which
/// keeps Algorithm 1 as printed; RefinedPoseFilter turns it on). Algorithm 1 judges every update
/// afresh, so a persistent fault competes with the detector on every update: four sign-flipped
/// IMUs mask one another, and an unflagged flipped gyro corrupts the state until the detector
/// stops flagging anything (spec 7.5 OD-3 / EST-6; estimators/README.md, "Outlier detection").
/// With the quarantine on, a sensor flagged on `flags` of its last `window` tested updates, each
/// time with a gross error, is treated as missing from the next update on. It is re-admitted
/// once its own innovation against the prior, e^T (H P- H^T + R)_ss^-1 e over its 3 rows, has
/// stayed below `release_threshold` on `release_updates` consecutive updates. The defaults are
/// those measured on the accuracy benchmark (estimators/README.md).
struct SensorQuarantineOptions {
  bool enabled = false;
  int window = 10;  // 1..32 updates
  /// 1..window. 1: the first gross flag latches. Measured (refined profile, 3 seeds): 1 and 2
  /// give the same roll and pitch with flipped IMUs, and 1 stops the flipped gyros sooner (yaw
  /// 26 against 41 deg); neither latches a clean sensor on the clean data.
  int flags = 1;
  /// A flag counts toward the latch only if the sensor's own innovation distance (as above)
  /// also exceeds this: a gross error, not merely one that stands out from the other sensors.
  /// Without it, sensors flagged because they stand out near removed modules or without
  /// encoders (where P is wide) were latched out, and those estimates diverged (Table 4.4 row:
  /// roll 20 deg). 100 is far beyond chi-square(3)'s 0.999 quantile (16.27); a flipped
  /// accelerometer is 2 g off, a flipped moving gyro tens of sigma.
  double latch_threshold = 100;
  /// chi-square, 3 degrees of freedom: 16.27 is its 0.999 quantile.
  double release_threshold = 16.27;
  int release_updates = 20;  // 1..100000; 1 s at 20 Hz
  /// Start-up check (Initialize() from readings, and the updates of startup_window_s): each
  /// accelerometer's gravity direction, carried into the chassis through the encoders' shape,
  /// against the largest group of directions that agree within this angle (a maximum-consensus
  /// vote within each run of modules whose encoders link them, of 3 or more IMUs, needing a
  /// strict majority of sound ones). An IMU outside it is quarantined whole - the accelerometer
  /// and the gyro share one part and one mounting, so a sign or axis error hits both - and each
  /// of its sensors is released on its own by the test above. Sound accelerometers agree to the
  /// noise (0.3 m/s^2 is 2 deg of 1 g) plus the chain's own accelerations; a flipped one is
  /// 180 deg off. Needs outlier_detection (off: no sensor is judged). Without the check the
  /// first updates run with the faulty gyros in, before
  /// Algorithm 1 and the latch remove them, and the yaw they make is never observed again
  /// (estimators/README.md, "Sensor quarantine"). 0 turns it off.
  double startup_max_angle_rad = 0.7854;  // 45 deg
  /// The check runs at Initialize() and on every update within this time of the start.
  double startup_window_s = 1.0;
};

struct PoseFilterOptions {
  PoseFilterKind kind = PoseFilterKind::kSsukf;
  PoseModelOptions model;
  PoseNoiseOptions noise;
  MissingDataMode missing_data = MissingDataMode::kRemove;
  double inflated_variance = 1e6;  // spec 4.9/4.10: R of a missing or outlier element (inflate modes)
  bool outlier_detection = true;
  OutlierOptions outlier;
  /// Passes of Algorithm 1 per update. 1 (default) is the thesis's single pass: flag, then redo
  /// the update without the flagged sensors. k > 1 re-tests the sensors left after each removal
  /// (distances from the S of the remaining rows; removed sensors are excluded from mu and sigma
  /// like missing ones) until a pass flags none or k passes ran. Not the default: it is not the
  /// spec's Algorithm 1 and it raises the false flags on clean data. Why it exists (the
  /// sign-flip case, spec 7.5 OD-3 / EST-6): estimators/README.md, "Outlier detection".
  int outlier_passes = 1;
  SensorQuarantineOptions quarantine;
  // UKF: the scaled unscented transform (spec 4.7, A16: alpha = 1, beta = 0, kappa = 0: spread sqrt(n)).
  double ukf_alpha = 1;
  double ukf_beta = 0;
  double ukf_kappa = 0;
  double ssukf_w0 = 0;  // SSUKF centre weight in [0, 1) (spec 4.7)
  /// The scaled simplex (Julier's scaled UT applied to the simplex, A16's tuning constants):
  /// points at alpha times the simplex's spread; centre covariance weight max(0, W0/alpha^2 +
  /// 2 - 1/alpha^2 - alpha^2 + beta). alpha = 1, beta = 0 is the plain simplex (default). The
  /// simplex's third moments scale with alpha; with sigma_iterations = 2, alpha = 0.2 passes the
  /// NEES test that alpha = 1 fails (estimators/README.md, "Known weaknesses").
  double ssukf_alpha = 1;
  double ssukf_beta = 0;
  /// Factor P + Q in the order [joints | rigid] (true) or the state's order (false). With
  /// joints first the last sigma points perturb only rigid states and share the centre's shapes
  /// (faster), but the simplex's most asymmetric dimensions then fall on a, q, w, w_dot.
  bool sigma_joints_first = true;
  double ekf_jacobian_step = 1e-6;  // central-difference step of H (spec 4.6)
  /// Measurement linearisations per update. 1 is the thesis's filter (linearised once, at the
  /// prior). k > 1 is the Gauss-Newton iterated update: h is re-linearised at the current
  /// posterior, x_{i+1} = x- + K_i (z - h(x_i) - H_i (x- - x_i)), until the step's length in
  /// P-'s square-root coordinates is below iteration_tolerance or k linearisations ran; P comes
  /// from the last linearisation. EKF (ekf_iterations): H_i at x_i, the iterated EKF. UKF and
  /// SSUKF (sigma_iterations): the prior's sigma points shifted to x_i, a statistical
  /// linearisation over P- at x_i. Outlier detection runs once, on the prior's innovation
  /// (Algorithm 1). Not the thesis's filters, so not the defaults: they make the EKF (2) and
  /// the scaled SSUKF consistent on the NEES test, but do not improve roll and pitch on the
  /// accuracy benchmark and cost 1.7-1.8 times the step (estimators/README.md, "Known
  /// weaknesses").
  int ekf_iterations = 1;
  int sigma_iterations = 1;
  double iteration_tolerance = 1e-3;
  double quaternion_radial_variance = 1e-10;
  /// Keep each joint angle of the mean in (-pi, pi] after every update. Not in the thesis, so
  /// off by default (on in RefinedPoseFilter). h is 2 pi periodic in every joint, so the wrap
  /// changes no prediction; without encoders (EST-9) an estimate that slips by a whole turn,
  /// which nothing observes, stays a whole turn off in the state (joint 14 drifted to 372 deg).
  bool wrap_joint_angles = false;
  /// > 0: after every update (and the wrap) each joint angle of the mean is clamped to
  /// +-joint_limit_rad, the estimate projected onto the mechanical range (P is kept). 0 (default,
  /// the thesis): no limit. A joint that only one IMU sees (joint 14 without encoders, EST-9)
  /// otherwise wandered up to 157 deg off, beyond any angle the joint can reach.
  double joint_limit_rad = 0;
  /// > 0: after every update, a joint whose encoder has been missing for at least
  /// unmeasured_joint_floor_after_s keeps at least this sigma (its variance is raised to the
  /// square; P stays positive definite). Neither the thesis nor the spec has it: without an
  /// encoder a joint is inferred from its neighbours' IMUs through the kinematic and rate
  /// models, and their systematic error (several degrees while sidewinding, EST-5) is not in Q
  /// or R, so the filter's sigma (0.4 deg) claimed encoder precision. A short dropout is left
  /// alone: the last reading and the command still hold the joint. 0 (default): no floor.
  double unmeasured_joint_sigma_floor_rad = 0;
  double unmeasured_joint_floor_after_s = 1.0;
  /// > 0: statistical divergence (not in the thesis). Its numerical checks (a non-finite or
  /// unbounded state, a failed factorisation) miss a filter that has lost the attitude with a
  /// finite state: the OD-3 run without detection was 115 deg off at an NIS of 14 000 over 91
  /// rows. When the NIS of every update has been above divergence_nis_per_row times its rows
  /// for divergence_after_s, the filter restarts from that update's readings (Initialize(): the
  /// encoders, the accelerometers' gravity, the start-up check), keeps the heading (yaw, which
  /// nothing observes) of the update before, and returns and counts kResetInconsistent, with a
  /// reset event. A consistent update has NIS / rows ~ 1 +- sqrt(2 / rows). 0 (default, the
  /// thesis): off.
  double divergence_nis_per_row = 0;
  double divergence_after_s = 1.0;
  /// Default kGeodesic (the spec marks the additive handling as an interpretation; kAdditive
  /// keeps it). Measured on the model-data NEES test (12 runs x 40 steps, 60 dof): the UKF's
  /// world-yaw sigma, which no sensor observes, fell from 0.100 to 0.039 rad with kAdditive
  /// (true error 0.15 rad throughout).
  QuaternionChart quaternion_chart = QuaternionChart::kGeodesic;
  // Initial standard deviations (Initialize()).
  double initial_accel_sigma_m_s2 = 1;
  double initial_attitude_sigma = 0.1;  // per quaternion component
  double initial_rate_sigma_rad_s = 0.5;
  double initial_angular_accel_sigma_rad_s2 = 1;
  double initial_joint_sigma_rad = 0.05;
  double initial_joint_rate_sigma_rad_s = 0.5;
  double initial_joint_accel_sigma_rad_s2 = 2;
  /// A step longer than this is rejected (kRejectedDt): the models are meaningless over it; call
  /// Initialize() again.
  double max_dt_s = 1.0;
  /// A step shorter than this is rejected too (kRejectedDt): h's nearby shapes are dt apart
  /// (A5) and its accelerometer term divides by dt^2, so a near-duplicate timestamp (1 us)
  /// turns rounding into garbage predictions. 0 allows any dt > 0.
  double min_dt_s = 1e-4;
};

/// Result of one Predict()/Update() (the cycle never throws).
enum class PoseFilterStatus : uint8_t {
  kOk,
  kPredictOnly,                  // Update with every module missing: prediction kept
  kNotInitialized,               // Predict/Update before Initialize
  kRejectedNonFinite,            // NaN or infinite input (time, readings, commands)
  kRejectedDt,                   // dt < 0, 0 < dt < min_dt_s or dt > max_dt_s
  kRejectedDuplicateTimestamp,   // dt == 0
  kRejectedSize,                 // a span of the wrong size
  kResetNonFiniteState,          // divergence: state or covariance non-finite (or beyond 1e100); reset
  kResetFactorisation,           // divergence: P + Q could not be factorised even with jitter; reset
  kResetModelFailure,            // h failed (degenerate shape) on every try; reset
  kResetInconsistent,            // divergence: NIS high for divergence_after_s; restarted from the readings
};
inline constexpr int kPoseFilterStatusCount = 11;
std::string_view PoseFilterStatusName(PoseFilterStatus status);

/// A divergence reset (issue: "on divergence, reset and emit an event"): the filter's time when
/// it happened, the reason (one of the kReset* statuses) and how many resets came before it.
struct PoseFilterResetEvent {
  double time_s = 0;
  PoseFilterStatus reason = PoseFilterStatus::kOk;
  long index = 0;  // 0 for the first reset of this filter
};
/// Called synchronously from Predict/Update, on the control thread, at each reset. It must not
/// block, allocate or throw (e.g. push onto an SPSC queue for the log). A plain function pointer
/// with a context, so installing and calling it never allocates.
using PoseFilterResetSink = void (*)(void* context, const PoseFilterResetEvent& event);

class PoseFilter {
 public:
  /// Allocates everything for the configured m. @throws std::invalid_argument naming the option.
  explicit PoseFilter(const PoseFilterOptions& options = {});

  const PoseFilterOptions& options() const { return options_; }
  const PoseModel& model() const { return model_; }
  int state_size() const { return n_; }
  int module_count() const { return m_; }

  /// Starts at `time_s` from the readings: theta from the encoders (0 where missing), rates 0,
  /// roll and pitch from the mean accelerometer direction in the chassis (yaw 0), P diagonal
  /// from the initial sigmas. @returns kOk or a rejection (state unchanged).
  PoseFilterStatus Initialize(double time_s, std::span<const ModuleReading> readings);
  /// Starts from a given mean and covariance (tests, replay).
  PoseFilterStatus Initialize(double time_s, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::MatrixXd>& p);

  /// Prediction to `time_s` with the joint-rate commands (empty = none, (4.12) skipped).
  /// Real-time safe: no allocation, no throw.
  PoseFilterStatus Predict(double time_s, std::span<const double> joint_rate_cmd_rad_s = {});
  /// Measurement update with one reading per module. Real-time safe.
  PoseFilterStatus Update(std::span<const ModuleReading> readings);
  /// Predict + Update; returns the first non-kOk status of the two (Update is skipped on a
  /// rejected Predict).
  PoseFilterStatus Step(double time_s, std::span<const ModuleReading> readings,
                        std::span<const double> joint_rate_cmd_rad_s = {});

  /// The unit sigma points U (n x points; x + L U are the sigma points) and their mean
  /// weights (UKF, SSUKF; empty for the EKF), for checking the spec's moments.
  const Eigen::MatrixXd& unit_sigma_points() const { return unit_sigma_; }
  const Eigen::VectorXd& sigma_weights() const { return wm_; }

  bool initialized() const { return initialized_; }
  double time_s() const { return time_s_; }
  const Eigen::VectorXd& state() const { return x_; }
  /// The covariance (materialised from the square root after a prediction). Allocation-free.
  const Eigen::MatrixXd& covariance();
  /// The virtual chassis rotation (in the head frame) of the posterior: the reference of the
  /// next step's measurement model.
  const Eigen::Matrix3d& reference_chassis() const { return reference_.chassis_in_base; }
  /// Head orientation in the world R_head = V W^head (spec 4.5), from the posterior.
  Eigen::Matrix3d HeadOrientation() const;

  /// Per-module outlier flags of the last update (bit 0 accelerometer, bit 1 gyro).
  uint8_t outlier_flags(int module) const { return outlier_flags_[static_cast<size_t>(module)]; }
  int last_outlier_count() const { return last_outliers_; }
  /// Per-module quarantine bits (kMissingAccel, kMissingGyro) in force at the last update, the
  /// number of sensors quarantined now, and the quarantines and releases so far.
  uint8_t quarantine_bits(int module) const { return quarantine_bits_[static_cast<size_t>(module)]; }
  /// IMUs quarantined by the start-up check (quarantine.startup_max_angle_rad), over all starts.
  long startup_quarantines() const { return startup_quarantines_; }
  int quarantined_sensors() const { return quarantined_now_; }
  long quarantines() const { return quarantines_total_; }
  long quarantine_releases() const { return releases_total_; }
  /// Normalised innovation squared and its dimension of the last update (consistency checks).
  double last_nis() const { return last_nis_; }
  /// Linearisations of h in the last update (1 unless ekf_iterations or sigma_iterations > 1).
  int last_iterations() const { return last_iterations_; }
  int last_measurement_dimension() const { return last_active_; }

  /// Q of the last prediction (diagonal, per step: density x dt) and R of the last update
  /// (diagonal, 7m rows in measurement order), after the state-based adjustment.
  const Eigen::VectorXd& last_process_noise() const { return q_diag_; }
  const Eigen::VectorXd& last_measurement_noise() const { return r_diag_; }

  long count(PoseFilterStatus status) const { return counts_[static_cast<size_t>(status)]; }
  long covariance_repairs() const { return repairs_; }
  /// Every divergence reset so far, and the last one (null before the first).
  long resets() const { return resets_; }
  const PoseFilterResetEvent* last_reset() const { return resets_ > 0 ? &last_reset_ : nullptr; }
  /// The reset sink (null: none). Set it before the cycle runs; it is not thread-safe.
  void set_reset_sink(PoseFilterResetSink sink, void* context) {
    reset_sink_ = sink;
    reset_context_ = context;
  }
  long outliers_flagged() const { return outliers_total_; }
  /// Modules' d^-s of the last update (accelerometers 0..m-1, gyros m..2m-1), for diagnostics.
  /// With outlier_passes > 1: the distances of the last pass (0 for sensors removed before it).
  std::span<const double> last_leave_one_out() const {
    return {d_loo_.data(), static_cast<size_t>(2 * m_)};
  }

 private:
  PoseFilterStatus Count(PoseFilterStatus s);
  void ResetToSafe();
  PoseFilterStatus RestartFromReadings(std::span<const ModuleReading> readings);
  void InitialCovariance();
  PoseFilterStatus Start(double time_s);
  bool FactorisePrior(bool add_q);
  void ProcessNoise(const Eigen::VectorXd& x, double dt, bool has_commands);
  void ConditionPosterior();
  bool EvaluateSigmaMeasurements();
  void MaterialiseCovariance();
  void SigmaDeviations();
  void TestQuarantinedSensors(std::span<const ModuleReading> readings);
  double OwnDistance(int row) const;
  void UpdateQuarantine();
  void ClearQuarantine();
  // The start-up check of the accelerometers' gravity directions (quarantine.startup_max_angle_rad).
  bool StartupCheck(std::span<const ModuleReading> readings, const ChainShape& shape);
  void ApplyStartupCheck();
  // The sigma point x + deviation (deviation in the permuted order of sigma_prior_'s columns).
  void SigmaPoint(int column, Eigen::Ref<Eigen::VectorXd> out) const;
  // The iterated update's re-linearisations (ekf_iterations, sigma_iterations > 1), after the
  // first update's v_; leaves t_ = X carried to the posterior. False: h or G failed.
  bool IterateUpdate(int na, int iterations, double delta, const Eigen::Matrix3d* ref, const ChainShape* ref_shape);

  PoseFilterOptions options_;
  PoseModel model_;
  OutlierClassifier classifier_;
  int m_, n_, nz_, p_;  // modules, states, measurements, square-root columns
  bool initialized_ = false;
  double time_s_ = 0;
  double dt_s_ = 0;       // of the last prediction (delta of h)
  bool pending_sqrt_ = false;  // P- is held as sqrt_ (X X^T), not yet in p_cov_
  bool have_sigma_ = false;    // sigma_ holds the propagated points of the current prior

  Eigen::VectorXd x_, last_good_x_, q_diag_, x_tmp_;
  Eigen::MatrixXd p_cov_, p_work_, chol_, sqrt_, sigma_, sigma_prior_, f_tmp_;
  Eigen::LLT<Eigen::MatrixXd> llt_p_;
  Eigen::VectorXd wm_, wc_, wc_sqrt_;
  Eigen::MatrixXd unit_sigma_;  // unit sigma points U (n x points); the cycle forms L U without it
  Eigen::VectorXd simplex_inv_s_, acc_;  // SSUKF: 1/sqrt(j (j+1) W1) per row; a column buffer
  double ukf_spread_ = 0;
  long resets_ = 0;
  PoseFilterResetEvent last_reset_;
  PoseFilterResetSink reset_sink_ = nullptr;
  void* reset_context_ = nullptr;
  ChainShape reference_;  // body frame and shape of the posterior mean: the next step's reference
  bool have_reference_ = false;
  // Measurement side.
  Eigen::VectorXd z_, z_hat_, r_diag_, resid_, u_, v_, ytr_;
  Eigen::VectorXd z_iter_, v_prev_, row_weight_;  // IEKF: h(x_i), the previous step, R^-1/2 per active row
  int last_iterations_ = 0;
  Eigen::MatrixXd z_sigma_, h_, y_, g_, b_, t_;
  Eigen::LLT<Eigen::MatrixXd> llt_g_;
  std::array<int, kMaxPoseMeasurements> active_{};
  int last_active_ = 0;
  std::array<PoseShapes, 3> shapes_{};
  PoseShapes mean_shapes_{};
  Eigen::MatrixXd z_scratch_;
  std::array<double, kMaxSensors> d_loo_{};
  std::array<uint8_t, kMaxSensors> sensor_group_{}, sensor_valid_{}, sensor_flag_{}, sensor_removed_{};
  std::array<uint8_t, kMaxModules> outlier_flags_{};
  std::array<uint8_t, kMaxModules> missing_{};
  std::array<double, kMaxModules> unmeasured_s_{};  // how long each encoder has been missing
  // Quarantine state: per sensor (accelerometers 0..m-1, gyros m..2m-1) the flags of its last
  // tested updates (bit 0 the latest) and its consecutive consistent updates while quarantined.
  std::array<uint32_t, kMaxSensors> flag_history_{};
  std::array<int, kMaxSensors> consistent_updates_{};
  std::array<uint8_t, kMaxModules> quarantine_bits_{};
  long startup_quarantines_ = 0;
  std::array<uint8_t, kMaxModules> startup_outside_{};  // the last start-up check's verdicts
  bool startup_pending_ = false;  // within quarantine.startup_window_s of the start
  double start_time_s_ = 0;
  int quarantined_now_ = 0;
  long quarantines_total_ = 0;
  long releases_total_ = 0;
  int last_outliers_ = 0;
  double last_nis_ = 0;
  double inconsistent_since_s_ = -1;  // time of the first of the current run of high-NIS updates; -1: none
  std::array<long, kPoseFilterStatusCount> counts_{};
  long repairs_ = 0;
  long outliers_total_ = 0;
};

}  // namespace snake::estimators
