#include "snake/estimators/pose_filter.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "snake/common/assert.h"

namespace snake::estimators {
namespace {

// Squared norm raised to exponent/2 (exponent 2: the squared value itself, no pow()).
double Power(double squared, double exponent) {
  return exponent == 2.0 ? squared : std::pow(squared, 0.5 * exponent);
}

// Beyond this magnitude a state or square-root entry counts as diverged: its square (a
// covariance entry) would overflow.
constexpr double kDivergenceBound = 1e100;

bool Bounded(const Eigen::Ref<const Eigen::MatrixXd>& a) {
  return a.allFinite() && a.cwiseAbs().maxCoeff() < kDivergenceBound;
}

// An angle in (-pi, pi] (std::remainder alone rounds ties to even: 3 pi would give -pi).
double WrapAngle(double a) {
  a = std::remainder(a, 2 * std::numbers::pi);
  return a <= -std::numbers::pi ? a + 2 * std::numbers::pi : a;
}

// `angle` moved by whole turns to the turn nearest `reference`.
double NearestTurn(double angle, double reference) { return reference + std::remainder(angle - reference, 2 * std::numbers::pi); }

bool Finite(const Eigen::Vector3d& v) { return std::isfinite(v(0)) && std::isfinite(v(1)) && std::isfinite(v(2)); }

// The geodesic chart of the unit quaternions (QuaternionChart::kGeodesic) at a unit q.
// Exp_q(t) = cos|t| q + sin|t| t/|t|, t first projected onto q's tangent space.
Eigen::Vector4d ExpAt(const Eigen::Vector4d& q, const Eigen::Vector4d& dq) {
  const Eigen::Vector4d t = dq - q.dot(dq) * q;
  const double a = t.norm();
  if (a < 1e-12) return (q + t).normalized();
  return std::cos(a) * q + (std::sin(a) / a) * t;
}

// Log_q(p): the tangent vector at q of length acos(q.p) toward p (p's sign chosen nearer q: p
// and -p are the same rotation).
Eigen::Vector4d LogAt(const Eigen::Vector4d& q, Eigen::Vector4d p) {
  p.normalize();
  double c = q.dot(p);
  if (c < 0) {
    p = -p;
    c = -c;
  }
  const Eigen::Vector4d t = p - c * q;
  const double s = t.norm();
  if (s < 1e-15) return t;
  return (std::atan2(s, c) / s) * t;
}

// Parallel transport of tangent vectors along the geodesic from q along the tangent t (to
// Exp_q(t)): v -> v + (u.v) ((cos|t| - 1) u - sin|t| q), u = t/|t|.
Eigen::Matrix4d TransportAlong(const Eigen::Vector4d& q, const Eigen::Vector4d& dq) {
  const Eigen::Vector4d t = dq - q.dot(dq) * q;
  const double a = t.norm();
  if (a < 1e-15) return Eigen::Matrix4d::Identity();
  const Eigen::Vector4d u = t / a;
  return Eigen::Matrix4d::Identity() + ((std::cos(a) - 1) * u - std::sin(a) * q) * u.transpose();
}

// Carries the q rows of a square-root factor along the geodesic (rows <- transport rows), through
// a fixed-size buffer: no aliasing, no allocation.
void TransportQuaternionRows(const Eigen::Matrix4d& transport, Eigen::MatrixXd* t) {
  const Eigen::Matrix<double, 4, Eigen::Dynamic, 0, 4, 2 * kMaxPoseStates + 1> rows =
      transport * t->middleRows<4>(kQuaternionState);
  t->middleRows<4>(kQuaternionState) = rows;
}

// Sensor s of Algorithm 1 and the quarantine (accelerometers 0..m-1, gyros m..2m-1): its
// module, its first measurement row, its ReadingMissing bit and its outlier_flags() bit.
struct SensorIndex {
  size_t module;
  int row;
  uint8_t missing_bit;
  uint8_t flag_bit;
};
SensorIndex Sensor(int m, int s) {
  const int module = s % m;
  const bool accel = s < m;
  return {static_cast<size_t>(module), accel ? AccelRow(m, module) : GyroRow(m, module),
          accel ? kMissingAccel : kMissingGyro, static_cast<uint8_t>(accel ? 1 : 2)};
}

}  // namespace

PoseFilterOptions RefinedPoseFilter(PoseFilterOptions o) {
  o.noise.command_rate_sigma_rad_s = 0.5;
  o.model.gyro_difference = GyroDifference::kCentral;
  o.model.shape_step_s = 0.01;
  o.quarantine.enabled = true;
  o.wrap_joint_angles = true;
  o.joint_limit_rad = 1.67;  // the SEA Snake's +-1.57 rad (shared notes) and 0.1 rad of margin
  // Chosen on the accuracy benchmark (EST-5, module 7 removed; its joint's bias while
  // sidewinding reached 8.0 deg against a 0.4 deg sigma): 1.5 / 2 / 2.5 / 3 deg put 89.9 /
  // 95.3 / 97.1 / 98.6 % of its samples inside 3 sigma, at a Table 4.4 yaw of 13.3 / 15.8 /
  // 20.9 / 25.5 deg (11.0 without). 2.5 keeps a margin on the 95 % band for less yaw than 3.
  o.unmeasured_joint_sigma_floor_rad = 2.5 * std::numbers::pi / 180.0;
  return o;
}

std::string_view PoseFilterKindName(PoseFilterKind kind) {
  switch (kind) {
    case PoseFilterKind::kEkf: return "ekf";
    case PoseFilterKind::kUkf: return "ukf";
    case PoseFilterKind::kSsukf: return "ssukf";
  }
  return "?";
}

std::string_view PoseFilterStatusName(PoseFilterStatus status) {
  switch (status) {
    case PoseFilterStatus::kOk: return "ok";
    case PoseFilterStatus::kPredictOnly: return "predict only (all modules missing)";
    case PoseFilterStatus::kNotInitialized: return "not initialized";
    case PoseFilterStatus::kRejectedNonFinite: return "rejected: non-finite input";
    case PoseFilterStatus::kRejectedDt: return "rejected: dt < 0, < min_dt_s or > max_dt_s";
    case PoseFilterStatus::kRejectedDuplicateTimestamp: return "rejected: duplicated timestamp";
    case PoseFilterStatus::kRejectedSize: return "rejected: wrong size";
    case PoseFilterStatus::kResetNonFiniteState: return "reset: non-finite state";
    case PoseFilterStatus::kResetFactorisation: return "reset: factorisation failed";
    case PoseFilterStatus::kResetModelFailure: return "reset: measurement model failed";
    case PoseFilterStatus::kResetInconsistent: return "reset: innovations inconsistent";
  }
  return "?";
}

PoseFilter::PoseFilter(const PoseFilterOptions& options)
    : options_(options),
      model_(options.model),
      classifier_(options.outlier),
      m_(model_.module_count()),
      n_(model_.state_size()),
      nz_(model_.measurement_size()) {
  const auto& o = options;
  ThrowUnless(PoseFilterKindName(o.kind) != "?", "PoseFilterOptions::kind is not a PoseFilterKind");
  ThrowUnless(o.missing_data == MissingDataMode::kRemove || o.missing_data == MissingDataMode::kInflateZeroInnovation ||
                  o.missing_data == MissingDataMode::kInflateZeroValue,
              "PoseFilterOptions::missing_data is not a MissingDataMode");
  ThrowUnless(o.quaternion_chart == QuaternionChart::kGeodesic || o.quaternion_chart == QuaternionChart::kAdditive,
              "PoseFilterOptions::quaternion_chart is not a QuaternionChart");
  // NaN would pass the weight checks below (max(NaN, 0) is 0 or NaN) and reset every step.
  ThrowUnless(std::isfinite(o.ukf_beta) && std::isfinite(o.ukf_kappa) && std::isfinite(o.ssukf_beta),
              "PoseFilterOptions: ukf_beta, ukf_kappa and ssukf_beta must be finite");
  ThrowUnless(std::isfinite(o.inflated_variance) && o.inflated_variance > 0,
              "PoseFilterOptions::inflated_variance must be > 0");
  ThrowUnless(std::isfinite(o.ekf_jacobian_step) && o.ekf_jacobian_step > 0,
              "PoseFilterOptions::ekf_jacobian_step must be > 0");
  ThrowUnless(o.ekf_iterations >= 1 && o.ekf_iterations <= 100, "PoseFilterOptions::ekf_iterations must be in 1..100");
  ThrowUnless(std::isfinite(o.divergence_nis_per_row) && o.divergence_nis_per_row >= 0,
              "PoseFilterOptions::divergence_nis_per_row must be finite and >= 0 (0: off)");
  ThrowUnless(std::isfinite(o.divergence_after_s) && o.divergence_after_s >= 0,
              "PoseFilterOptions::divergence_after_s must be finite and >= 0");
  ThrowUnless(o.sigma_iterations >= 1 && o.sigma_iterations <= 100,
              "PoseFilterOptions::sigma_iterations must be in 1..100");
  ThrowUnless(std::isfinite(o.iteration_tolerance) && o.iteration_tolerance >= 0,
              "PoseFilterOptions::iteration_tolerance must be >= 0");
  ThrowUnless(std::isfinite(o.quaternion_radial_variance) && o.quaternion_radial_variance > 0,
              "PoseFilterOptions::quaternion_radial_variance must be > 0");
  ThrowUnless(std::isfinite(o.max_dt_s) && o.max_dt_s > 0, "PoseFilterOptions::max_dt_s must be > 0");
  ThrowUnless(std::isfinite(o.min_dt_s) && o.min_dt_s >= 0 && o.min_dt_s < o.max_dt_s,
              "PoseFilterOptions::min_dt_s must be in [0, max_dt_s)");
  ThrowUnless(o.outlier_passes >= 1 && o.outlier_passes <= 2 * kMaxModules,
              "PoseFilterOptions::outlier_passes must be in 1.." + std::to_string(2 * kMaxModules));
  const auto& qo = o.quarantine;
  ThrowUnless(qo.window >= 1 && qo.window <= 32,
              "PoseFilterOptions::quarantine.window = " + std::to_string(qo.window) + " must be in 1..32 updates");
  ThrowUnless(qo.flags >= 1 && qo.flags <= qo.window, "PoseFilterOptions::quarantine.flags = " +
                                                          std::to_string(qo.flags) + " must be in 1..window (" +
                                                          std::to_string(qo.window) + ")");
  ThrowUnless(std::isfinite(qo.release_threshold) && qo.release_threshold > 0,
              "PoseFilterOptions::quarantine.release_threshold must be finite and > 0");
  ThrowUnless(std::isfinite(qo.latch_threshold) && qo.latch_threshold >= qo.release_threshold,
              "PoseFilterOptions::quarantine.latch_threshold must be finite and >= release_threshold");
  ThrowUnless(qo.release_updates >= 1 && qo.release_updates <= 100000,
              "PoseFilterOptions::quarantine.release_updates = " + std::to_string(qo.release_updates) +
                  " must be in 1..100000");
  ThrowUnless(std::isfinite(qo.startup_max_angle_rad) && qo.startup_max_angle_rad >= 0 &&
                  qo.startup_max_angle_rad < std::numbers::pi,
              "PoseFilterOptions::quarantine.startup_max_angle_rad = " + std::to_string(qo.startup_max_angle_rad) +
                  " must be in [0, pi) rad (0: no start-up check)");
  ThrowUnless(std::isfinite(o.unmeasured_joint_sigma_floor_rad) && o.unmeasured_joint_sigma_floor_rad >= 0 &&
                  std::isfinite(o.unmeasured_joint_floor_after_s) && o.unmeasured_joint_floor_after_s >= 0,
              "PoseFilterOptions::unmeasured_joint_sigma_floor_rad and unmeasured_joint_floor_after_s must be finite "
              "and >= 0");
  ThrowUnless(std::isfinite(o.joint_limit_rad) && o.joint_limit_rad >= 0,
              "PoseFilterOptions::joint_limit_rad = " + std::to_string(o.joint_limit_rad) +
                  " must be finite and >= 0 rad (0: no limit)");
  ThrowUnless(std::isfinite(qo.startup_window_s) && qo.startup_window_s >= 0,
              "PoseFilterOptions::quarantine.startup_window_s = " + std::to_string(qo.startup_window_s) +
                  " must be finite and >= 0 s");
  const auto& nz = o.noise;
  for (double v : {nz.world_accel_m2_s5, nz.angular_accel_rad2_s5, nz.joint_accel_rad2_s5, nz.angular_accel_gain_per_s,
                   nz.angular_rate_gain_per_s3, nz.joint_accel_gain_per_s, nz.joint_rate_gain_per_s3,
                   nz.accel_per_gyro_m2_s2}) {
    ThrowUnless(std::isfinite(v) && v >= 0, "PoseNoiseOptions: process noise densities and gains must be >= 0");
  }
  for (double v : {nz.encoder_rad2, nz.accel_m2_s4, nz.gyro_rad2_s2}) {
    ThrowUnless(std::isfinite(v) && v > 0, "PoseNoiseOptions: measurement variances must be > 0");
  }
  ThrowUnless(std::isfinite(nz.exponent) && nz.exponent > 0, "PoseNoiseOptions::exponent must be > 0");
  ThrowUnless(std::isfinite(nz.command_rate_sigma_rad_s) && nz.command_rate_sigma_rad_s >= 0,
              "PoseNoiseOptions::command_rate_sigma_rad_s must be finite and >= 0");
  ThrowUnless(nz.command_rate_sigma_rad_s == 0 || o.model.command_blend < 1,
              "PoseNoiseOptions::command_rate_sigma_rad_s > 0 needs PoseModelOptions::command_blend < 1 "
              "(a blend of 1 overwrites the rate with the command)");
  for (double v : {o.initial_accel_sigma_m_s2, o.initial_attitude_sigma, o.initial_rate_sigma_rad_s,
                   o.initial_angular_accel_sigma_rad_s2, o.initial_joint_sigma_rad, o.initial_joint_rate_sigma_rad_s,
                   o.initial_joint_accel_sigma_rad_s2}) {
    ThrowUnless(std::isfinite(v) && v > 0, "PoseFilterOptions: initial sigmas must be > 0");
  }
  const int n = n_;
  int points = 0;
  if (o.kind == PoseFilterKind::kEkf) {
    p_ = n;
  } else if (o.kind == PoseFilterKind::kUkf) {
    const double lam = o.ukf_alpha * o.ukf_alpha * (n + o.ukf_kappa) - n;
    ThrowUnless(std::isfinite(lam) && n + lam > 0, "PoseFilterOptions: ukf_alpha^2 (n + ukf_kappa) must be > 0");
    points = 2 * n + 1;
    wm_.resize(points);
    wc_.resize(points);
    wm_.setConstant(1 / (2 * (n + lam)));
    wc_ = wm_;
    wm_(0) = lam / (n + lam);
    wc_(0) = wm_(0) + 1 - o.ukf_alpha * o.ukf_alpha + o.ukf_beta;
    // The square-root update needs P- = X X^T: non-negative covariance weights (spec 4.7 warns
    // against the small alpha that makes W0 large and negative).
    ThrowUnless(wc_(0) >= 0, "PoseFilterOptions: the UKF centre covariance weight " + std::to_string(wc_(0)) +
                                 " is negative; use ukf_alpha closer to 1 or a larger ukf_beta/ukf_kappa");
    unit_sigma_ = Eigen::MatrixXd::Zero(n, points);
    const double spread = std::sqrt(n + lam);
    ukf_spread_ = spread;
    for (int j = 0; j < n; ++j) {
      unit_sigma_(j, 1 + j) = spread;
      unit_sigma_(j, 1 + n + j) = -spread;
    }
    p_ = points;
  } else {
    ThrowUnless(std::isfinite(o.ssukf_w0) && o.ssukf_w0 >= 0 && o.ssukf_w0 < 1,
                "PoseFilterOptions::ssukf_w0 must be in [0, 1)");
    ThrowUnless(std::isfinite(o.ssukf_alpha) && o.ssukf_alpha > 0 && o.ssukf_alpha <= 1,
                "PoseFilterOptions::ssukf_alpha must be in (0, 1]");
    points = n + 2;
    const double w1 = (1 - o.ssukf_w0) / (n + 1);
    // The scaled transformation (Julier 2002) of the simplex set: points chi_0 + alpha (chi_i -
    // chi_0), weights W_i / alpha^2 and W_0 / alpha^2 + 1 - 1/alpha^2; the centre's covariance
    // weight adds 1 - alpha^2 + beta and is clipped at 0 (the square-root update needs
    // non-negative covariance weights; the centre deviation is zero for the prior, so the unit
    // moments stay exact). alpha = 1, beta = 0 is the plain simplex.
    const double a2 = o.ssukf_alpha * o.ssukf_alpha;
    wm_ = Eigen::VectorXd::Constant(points, w1 / a2);
    wm_(0) = o.ssukf_w0 / a2 + 1 - 1 / a2;
    wc_ = wm_;
    wc_(0) = std::max(wm_(0) + 1 - a2 + o.ssukf_beta, 0.0);
    // Julier's spherical simplex (spec 4.7), built dimension by dimension: row j-1 is added at
    // step j; column i is nonzero from row i-2 on.
    unit_sigma_ = Eigen::MatrixXd::Zero(n, points);
    unit_sigma_(0, 1) = -1 / std::sqrt(2 * w1);
    unit_sigma_(0, 2) = 1 / std::sqrt(2 * w1);
    simplex_inv_s_.resize(n);
    for (int r = 0; r < n; ++r) simplex_inv_s_(r) = o.ssukf_alpha / std::sqrt((r + 1.0) * (r + 2.0) * w1);
    for (int j = 2; j <= n; ++j) {
      const double s = std::sqrt(j * (j + 1) * w1);
      for (int i = 1; i <= j; ++i) unit_sigma_(j - 1, i) = -1 / s;
      unit_sigma_(j - 1, j + 1) = j / s;
    }
    unit_sigma_ *= o.ssukf_alpha;
    p_ = points;
  }
  if (points > 0) {
    wc_sqrt_ = wc_.cwiseSqrt();
    sigma_.resize(n, points);
    sigma_prior_.resize(n, points);
    z_sigma_.resize(nz_, points);
  } else {
    z_sigma_.resize(nz_, n);  // H
  }
  x_ = Eigen::VectorXd::Zero(n);
  x_(kQuaternionState) = 1;
  last_good_x_ = x_;
  q_diag_ = Eigen::VectorXd::Zero(n);
  x_tmp_ = Eigen::VectorXd::Zero(n);
  acc_ = Eigen::VectorXd::Zero(n);
  p_cov_ = Eigen::MatrixXd::Identity(n, n);
  p_work_ = Eigen::MatrixXd::Zero(n, n);
  chol_ = Eigen::MatrixXd::Zero(n, n);
  f_tmp_ = Eigen::MatrixXd::Zero(n, n);
  sqrt_ = Eigen::MatrixXd::Zero(n, p_);
  t_ = Eigen::MatrixXd::Zero(n, p_);
  // compute() on an identity sizes the factor and sets its info: moving a sized but
  // uncomputed LLT in reads its uninitialised info (UBSan: invalid ComputationInfo).
  llt_p_.compute(Eigen::MatrixXd::Identity(n, n));
  z_ = Eigen::VectorXd::Zero(nz_);
  z_hat_ = Eigen::VectorXd::Zero(nz_);
  z_iter_ = Eigen::VectorXd::Zero(nz_);
  row_weight_ = Eigen::VectorXd::Zero(nz_);
  v_prev_ = Eigen::VectorXd::Zero(p_);
  r_diag_ = Eigen::VectorXd::Zero(nz_);
  resid_ = Eigen::VectorXd::Zero(nz_);
  u_ = Eigen::VectorXd::Zero(nz_);
  v_ = Eigen::VectorXd::Zero(p_);
  ytr_ = Eigen::VectorXd::Zero(p_);
  h_ = Eigen::MatrixXd::Zero(nz_, p_);
  y_ = Eigen::MatrixXd::Zero(nz_, p_);
  g_ = Eigen::MatrixXd::Zero(p_, p_);
  b_ = Eigen::MatrixXd::Zero(p_, nz_);
  llt_g_.compute(Eigen::MatrixXd::Identity(p_, p_));
  z_scratch_ = Eigen::MatrixXd::Zero(nz_, 2);
  for (int i = 0; i < m_; ++i) {
    sensor_group_[static_cast<size_t>(i)] = 0;       // accelerometers
    sensor_group_[static_cast<size_t>(m_ + i)] = 1;  // gyros
  }
}

PoseFilterStatus PoseFilter::Count(PoseFilterStatus s) {
  ++counts_[static_cast<size_t>(s)];
  if (s == PoseFilterStatus::kResetNonFiniteState || s == PoseFilterStatus::kResetFactorisation ||
      s == PoseFilterStatus::kResetModelFailure || s == PoseFilterStatus::kResetInconsistent) {
    last_reset_ = {time_s_, s, resets_};
    ++resets_;
    if (reset_sink_ != nullptr) reset_sink_(reset_context_, last_reset_);
  }
  return s;
}

void PoseFilter::InitialCovariance() {
  const auto& o = options_;
  const int m = m_;
  p_cov_.setZero();
  auto set = [&](int first, int count, double sigma) {
    for (int k = 0; k < count; ++k) p_cov_(first + k, first + k) = sigma * sigma;
  };
  set(kAccelState, 3, o.initial_accel_sigma_m_s2);
  set(kQuaternionState, 4, o.initial_attitude_sigma);
  set(kRateState, 3, o.initial_rate_sigma_rad_s);
  set(kAngularAccelState, 3, o.initial_angular_accel_sigma_rad_s2);
  set(kJointState, m, o.initial_joint_sigma_rad);
  set(JointRateState(m), m, o.initial_joint_rate_sigma_rad_s);
  set(JointAccelState(m), m, o.initial_joint_accel_sigma_rad_s2);
}

PoseFilterStatus PoseFilter::Initialize(double time_s, std::span<const ModuleReading> readings) {
  if (readings.size() != static_cast<size_t>(m_)) return Count(PoseFilterStatus::kRejectedSize);
  if (!std::isfinite(time_s)) return Count(PoseFilterStatus::kRejectedNonFinite);
  for (const auto& r : readings) {
    if (((r.missing & kMissingEncoder) == 0 && !std::isfinite(r.joint_rad)) ||
        ((r.missing & kMissingAccel) == 0 && !Finite(r.accel_m_s2))) {
      return Count(PoseFilterStatus::kRejectedNonFinite);
    }
  }
  // The new state is built in x_tmp_ and taken only once its shape is known: a rejection
  // leaves the filter as it was.
  x_tmp_.setZero();
  for (int i = 0; i < m_; ++i) {
    const auto& r = readings[static_cast<size_t>(i)];
    x_tmp_(kJointState + i) = (r.missing & kMissingEncoder) == 0 ? r.joint_rad : 0.0;
  }
  x_tmp_(kQuaternionState) = 1;
  if (model_.ComputeShapes(x_tmp_, nullptr, 0.05, kShapeCentre, &mean_shapes_) != ChainStatus::kOk) {
    return Count(PoseFilterStatus::kRejectedNonFinite);
  }
  x_ = x_tmp_;
  // Start-up check (quarantine.startup_max_angle_rad): the IMUs it finds are quarantined after
  // Start() cleared the quarantine, and left out of the initial attitude.
  ClearQuarantine();  // judged afresh, as Start() does
  const bool checked = StartupCheck(readings, mean_shapes_.shape[0]);
  // Mean accelerometer direction (the ones the check kept): the smallest rotation taking it to
  // world z gives roll and pitch (yaw is unobservable and left to that choice).
  Eigen::Vector3d up_b = Eigen::Vector3d::Zero();
  for (int i = 0; i < m_; ++i) {
    const auto& r = readings[static_cast<size_t>(i)];
    if ((r.missing & kMissingAccel) == 0 && startup_outside_[static_cast<size_t>(i)] == 0) {
      up_b += mean_shapes_.shape[0].rotation[static_cast<size_t>(i)] * r.accel_m_s2;
    }
  }
  if (up_b.norm() > 1e-6) {
    const Eigen::Quaterniond v = Eigen::Quaterniond::FromTwoVectors(up_b, options_.model.gravity_m_s2);
    x_.segment<4>(kQuaternionState) << v.w(), v.x(), v.y(), v.z();
  }
  InitialCovariance();
  reference_ = mean_shapes_.shape[0];
  have_reference_ = true;
  const PoseFilterStatus status = Start(time_s);
  if (checked) ApplyStartupCheck();
  return status;
}

// The gravity direction of each present accelerometer that is not quarantined, carried into the
// chassis by `shape`. The encoders present split the chain into segments whose modules' relative
// rotations are known (joint j links modules j and j+1); in each segment of 3 or more such
// directions, the largest set within startup_max_angle_rad of one of them (maximum consensus;
// ties to the lower module) is the reference if it is a strict majority, and the IMUs outside it
// are marked in startup_outside_. `shape` need only be right within each segment. False: no
// segment could vote.
bool PoseFilter::StartupCheck(std::span<const ModuleReading> readings, const ChainShape& shape) {
  startup_outside_.fill(0);
  const auto& qo = options_.quarantine;
  if (!qo.enabled || !options_.outlier_detection || !(qo.startup_max_angle_rad > 0)) return false;
  std::array<Eigen::Vector3d, kMaxModules> up{};
  std::array<uint8_t, kMaxModules> has_up{};
  for (int i = 0; i < m_; ++i) {
    const auto& r = readings[static_cast<size_t>(i)];
    const double norm = r.accel_m_s2.norm();
    if (((r.missing | quarantine_bits_[static_cast<size_t>(i)]) & kMissingAccel) != 0 || !(norm > 1e-6)) continue;
    up[static_cast<size_t>(i)] = shape.rotation[static_cast<size_t>(i)] * (r.accel_m_s2 / norm);
    has_up[static_cast<size_t>(i)] = 1;
  }
  const double cos_max = std::cos(qo.startup_max_angle_rad);
  auto agree = [&](int i, int j) {
    return has_up[static_cast<size_t>(j)] != 0 && up[static_cast<size_t>(i)].dot(up[static_cast<size_t>(j)]) >= cos_max;
  };
  bool voted = false;
  for (int first = 0, last = 0; last < m_; ++last) {
    if (last + 1 < m_ && (readings[static_cast<size_t>(last)].missing & kMissingEncoder) == 0) continue;
    int n = 0, best = -1, best_count = 0;
    for (int i = first; i <= last; ++i) {
      if (has_up[static_cast<size_t>(i)] == 0) continue;
      ++n;
      int count = 0;
      for (int j = first; j <= last; ++j) count += agree(i, j) ? 1 : 0;
      if (count > best_count) best = i, best_count = count;
    }
    if (n >= 3 && 2 * best_count > n) {
      voted = true;
      for (int j = first; j <= last; ++j) {
        startup_outside_[static_cast<size_t>(j)] = has_up[static_cast<size_t>(j)] != 0 && !agree(best, j);
      }
    }
    first = last + 1;
  }
  return voted;
}

// The IMUs the start-up check found: quarantined whole (both sensors share one part and its
// mounting); each is released on its own by TestQuarantinedSensors.
void PoseFilter::ApplyStartupCheck() {
  for (int i = 0; i < m_; ++i) {
    if (startup_outside_[static_cast<size_t>(i)] == 0) continue;
    for (uint8_t bit : {uint8_t{kMissingAccel}, uint8_t{kMissingGyro}}) {
      if ((quarantine_bits_[static_cast<size_t>(i)] & bit) != 0) continue;
      quarantine_bits_[static_cast<size_t>(i)] |= bit;
      consistent_updates_[static_cast<size_t>(bit == kMissingAccel ? i : m_ + i)] = 0;  // Sensor()'s index
      ++quarantined_now_;
      ++quarantines_total_;
    }
    ++startup_quarantines_;
  }
}

PoseFilterStatus PoseFilter::Initialize(double time_s, const Eigen::Ref<const Eigen::VectorXd>& x,
                                        const Eigen::Ref<const Eigen::MatrixXd>& p) {
  if (x.size() != n_ || p.rows() != n_ || p.cols() != n_) return Count(PoseFilterStatus::kRejectedSize);
  if (!std::isfinite(time_s) || !x.allFinite() || !p.allFinite() || x.segment<4>(kQuaternionState).norm() < 1e-9) {
    return Count(PoseFilterStatus::kRejectedNonFinite);
  }
  x_ = x;
  p_cov_ = p;
  have_reference_ = false;
  if (model_.ComputeShapes(x_, nullptr, 0.05, kShapeCentre, &mean_shapes_) != ChainStatus::kOk) {
    return Count(PoseFilterStatus::kRejectedNonFinite);
  }
  reference_ = mean_shapes_.shape[0];
  have_reference_ = true;
  return Start(time_s);
}

PoseFilterStatus PoseFilter::Start(double time_s) {
  ClearQuarantine();  // a new start judges every sensor afresh (a divergence reset keeps it)
  ConditionPosterior();
  inconsistent_since_s_ = -1;
  unmeasured_s_.fill(0);  // a joint's encoder counts as missing from this start on
  time_s_ = time_s;
  start_time_s_ = time_s;
  startup_pending_ = options_.quarantine.enabled && options_.outlier_detection &&
                     options_.quarantine.startup_max_angle_rad > 0;
  dt_s_ = 0;
  initialized_ = true;
  pending_sqrt_ = false;
  have_sigma_ = false;
  last_good_x_ = x_;
  return PoseFilterStatus::kOk;
}

void PoseFilter::ClearQuarantine() {
  flag_history_.fill(0);
  consistent_updates_.fill(0);
  quarantine_bits_.fill(0);
  quarantined_now_ = 0;
}

// A sensor's own innovation distance against the prior, e^T (H P- H^T + R)_ss^-1 e over its 3
// rows from `row`, with the predicted deviations h_ (all 7m rows are predicted, active or not).
// +inf if that 3x3 block is not positive definite.
double PoseFilter::OwnDistance(int row) const {
  Eigen::Matrix3d c = h_.middleRows<3>(row) * h_.middleRows<3>(row).transpose();
  c.diagonal() += r_diag_.segment<3>(row);
  const Eigen::Vector3d e = z_.segment<3>(row) - z_hat_.segment<3>(row);
  const Eigen::LLT<Eigen::Matrix3d> llt(c);
  return llt.info() == Eigen::Success ? e.dot(llt.solve(e)) : std::numeric_limits<double>::infinity();
}

// Each quarantined sensor with a reading: its innovation against the prior, over its 3 rows,
// with S_ss = H_s P- H_s^T + R_s from the predicted deviations h_ (all 7m rows are predicted,
// whether active or not). Released after release_updates consistent updates in a row.
void PoseFilter::TestQuarantinedSensors(std::span<const ModuleReading> readings) {
  const int m = m_;
  const auto& qo = options_.quarantine;
  for (int s = 0; s < 2 * m; ++s) {
    const SensorIndex si = Sensor(m, s);
    if ((quarantine_bits_[si.module] & si.missing_bit) == 0) continue;
    if ((readings[si.module].missing & si.missing_bit) != 0) continue;  // nothing to test: unchanged
    const bool consistent = OwnDistance(si.row) < qo.release_threshold;
    int& run = consistent_updates_[static_cast<size_t>(s)];
    run = consistent ? run + 1 : 0;
    if (run >= qo.release_updates) {
      quarantine_bits_[si.module] &= static_cast<uint8_t>(~si.missing_bit);
      flag_history_[static_cast<size_t>(s)] = 0;
      run = 0;
      --quarantined_now_;
      ++releases_total_;
    }
  }
}

// After Algorithm 1: shift each tested sensor's flag into its history and latch the sensors
// flagged often enough. They are missing from the next update on.
void PoseFilter::UpdateQuarantine() {
  const int m = m_;
  const auto& qo = options_.quarantine;
  const uint32_t mask = qo.window >= 32 ? ~uint32_t{0} : (uint32_t{1} << qo.window) - 1;
  for (int s = 0; s < 2 * m; ++s) {
    const SensorIndex si = Sensor(m, s);
    if ((missing_[si.module] & si.missing_bit) != 0) continue;  // missing or quarantined: not tested
    // A flag counts only for a gross error: a sensor that Algorithm 1 flags because it stands out
    // from the others but is within its own predicted spread (near missing modules, or without
    // encoders, where P is wide) is not latched out (losing it there costs observability).
    // Nor without the module's encoder: the IMUs then carry the shape, and a gross error more
    // likely means the joint estimate is off (e.g. a whole turn, unobservable) than the sensor.
    const bool flagged = (outlier_flags_[si.module] & si.flag_bit) != 0 &&
                         (missing_[si.module] & kMissingEncoder) == 0 && OwnDistance(si.row) > qo.latch_threshold;
    uint32_t& h = flag_history_[static_cast<size_t>(s)];
    h = ((h << 1) | (flagged ? 1u : 0u)) & mask;
    if (std::popcount(h) >= qo.flags) {
      quarantine_bits_[si.module] |= si.missing_bit;
      consistent_updates_[static_cast<size_t>(s)] = 0;
      ++quarantined_now_;
      ++quarantines_total_;
    }
  }
}

void PoseFilter::ResetToSafe() {
  // Keep the last good attitude and shape, forget the derivatives and the covariance.
  x_ = last_good_x_;
  x_.segment<3>(kAccelState).setZero();
  x_.segment<6>(kRateState).setZero();
  x_.segment(JointRateState(m_), 2 * m_).setZero();
  InitialCovariance();
  ConditionPosterior();
  pending_sqrt_ = false;
  have_sigma_ = false;
}

void PoseFilter::ProcessNoise(const Eigen::VectorXd& x, double dt, bool has_commands) {
  const auto& o = options_.noise;
  const int m = m_;
  const bool adjust = o.state_based_adjustment;
  q_diag_.setZero();
  q_diag_.segment<3>(kAccelState).setConstant(o.world_accel_m2_s5 * dt);  // not adjusted
  double qw = o.angular_accel_rad2_s5;
  if (adjust) {
    qw += o.angular_accel_gain_per_s * Power(x.segment<3>(kAngularAccelState).squaredNorm(), o.exponent) +
          o.angular_rate_gain_per_s3 * Power(x.segment<3>(kRateState).squaredNorm(), o.exponent);
  }
  q_diag_.segment<3>(kAngularAccelState).setConstant(qw * dt);
  for (int j = 0; j < m; ++j) {
    double qj = o.joint_accel_rad2_s5;
    if (adjust) {
      const double dd = x(JointAccelState(m) + j), d = x(JointRateState(m) + j);
      qj += o.joint_accel_gain_per_s * Power(dd * dd, o.exponent) + o.joint_rate_gain_per_s3 * Power(d * d, o.exponent);
    }
    q_diag_(JointAccelState(m) + j) = qj * dt;
  }
  const double lambda = options_.model.command_blend;
  if (has_commands && lambda > 0 && o.command_rate_sigma_rad_s > 0) {
    // Per step, not a density: the command's error is not white in time.
    const double s = lambda * o.command_rate_sigma_rad_s / (1 - lambda);
    q_diag_.segment(JointRateState(m), m).setConstant(s * s);
  }
}

bool PoseFilter::FactorisePrior(bool add_q) {
  // P + Q in the order [theta theta_dot theta_ddot | rigid]: then the later sigma points of a
  // lower-triangular factor perturb only the rigid states and share the shapes of the centre
  // (see EvaluateSigmaMeasurements).
  const int k = options_.sigma_joints_first ? 3 * m_ : 0, r = n_ - k;
  p_work_.topLeftCorner(k, k) = p_cov_.bottomRightCorner(k, k);
  p_work_.topRightCorner(k, r) = p_cov_.bottomLeftCorner(k, r);
  p_work_.bottomLeftCorner(r, k) = p_cov_.topRightCorner(r, k);
  p_work_.bottomRightCorner(r, r) = p_cov_.topLeftCorner(r, r);
  if (add_q) {
    p_work_.diagonal().head(k) += q_diag_.tail(k);
    p_work_.diagonal().tail(r) += q_diag_.head(r);
  }
  llt_p_.compute(p_work_);
  if (llt_p_.info() != Eigen::Success) {
    // Repair: a growing jitter on the diagonal (counted once per repaired step).
    if (!p_work_.allFinite()) return false;
    ++repairs_;
    const double scale = std::max(p_work_.diagonal().cwiseAbs().mean(), 1e-12);
    bool ok = false;
    for (int attempt = 0; attempt < 6 && !ok; ++attempt) {
      p_work_.diagonal().array() += scale * 1e-9 * std::pow(100.0, attempt);
      llt_p_.compute(p_work_);
      ok = llt_p_.info() == Eigen::Success;
    }
    if (!ok) return false;
  }
  // f_tmp_ = L (permuted order); chol_ = the same factor with rows in the natural order.
  f_tmp_ = llt_p_.matrixL();
  chol_.bottomRows(k) = f_tmp_.topRows(k);
  chol_.topRows(r) = f_tmp_.bottomRows(r);
  return chol_.allFinite();
}

void PoseFilter::ConditionPosterior() {
  // q renormalised; P projected with the normalisation's Jacobian (I - q q^T)/|q| and given a
  // tiny radial variance; then symmetrised.
  const double norm = x_.segment<4>(kQuaternionState).norm();
  if (!(norm > 1e-12) || !std::isfinite(norm)) return;  // caught by the finiteness check
  const Eigen::Vector4d q = x_.segment<4>(kQuaternionState) / norm;
  x_.segment<4>(kQuaternionState) = q;
  const Eigen::Matrix4d proj = (Eigen::Matrix4d::Identity() - q * q.transpose()) / norm;
  Eigen::Matrix<double, 4, Eigen::Dynamic, 0, 4, kMaxPoseStates> rows = proj * p_cov_.middleRows<4>(kQuaternionState);
  p_cov_.middleRows<4>(kQuaternionState) = rows;
  Eigen::Matrix<double, Eigen::Dynamic, 4, 0, kMaxPoseStates, 4> cols = p_cov_.middleCols<4>(kQuaternionState) * proj;
  p_cov_.middleCols<4>(kQuaternionState) = cols;
  p_cov_.block<4, 4>(kQuaternionState, kQuaternionState).noalias() +=
      options_.quaternion_radial_variance * q * q.transpose();
  for (int c = 0; c < n_; ++c) {
    for (int r = c + 1; r < n_; ++r) {
      const double v = 0.5 * (p_cov_(r, c) + p_cov_(c, r));
      p_cov_(r, c) = v;
      p_cov_(c, r) = v;
    }
  }
}

void PoseFilter::MaterialiseCovariance() {
  if (!pending_sqrt_) return;
  p_cov_.setZero();
  p_cov_.selfadjointView<Eigen::Lower>().rankUpdate(sqrt_);
  p_cov_.triangularView<Eigen::StrictlyUpper>() = p_cov_.transpose();
  pending_sqrt_ = false;
  ConditionPosterior();
}

const Eigen::MatrixXd& PoseFilter::covariance() {
  MaterialiseCovariance();
  return p_cov_;
}

Eigen::Matrix3d PoseFilter::HeadOrientation() const {
  PoseShapes s;
  const Eigen::Matrix3d v = QuaternionToRotation(x_.segment<4>(kQuaternionState));
  if (model_.ComputeShapes(x_, have_reference_ ? &reference_.chassis_in_base : nullptr, 0.05, kShapeCentre, &s,
                           have_reference_ ? &reference_ : nullptr) != ChainStatus::kOk) {
    return v;
  }
  return v * s.shape[0].rotation[static_cast<size_t>(options_.model.chassis.head_index)];
}

PoseFilterStatus PoseFilter::Predict(double time_s, std::span<const double> cmd) {
  if (!initialized_) return Count(PoseFilterStatus::kNotInitialized);
  if (!cmd.empty() && cmd.size() != static_cast<size_t>(m_)) return Count(PoseFilterStatus::kRejectedSize);
  if (!std::isfinite(time_s)) return Count(PoseFilterStatus::kRejectedNonFinite);
  for (double c : cmd) {
    if (!std::isfinite(c)) return Count(PoseFilterStatus::kRejectedNonFinite);
  }
  const double dt = time_s - time_s_;
  if (dt == 0) return Count(PoseFilterStatus::kRejectedDuplicateTimestamp);
  if (dt < options_.min_dt_s || dt > options_.max_dt_s) return Count(PoseFilterStatus::kRejectedDt);
  MaterialiseCovariance();  // two predictions in a row
  ProcessNoise(x_, dt, !cmd.empty());
  // Q is added before the propagation (spec 4.1): P- = F (P + Q) F^T, sigma points of P + Q.
  if (!FactorisePrior(true)) {
    ResetToSafe();
    time_s_ = time_s;
    return Count(PoseFilterStatus::kResetFactorisation);
  }
  if (options_.kind == PoseFilterKind::kEkf) {
    model_.ApplyProcessJacobian(x_, dt, !cmd.empty(), chol_, sqrt_);  // X = F chol(P + Q)
    model_.Process(x_, dt, cmd, x_tmp_);
    x_ = x_tmp_;
  } else {
    const int points = static_cast<int>(wm_.size());
    SigmaDeviations();  // permuted deviations L U
    for (int i = 0; i < points; ++i) {
      SigmaPoint(i, x_tmp_);
      model_.Process(x_tmp_, dt, cmd, sigma_.col(i));
      const double qn = sigma_.col(i).segment<4>(kQuaternionState).norm();
      if (qn > 1e-12) sigma_.col(i).segment<4>(kQuaternionState) /= qn;  // spec 4.7: each point
    }
    x_.noalias() = sigma_ * wm_;
    const double qn = x_.segment<4>(kQuaternionState).norm();
    if (qn > 1e-12) x_.segment<4>(kQuaternionState) /= qn;
    const bool geodesic = options_.quaternion_chart != QuaternionChart::kAdditive;
    if (geodesic && qn > 1e-12) {
      // One Karcher step: the weighted mean of the points' Log deviations moves the mean.
      Eigen::Vector4d mean_log = Eigen::Vector4d::Zero();
      const Eigen::Vector4d q0 = x_.segment<4>(kQuaternionState);
      for (int i = 0; i < points; ++i) mean_log += wm_(i) * LogAt(q0, sigma_.col(i).segment<4>(kQuaternionState));
      x_.segment<4>(kQuaternionState) = ExpAt(q0, mean_log);
    }
    for (int i = 0; i < points; ++i) {
      sqrt_.col(i) = wc_sqrt_(i) * (sigma_.col(i) - x_);
      if (geodesic) {
        sqrt_.col(i).segment<4>(kQuaternionState) =
            wc_sqrt_(i) * LogAt(x_.segment<4>(kQuaternionState), sigma_.col(i).segment<4>(kQuaternionState));
      }
    }
  }
  const double qn = x_.segment<4>(kQuaternionState).norm();
  if (!Bounded(x_) || !Bounded(sqrt_) || !(qn > 1e-9)) {
    ResetToSafe();
    time_s_ = time_s;
    return Count(PoseFilterStatus::kResetNonFiniteState);
  }
  x_.segment<4>(kQuaternionState) /= qn;
  time_s_ = time_s;
  dt_s_ = dt;
  pending_sqrt_ = true;
  have_sigma_ = true;
  return Count(PoseFilterStatus::kOk);
}

void PoseFilter::SigmaPoint(int column, Eigen::Ref<Eigen::VectorXd> out) const {
  const int k = options_.sigma_joints_first ? 3 * m_ : 0, r = n_ - k;
  out.head(r) = x_.head(r) + sigma_prior_.col(column).tail(r);
  out.tail(k) = x_.tail(k) + sigma_prior_.col(column).head(k);
  if (options_.quaternion_chart != QuaternionChart::kAdditive) {
    const Eigen::Vector4d q = x_.segment<4>(kQuaternionState);
    out.segment<4>(kQuaternionState) = ExpAt(q, out.segment<4>(kQuaternionState) - q);
  }
}

void PoseFilter::SigmaDeviations() {
  // sigma_prior_ = L U for the factor L in f_tmp_, in O(n^2) instead of a dense product.
  const int n = n_;
  sigma_prior_.col(0).setZero();
  if (options_.kind == PoseFilterKind::kUkf) {
    // U = [0, spread I, -spread I].
    for (int j = 0; j < n; ++j) {
      sigma_prior_.col(1 + j) = ukf_spread_ * f_tmp_.col(j);
      sigma_prior_.col(1 + n + j) = -ukf_spread_ * f_tmp_.col(j);
    }
    return;
  }
  // Simplex: row r of U is -1/s_r in columns 1 ... r+1 and (r+1)/s_r in column r+2, so column
  // i of L U is the suffix sum sum_{r >= i-1} -L_r / s_r plus (i-1)/s_{i-2} L_{i-2}.
  acc_.setZero();
  sigma_prior_.col(n + 1) = (n * simplex_inv_s_(n - 1)) * f_tmp_.col(n - 1);
  for (int i = n; i >= 1; --i) {
    acc_ -= simplex_inv_s_(i - 1) * f_tmp_.col(i - 1);
    sigma_prior_.col(i) = acc_;
    if (i >= 2) sigma_prior_.col(i) += ((i - 1) * simplex_inv_s_(i - 2)) * f_tmp_.col(i - 2);
  }
}

bool PoseFilter::EvaluateSigmaMeasurements() {
  const Eigen::Matrix3d* ref = have_reference_ ? &reference_.chassis_in_base : nullptr;
  const ChainShape* ref_shape = have_reference_ ? &reference_ : nullptr;
  const double delta = model_.ShapeStep(dt_s_);
  const int points = static_cast<int>(wm_.size());
  const int k = 3 * m_;
  // Point 0 is the propagated mean of the prior; points whose joint blocks equal its own (those
  // that perturb only rigid states) reuse its three shapes: only a, q and w enter differently.
  if (model_.ComputeShapes(sigma_.col(0), ref, delta, kShapeAll, &mean_shapes_, ref_shape) != ChainStatus::kOk) {
    return false;
  }
  model_.AssembleMeasurement(sigma_.col(0), mean_shapes_, delta, z_sigma_.col(0));
  for (int i = 1; i < points; ++i) {
    if (sigma_.col(i).tail(k) == sigma_.col(0).tail(k)) {
      model_.AssembleMeasurement(sigma_.col(i), mean_shapes_, delta, z_sigma_.col(i));
    } else if (model_.Measure(sigma_.col(i), ref, delta, &shapes_[0], z_sigma_.col(i), ref_shape) != ChainStatus::kOk) {
      return false;
    }
  }
  z_hat_.noalias() = z_sigma_ * wm_;
  for (int i = 0; i < points; ++i) h_.col(i) = wc_sqrt_(i) * (z_sigma_.col(i) - z_hat_);
  return true;
}

PoseFilterStatus PoseFilter::Update(std::span<const ModuleReading> readings) {
  if (!initialized_) return Count(PoseFilterStatus::kNotInitialized);
  if (readings.size() != static_cast<size_t>(m_)) return Count(PoseFilterStatus::kRejectedSize);
  int present = 0;
  for (const auto& r : readings) {
    if (((r.missing & kMissingEncoder) == 0 && !std::isfinite(r.joint_rad)) ||
        ((r.missing & kMissingAccel) == 0 && !Finite(r.accel_m_s2)) ||
        ((r.missing & kMissingGyro) == 0 && !Finite(r.gyro_rad_s))) {
      return Count(PoseFilterStatus::kRejectedNonFinite);
    }
    if ((r.missing & kMissingAll) != kMissingAll) ++present;
  }
  std::fill(outlier_flags_.begin(), outlier_flags_.end(), uint8_t{0});
  last_outliers_ = 0;
  last_iterations_ = 1;
  if (present == 0) {
    // Every module missing: keep the prediction (spec 4.2: the state still iterates).
    MaterialiseCovariance();
    have_sigma_ = false;
    last_active_ = 0;
    last_nis_ = 0;
    return Count(PoseFilterStatus::kPredictOnly);
  }
  const int m = m_;
  if (startup_pending_) {
    // The start-up check on every update of its window, on the shape of the encoders present
    // (within each segment it judges, that shape is exact).
    if (time_s_ - start_time_s_ > options_.quarantine.startup_window_s) {
      startup_pending_ = false;
    } else {
      x_tmp_ = x_;
      for (int i = 0; i < m; ++i) {
        const auto& r = readings[static_cast<size_t>(i)];
        if ((r.missing & kMissingEncoder) == 0) x_tmp_(kJointState + i) = r.joint_rad;
      }
      if (model_.ComputeShapes(x_tmp_, nullptr, 0.05, kShapeCentre, &mean_shapes_) == ChainStatus::kOk &&
          StartupCheck(readings, mean_shapes_.shape[0])) {
        ApplyStartupCheck();
      }
    }
  }
  const Eigen::Matrix3d* ref = have_reference_ ? &reference_.chassis_in_base : nullptr;
  const ChainShape* ref_shape = have_reference_ ? &reference_ : nullptr;
  if (dt_s_ <= 0) dt_s_ = 0.05;  // an Update straight after Initialize: delta of h
  const double delta = model_.ShapeStep(dt_s_);
  // The prior's square root: from the prediction, or chol(P) (an Update without a Predict).
  if (!have_sigma_) {
    MaterialiseCovariance();
    if (!FactorisePrior(false)) {
      ResetToSafe();
      return Count(PoseFilterStatus::kResetFactorisation);
    }
    if (options_.kind == PoseFilterKind::kEkf) {
      sqrt_ = chol_;
    } else {
      const int points = static_cast<int>(wm_.size());
      const int k = options_.sigma_joints_first ? 3 * m_ : 0;
      SigmaDeviations();
      for (int i = 0; i < points; ++i) {
        SigmaPoint(i, sigma_.col(i));
        sqrt_.col(i) = wc_sqrt_(i) * (sigma_.col(i) - x_);
        if (options_.quaternion_chart != QuaternionChart::kAdditive) {
          // Log_x(Exp_x(d)) = d: the deviation is L U's own.
          sqrt_.col(i).segment<4>(kQuaternionState) =
              wc_sqrt_(i) * sigma_prior_.col(i).segment<4>(kQuaternionState + k);
        }
      }
    }
  }
  // Predicted measurements and their square-root deviations h_ (7m x p).
  if (options_.kind == PoseFilterKind::kEkf) {
    if (model_.MeasurementJacobian(x_, ref, delta, options_.ekf_jacobian_step, shapes_, z_scratch_, z_sigma_,
                                   ref_shape) !=
        ChainStatus::kOk) {
      ResetToSafe();
      return Count(PoseFilterStatus::kResetModelFailure);
    }
    model_.AssembleMeasurement(x_, shapes_[0], delta, z_hat_);  // shapes_[0]: the shapes of x
    h_.noalias() = z_sigma_ * sqrt_;
  } else if (!EvaluateSigmaMeasurements()) {
    ResetToSafe();
    return Count(PoseFilterStatus::kResetModelFailure);
  }
  // Measurement vector, noise and the active rows (spec 4.8, 4.9).
  const auto& no = options_.noise;
  const bool remove = options_.missing_data == MissingDataMode::kRemove;
  int na = 0;
  for (int i = 0; i < m; ++i) {
    const auto& rd = readings[static_cast<size_t>(i)];
    // Quarantined sensors are missing (the bits are 0 unless options_.quarantine is enabled).
    const uint8_t missing = rd.missing | quarantine_bits_[static_cast<size_t>(i)];
    missing_[static_cast<size_t>(i)] = missing;
    double& unmeasured = unmeasured_s_[static_cast<size_t>(i)];
    unmeasured = (missing & kMissingEncoder) != 0 ? unmeasured + dt_s_ : 0.0;
    z_(EncoderRow(m, i)) = rd.joint_rad;
    if (options_.wrap_joint_angles) {
      // With wrapped joints the encoder's innovation is an angle difference: the reading is
      // taken on the turn nearest the prediction (an encoder may count beyond +-pi).
      z_(EncoderRow(m, i)) = NearestTurn(rd.joint_rad, z_hat_(EncoderRow(m, i)));
    }
    z_.segment<3>(AccelRow(m, i)) = rd.accel_m_s2;
    z_.segment<3>(GyroRow(m, i)) = rd.gyro_rad_s;
    const Eigen::Vector3d gyro = (missing & kMissingGyro) == 0 ? rd.gyro_rad_s : z_hat_.segment<3>(GyroRow(m, i));
    double ra = no.accel_m2_s4;
    if (no.state_based_adjustment) ra += no.accel_per_gyro_m2_s2 * Power(gyro.squaredNorm(), no.exponent);
    r_diag_(EncoderRow(m, i)) = no.encoder_rad2;
    r_diag_.segment<3>(AccelRow(m, i)).setConstant(ra);
    r_diag_.segment<3>(GyroRow(m, i)).setConstant(no.gyro_rad2_s2);
  }
  if (options_.quarantine.enabled) TestQuarantinedSensors(readings);
  auto row_missing = [&](int row) {
    const int module = row < m ? row : (row < 4 * m ? (row - m) / 3 : (row - 4 * m) / 3);
    const uint8_t bit = row < m ? kMissingEncoder : (row < 4 * m ? kMissingAccel : kMissingGyro);
    return (missing_[static_cast<size_t>(module)] & bit) != 0;
  };
  for (int row = 0; row < nz_; ++row) {
    const bool miss = row_missing(row);
    if (miss) {
      if (remove) continue;
      r_diag_(row) = options_.inflated_variance;
      z_(row) = options_.missing_data == MissingDataMode::kInflateZeroInnovation ? z_hat_(row) : 0.0;
      if (options_.wrap_joint_angles && row < m) {  // an encoder's 0: on the turn nearest the prediction
        z_(row) = NearestTurn(z_(row), z_hat_(row));
      }
    }
    active_[static_cast<size_t>(na++)] = row;
  }
  // Whitened rows: Y = R^-1/2 Z, r~ = R^-1/2 (z - z^).
  for (int k = 0; k < na; ++k) {
    const int row = active_[static_cast<size_t>(k)];
    const double w = 1 / std::sqrt(r_diag_(row));
    y_.row(k) = w * h_.row(row);
    resid_(k) = w * (z_(row) - z_hat_(row));
    row_weight_(k) = w;
  }
  auto factor_g = [&]() {
    g_.setIdentity();
    g_.selfadjointView<Eigen::Lower>().rankUpdate(y_.topRows(na).transpose());
    llt_g_.compute(g_);
    return llt_g_.info() == Eigen::Success;
  };
  if (!factor_g()) {
    ResetToSafe();
    return Count(PoseFilterStatus::kResetNonFiniteState);
  }
  // Algorithm 1 (one pass by default; outlier_passes > 1 re-tests the sensors left after each
  // removal, the removed ones excluded from the statistics like missing ones).
  std::fill(sensor_removed_.begin(), sensor_removed_.end(), uint8_t{0});
  for (int pass = 0; options_.outlier_detection && pass < options_.outlier_passes; ++pass) {
    // d^-s = d - u~_s^T (I - B_s^T B_s)^-1 u~_s with B = L_G^-1 Y^T and u~ = S~^-1 r~: the
    // spec's shortcut of (4.21) in whitened coordinates (the R scalings cancel), computed from
    // the p x p factor instead of inverting the 7m x 7m S.
    b_.leftCols(na) = y_.topRows(na).transpose();
    llt_g_.matrixL().solveInPlace(b_.leftCols(na));
    v_.noalias() = y_.topRows(na).transpose() * resid_.head(na);
    llt_g_.solveInPlace(v_);
    u_.head(na) = resid_.head(na);
    u_.head(na).noalias() -= y_.topRows(na) * v_;
    const double d = resid_.head(na).dot(u_.head(na));
    // Active position of each sensor's first row (rows of a sensor are consecutive in active_).
    std::array<int, kMaxPoseMeasurements> pos{};
    std::fill(pos.begin(), pos.begin() + nz_, -1);
    for (int k = 0; k < na; ++k) pos[static_cast<size_t>(active_[static_cast<size_t>(k)])] = k;
    for (int s = 0; s < 2 * m; ++s) {
      const SensorIndex si = Sensor(m, s);
      const int k = pos[static_cast<size_t>(si.row)];
      const bool valid = (missing_[si.module] & si.missing_bit) == 0 && k >= 0 &&
                         sensor_removed_[static_cast<size_t>(s)] == 0;
      sensor_valid_[static_cast<size_t>(s)] = valid ? 1 : 0;
      d_loo_[static_cast<size_t>(s)] = 0;
      if (!valid) continue;
      const Eigen::Matrix3d c = Eigen::Matrix3d::Identity() - b_.middleCols<3>(k).transpose() * b_.middleCols<3>(k);
      const Eigen::Vector3d us = u_.segment<3>(k);
      d_loo_[static_cast<size_t>(s)] = d - us.dot(c.llt().solve(us));
    }
    const size_t ns = static_cast<size_t>(2 * m);
    const int flagged = classifier_.Classify({d_loo_.data(), ns}, {sensor_group_.data(), ns},
                                             {sensor_valid_.data(), ns}, {sensor_flag_.data(), ns});
    if (flagged == 0) break;
    {  // remove (or inflate) the flagged sensors and refactorise G: the update is redone without them
      last_outliers_ += flagged;
      outliers_total_ += flagged;
      for (int s = 0; s < 2 * m; ++s) {
        if (sensor_flag_[static_cast<size_t>(s)] == 0) continue;
        sensor_removed_[static_cast<size_t>(s)] = 1;
        const SensorIndex si = Sensor(m, s);
        outlier_flags_[si.module] |= si.flag_bit;
        const int k = pos[static_cast<size_t>(si.row)];
        if (remove) {
          for (int a = 0; a < 3; ++a) active_[static_cast<size_t>(k + a)] = -1;
        } else {
          // R -> inflated_variance for the flagged rows (spec 4.10), rescaling their whitened rows.
          for (int a = 0; a < 3; ++a) {
            const int row = active_[static_cast<size_t>(k + a)];
            const double scale = std::sqrt(r_diag_(row) / options_.inflated_variance);
            y_.row(k + a) *= scale;
            resid_(k + a) *= scale;
            row_weight_(k + a) *= scale;
          }
        }
      }
      if (remove) {
        int w = 0;
        for (int k = 0; k < na; ++k) {
          if (active_[static_cast<size_t>(k)] < 0) continue;
          if (w != k) {
            active_[static_cast<size_t>(w)] = active_[static_cast<size_t>(k)];
            y_.row(w) = y_.row(k);
            resid_(w) = resid_(k);
            row_weight_(w) = row_weight_(k);
          }
          ++w;
        }
        na = w;
      }
      if (!factor_g()) {
        ResetToSafe();
        return Count(PoseFilterStatus::kResetNonFiniteState);
      }
    }
  }
  if (options_.quarantine.enabled && options_.outlier_detection) UpdateQuarantine();
  // x = x- + X G^-1 Y^T r~;  P = X G^-1 X^T.
  // NIS r^T S^-1 r = r~.r~ - (Y^T r~)^T G^-1 (Y^T r~) (Woodbury).
  ytr_.noalias() = y_.topRows(na).transpose() * resid_.head(na);
  v_ = ytr_;
  llt_g_.solveInPlace(v_);
  last_nis_ = resid_.head(na).squaredNorm() - ytr_.dot(v_);
  const Eigen::Vector4d q_prior = x_.segment<4>(kQuaternionState);
  const int iterations = options_.kind == PoseFilterKind::kEkf ? options_.ekf_iterations : options_.sigma_iterations;
  const bool transported = iterations > 1;  // t_ then holds X with its q rows carried to the posterior
  if (transported && !IterateUpdate(na, iterations, delta, ref, ref_shape)) {
    ResetToSafe();
    return Count(PoseFilterStatus::kResetModelFailure);
  }
  if (!transported) t_ = sqrt_;
  x_.noalias() += sqrt_ * v_;
  llt_g_.matrixU().solveInPlace<Eigen::OnTheRight>(t_);
  if (options_.quaternion_chart != QuaternionChart::kAdditive) {
    // q moves along the geodesic; the deviations (and so P) are carried along with it.
    const Eigen::Vector4d dq = x_.segment<4>(kQuaternionState) - q_prior;
    x_.segment<4>(kQuaternionState) = ExpAt(q_prior, dq);
    if (!transported) TransportQuaternionRows(TransportAlong(q_prior, dq), &t_);
  }
  p_cov_.setZero();
  p_cov_.selfadjointView<Eigen::Lower>().rankUpdate(t_);
  p_cov_.triangularView<Eigen::StrictlyUpper>() = p_cov_.transpose();
  pending_sqrt_ = false;
  have_sigma_ = false;
  last_active_ = na;
  ConditionPosterior();
  if (options_.unmeasured_joint_sigma_floor_rad > 0) {
    const double floor2 = options_.unmeasured_joint_sigma_floor_rad * options_.unmeasured_joint_sigma_floor_rad;
    for (int j = 0; j < m; ++j) {
      if (unmeasured_s_[static_cast<size_t>(j)] < options_.unmeasured_joint_floor_after_s) continue;
      double& v = p_cov_(kJointState + j, kJointState + j);
      v = std::max(v, floor2);  // a larger diagonal keeps P positive definite
    }
  }
  if (options_.wrap_joint_angles || options_.joint_limit_rad > 0) {
    // The wrap moves no prediction (h is 2 pi periodic in each joint); the limit projects the
    // mean onto the joints' mechanical range (P is kept). Neither is in the thesis.
    const double limit = options_.joint_limit_rad;
    for (int j = 0; j < m; ++j) {
      double& a = x_(kJointState + j);
      if (options_.wrap_joint_angles && std::abs(a) > std::numbers::pi) a = WrapAngle(a);
      if (limit > 0) a = std::clamp(a, -limit, limit);
    }
  }
  if (!Bounded(x_) || !Bounded(p_cov_) || x_.segment<4>(kQuaternionState).norm() < 0.5) {
    ResetToSafe();
    return Count(PoseFilterStatus::kResetNonFiniteState);
  }
  // The reference of the next step: the body frame and shape of the posterior mean.
  if (model_.ComputeShapes(x_, ref, delta, kShapeCentre, &mean_shapes_, ref_shape) == ChainStatus::kOk) {
    reference_ = mean_shapes_.shape[0];
    have_reference_ = true;
  }
  if (options_.divergence_nis_per_row > 0 && na > 0) {
    if (!(last_nis_ > options_.divergence_nis_per_row * static_cast<double>(na))) {
      inconsistent_since_s_ = -1;
    } else if (inconsistent_since_s_ < 0) {
      inconsistent_since_s_ = time_s_;
    } else if (time_s_ - inconsistent_since_s_ >= options_.divergence_after_s) {
      return RestartFromReadings(readings);  // last_good_x_ still the previous update's
    }
  }
  last_good_x_ = x_;
  return Count(PoseFilterStatus::kOk);
}

PoseFilterStatus PoseFilter::RestartFromReadings(std::span<const ModuleReading> readings) {
  const double time_s = time_s_;
  // The heading of the last update before this inconsistent one (this one's is not trusted).
  const Eigen::Vector3d x_world = QuaternionToRotation(last_good_x_.segment<4>(kQuaternionState)).col(0);
  if (Initialize(time_s, readings) != PoseFilterStatus::kOk) {
    ResetToSafe();  // Update() checked the readings, so only a degenerate shape gets here
  } else {
    // Keep the heading: turn the restarted attitude about world z so its chassis x points where
    // the old one did (on the horizontal plane).
    const Eigen::Vector3d x_new = QuaternionToRotation(x_.segment<4>(kQuaternionState)).col(0);
    if (std::hypot(x_world(0), x_world(1)) > 1e-6 && std::hypot(x_new(0), x_new(1)) > 1e-6) {
      const double turn = std::atan2(x_world(1), x_world(0)) - std::atan2(x_new(1), x_new(0));
      const Eigen::Vector4d& q = x_.segment<4>(kQuaternionState);
      const Eigen::Quaterniond turned =
          Eigen::Quaterniond(Eigen::AngleAxisd(turn, Eigen::Vector3d::UnitZ())) * Eigen::Quaterniond(q(0), q(1), q(2), q(3));
      x_.segment<4>(kQuaternionState) << turned.w(), turned.x(), turned.y(), turned.z();
      last_good_x_ = x_;
    }
  }
  inconsistent_since_s_ = -1;
  return Count(PoseFilterStatus::kResetInconsistent);
}

bool PoseFilter::IterateUpdate(int na, int iterations, double delta, const Eigen::Matrix3d* ref,
                               const ChainShape* ref_shape) {
  // Gauss-Newton on |dx|^2_{P-^-1} + |z - h(x- + dx)|^2_{R^-1} (Bell and Cathey 1993), dx = X v
  // in the square-root coordinates of P- = X X^T. x_i = x- + X v_i, q along its geodesic. The
  // linearisation at x_i acts on deviations there, so X's q rows are transported first (on the
  // geodesic, Log_{x_i}(x-) = -T X v_i exactly). EKF: Z_i = H_i T X. Sigma-point filters: the
  // prior's sigma points shifted to x_i (the same deviations, transported), Z_i their weighted
  // measurement deviations: the statistical linearisation over P- at x_i. Rows, weights and the
  // removed outliers stay those of the first update.
  const bool ekf = options_.kind == PoseFilterKind::kEkf;
  const bool geodesic = options_.quaternion_chart != QuaternionChart::kAdditive;
  const Eigen::Vector4d q_prior = x_.segment<4>(kQuaternionState);
  const int points = static_cast<int>(wm_.size());
  Eigen::Matrix4d transport = Eigen::Matrix4d::Identity();
  Eigen::Vector4d dq = Eigen::Vector4d::Zero();
  auto linearisation_point = [&]() {  // x_tmp_ = x- + X v_, t_ = X carried to x_tmp_
    x_tmp_ = x_;
    x_tmp_.noalias() += sqrt_ * v_;
    t_ = sqrt_;
    dq = x_tmp_.segment<4>(kQuaternionState) - q_prior;
    if (geodesic) {
      x_tmp_.segment<4>(kQuaternionState) = ExpAt(q_prior, dq);
      transport = TransportAlong(q_prior, dq);
      TransportQuaternionRows(transport, &t_);
    } else {
      x_tmp_.segment<4>(kQuaternionState).normalize();
    }
  };
  if (!ekf) sigma_prior_ = sigma_;  // the prior's points (sigma_prior_ is free once the prior is formed)
  last_iterations_ = 1;
  for (int iter = 1; iter < iterations; ++iter) {
    linearisation_point();
    const Eigen::VectorXd* zi = &z_iter_;
    if (ekf) {
      if (model_.MeasurementJacobian(x_tmp_, ref, delta, options_.ekf_jacobian_step, shapes_, z_scratch_, z_sigma_,
                                     ref_shape) != ChainStatus::kOk) {
        return false;
      }
      model_.AssembleMeasurement(x_tmp_, shapes_[0], delta, z_iter_);
      h_.noalias() = z_sigma_ * t_;
    } else {
      for (int i = 0; i < points; ++i) {
        auto col = sigma_.col(i);
        col = sigma_prior_.col(i) + (x_tmp_ - x_);
        if (geodesic) {
          const Eigen::Vector4d dev = LogAt(q_prior, sigma_prior_.col(i).segment<4>(kQuaternionState));
          col.segment<4>(kQuaternionState) = ExpAt(x_tmp_.segment<4>(kQuaternionState), transport * dev);
        } else {
          col.segment<4>(kQuaternionState) = (sigma_prior_.col(i).segment<4>(kQuaternionState) + dq).normalized();
        }
      }
      if (!EvaluateSigmaMeasurements()) return false;
      zi = &z_hat_;
    }
    for (int k = 0; k < na; ++k) {
      const int row = active_[static_cast<size_t>(k)];
      y_.row(k) = row_weight_(k) * h_.row(row);
      resid_(k) = row_weight_(k) * (z_(row) - (*zi)(row));
    }
    // z - h(x_i) - H_i (x- - x_i) = z - h(x_i) + (H_i T X) v_i.
    resid_.head(na).noalias() += y_.topRows(na) * v_;
    g_.setIdentity();
    g_.selfadjointView<Eigen::Lower>().rankUpdate(y_.topRows(na).transpose());
    llt_g_.compute(g_);
    if (llt_g_.info() != Eigen::Success) return false;
    v_prev_ = v_;
    v_.noalias() = y_.topRows(na).transpose() * resid_.head(na);
    llt_g_.solveInPlace(v_);
    last_iterations_ = iter + 1;
    if ((v_ - v_prev_).norm() <= options_.iteration_tolerance) break;
  }
  linearisation_point();  // t_ for P = T X G^-1 X^T T^T at the posterior
  return true;
}

PoseFilterStatus PoseFilter::Step(double time_s, std::span<const ModuleReading> readings,
                                  std::span<const double> cmd) {
  const PoseFilterStatus p = Predict(time_s, cmd);
  if (p != PoseFilterStatus::kOk) return p;
  return Update(readings);
}

}  // namespace snake::estimators
