#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "snake/estimators/gait_function.h"

// Gait-parameter EKF, "running gaits in reverse" (thesis 3.1.2; spec thesis_gaits_compliance.md
// section 3, "the gait spec"): fits the parameters alpha of the gait in use, and their first
// derivatives, to the measured joint angles of the m modules.
//
//   state        x = [alpha; alpha'] (2p), STACKED order (3.5, 3.11; reading 4 of gait spec 6)
//   process      alpha- = alpha + alpha' dt                          (3.6)
//                alpha'- = lambda alpha' + (1 - lambda) alpha'_cmd     (3.7), lambda = 0.5
//   Jacobian F   [[I, dt I], [0, I]] (thesis form, reading 3); option: [[I, dt I], [0, lambda I]]
//   noise Q      per parameter psi [[dt^3/3, dt^2/2], [dt^2/2, dt]] (3.10-3.11, reading 5),
//                psi of Table 5.2; P- = F P F^T + Q (reading 19)
//   measurement  z = theta_1..m = g(alpha-) (3.12-3.13): GaitFunction, analytic H (3.8, 3.14);
//                H's alpha' columns are zero; R = 1e-4 rad^2 I
//
// The update is the standard EKF's, computed in parameter space (p <= 8) instead of
// measurement space (m <= 64): with R diagonal, W = Ha^T R^-1 Ha and b = Ha^T R^-1 y, and with
// Paa- = L L^T, the Woodbury identity gives Ha^T S^-1 Ha = W - W L A^-1 L^T W and
// Ha^T S^-1 y = b - W L A^-1 L^T b, A = I + L^T W L (eigenvalues >= 1). The mean and covariance
// are those of K = P- H^T S^-1 exactly, at O(m p^2) instead of O(m^3), and dropping a missing
// joint's row is skipping it.
//
// Update() never throws or allocates (all matrices have fixed maximum sizes); it returns a
// status, counted per reason.
namespace snake::estimators {

inline constexpr int kMaxGaitStates = 2 * kMaxGaitParameters;

/// Process-noise spectral densities psi of each parameter's second derivative, in
/// (parameter unit)^2 / s^3 (gait spec 3.5, reading 17: the Table 5.2 numbers are used as given).
struct GaitProcessNoise {
  // Table 5.2 (pipe navigation). kHelix and kPipeCrawl use the gamma, A, nu rows (gait spec 3.5).
  double gamma_cycles2_per_s3 = 1e-3;
  double amplitude_per_s3 = 1e-2;       // (rad)^2/s^3 (helix) or (rad/SL)^2/s^3 (pipe)
  double nu_per_s3 = 1e-4;              // (cycles/module)^2/s^3 or (cycles/SL)^2/s^3
  double bend_amplitude_rad2_per_SL2_s3 = 1e-2;
  double bend_direction_rad2_per_s3 = 1e-5;
  double bend_location_SL2_per_s3 = 1e-3;
  double bend_width_SL2_per_s3 = 1e-4;
  // kSerpenoid: the thesis has no table (interpretation). gamma and nu take the Table 5.2 rows
  // converted from cycles to rad (x (2 pi)^2); amplitudes the A row; offsets 1e-3; delta, a
  // phase relation normally held constant like phi, the phi row.
  double serp_gamma_rad2_per_s3 = 1e-3 * 39.47841760435743;
  double serp_offset_rad2_per_s3 = 1e-3;
  double serp_amplitude_rad2_per_s3 = 1e-2;
  double serp_nu_rad2_per_module2_s3 = 1e-4 * 39.47841760435743;
  double serp_delta_rad2_per_s3 = 1e-5;
};

enum class GaitProcessJacobian : uint8_t {
  kThesis = 0,  // (3.9): lower-right block I (the default, reading 3)
  kExact = 1,   // the exact Jacobian of (3.7): lower-right block lambda I
};

enum class MissingJoints : uint8_t {
  kDropRows = 0,          // delete the missing rows of z, h, H, R (default)
  kInflateVariance = 1,   // the thesis's trick (4.2.7): z_i = 0, R_ii = missing_joint_variance_rad2
};

struct GaitParameterEkfOptions {
  GaitFunctionOptions gait;
  GaitProcessNoise process_noise;
  /// (3.7): weight of the previous rate against the commanded rate (0.5 in all thesis tests;
  /// the opposite of Ch. 4's convention, reading 18).
  double mixing_lambda = 0.5;
  GaitProcessJacobian process_jacobian = GaitProcessJacobian::kThesis;
  /// R (3.6): independent equal encoder noise, sigma 0.01 rad.
  double joint_variance_rad2 = 1e-4;
  MissingJoints missing_joints = MissingJoints::kDropRows;
  double missing_joint_variance_rad2 = 1e6;
  /// P0 on every state when Reset() gets no variances ("moderate, 1e-2 per unit^2", gait spec 3.7).
  double default_initial_variance = 1e-2;
  /// Bounds and wrapping, applied to the mean after each prediction and update.
  /// gamma is an unwrapped odometer (gait spec 2.4, E9); true wraps it to [0, 1) cycles
  /// ([0, 2 pi) for a phase in rad).
  bool wrap_phase = false;
  /// phi (pipe bend direction, Fig. 5.8) and delta (serpenoid) wrapped to [-pi, pi): the
  /// joint angles are 2 pi-periodic in both. mu is never bounded (gait spec P4).
  bool wrap_angles = true;
  /// sigma (pipe bend width) is clamped from below: the Gaussian is singular at 0.
  double min_bend_width_SL = 0.01;
};

enum class GaitEkfStatus : uint8_t {
  kOk = 0,
  kNoJoints,                    // every joint missing: predicted only
  kResetCovariance,             // updated covariance not positive definite or not finite:
                                // reset to the prior (the predicted mean) with P0
  kNotInitialized,              // Update() before Reset()
  kRejectedNonFinite,           // NaN or infinite time, present joint angle or command
  kRejectedDt,                  // time went backwards (dt < 0)
  kRejectedDuplicateTimestamp,  // dt == 0
  kRejectedSize,                // a span not of m joints or p parameters
};
inline constexpr std::size_t kNumGaitEkfStatuses = 8;
std::string_view ToString(GaitEkfStatus s);
/// The sample moved the filter to its time (the estimate is valid there).
inline bool Accepted(GaitEkfStatus s) {
  return s == GaitEkfStatus::kOk || s == GaitEkfStatus::kNoJoints || s == GaitEkfStatus::kResetCovariance;
}

/// One feedback sample of the chain.
struct GaitMeasurement {
  double time_s = 0;
  std::span<const double> joint_angles_rad;  // m entries
  /// m entries, false = missing (its angle is not read); empty = all present.
  std::span<const bool> joint_present;
};

/// What was commanded at this step, for the mixing of (3.7). rates_per_s (p entries), when
/// given, is alpha'_cmd; otherwise params (p entries) is alpha_cmd and the filter differentiates
/// it against the previous step's, angle parameters unwrapped (gait spec 3.3, 5.4). With
/// neither, or on the first step with params only, alpha'_cmd = alpha' (no mixing: pure
/// constant velocity; interpretation for an estimator fed no commands).
struct GaitCommand {
  std::span<const double> params;
  std::span<const double> rates_per_s;
};

using GaitStateVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxGaitStates, 1>;
using GaitStateMatrix =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxGaitStates, kMaxGaitStates>;

class GaitParameterEkf {
 public:
  /// @throws std::invalid_argument naming the bad option (GaitFunctionOptions' too).
  explicit GaitParameterEkf(const GaitParameterEkfOptions& options = {});

  /// Starts the filter at time_s with the given parameters and rates (p each; gait spec 3.7:
  /// "start from the commands") and P0 = diag(initial_variance) (2p entries, stacked) or
  /// default_initial_variance. Allocation-free.
  /// @throws std::invalid_argument on wrong sizes or non-finite / non-positive values.
  void Reset(double time_s, std::span<const double> params, std::span<const double> rates_per_s,
             std::span<const double> initial_variance = {});

  /// One predict + update step to measurement.time_s. Never throws or allocates. A rejected
  /// sample changes nothing but the counts.
  GaitEkfStatus Update(const GaitMeasurement& measurement, const GaitCommand& command = {});

  // Estimate.
  bool initialized() const { return initialized_; }
  double time_s() const { return time_s_; }
  int parameter_count() const { return p_; }
  int state_size() const { return 2 * p_; }
  std::span<const double> params() const { return {x_.data(), static_cast<std::size_t>(p_)}; }
  std::span<const double> rates_per_s() const { return {x_.data() + p_, static_cast<std::size_t>(p_)}; }
  const GaitStateVector& state() const { return x_; }
  const GaitStateMatrix& covariance() const { return P_; }
  double ParameterSigma(int i) const;
  double RateSigma(int i) const;
  /// Normalised innovation squared y^T S^-1 y of the last update and its number of joints.
  double nis() const { return nis_; }
  int used_joints() const { return used_joints_; }

  GaitEkfStatus last_status() const { return last_; }
  uint64_t count(GaitEkfStatus s) const { return counts_[static_cast<std::size_t>(s)]; }

  // The models, public for tests and for the gaits library.
  const GaitFunction& gait() const { return gait_; }
  const GaitParameterEkfOptions& options() const { return options_; }
  /// psi of parameter i (GaitProcessNoise mapped to the model).
  double Psi(int i) const { return psi_[static_cast<std::size_t>(i)]; }
  /// F and Q for a step dt (stacked order).
  /// With mixing false (no command), alpha'_cmd = alpha' and the exact lower-right block is I.
  void ProcessJacobian(double dt_s, GaitStateMatrix* F, bool mixing = true) const;
  void ProcessNoise(double dt_s, GaitStateMatrix* Q) const;
  /// The process model's mean (3.6-3.7), bounds not applied.
  void PredictMean(const GaitStateVector& x, std::span<const double> commanded_rates_per_s, double dt_s,
                   GaitStateVector* out) const;

 private:
  using ParamVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxGaitParameters, 1>;
  using ParamMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxGaitParameters,
                                    kMaxGaitParameters>;
  using CrossMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxGaitStates,
                                    kMaxGaitParameters>;

  GaitEkfStatus Finish(GaitEkfStatus s);
  void ApplyBounds(GaitStateVector* x) const;
  double WrapDifference(int i, double d) const;

  GaitParameterEkfOptions options_;
  GaitFunction gait_;
  int m_ = 0;
  int p_ = 0;
  std::array<double, kMaxGaitParameters> psi_{};
  std::array<bool, kMaxGaitParameters> is_angle_{};  // 2 pi-periodic: phi, delta
  int phase_index_ = 0;
  double phase_period_ = 1.0;
  int width_index_ = -1;  // sigma, clamped from below

  // State.
  bool initialized_ = false;
  double time_s_ = 0;
  GaitStateVector x_;
  GaitStateMatrix P_;
  GaitStateMatrix P0_;
  std::array<double, kMaxGaitParameters> prev_cmd_{};
  bool have_prev_cmd_ = false;
  double nis_ = 0;
  int used_joints_ = 0;
  GaitEkfStatus last_ = GaitEkfStatus::kNotInitialized;
  std::array<uint64_t, kNumGaitEkfStatuses> counts_{};

  // Work space (sized at construction; fixed maximum sizes, so nothing allocates).
  GaitStateMatrix F_, Q_, FP_, P_pred_;
  GaitStateVector x_pred_;
  GaitJacobian H_;
  std::array<double, kMaxGaitJoints> h_{};
  std::array<double, kMaxGaitParameters> cmd_rates_{};
  ParamMatrix W_, L_, WL_, T_, Z_, A_;
  ParamVector b_, v_, u_;
  CrossMatrix PZ_;
  Eigen::LLT<ParamMatrix> llt_m_;
  Eigen::LLT<ParamMatrix> llt_a_;
  Eigen::LLT<GaitStateMatrix> llt_p_;
};

}  // namespace snake::estimators
