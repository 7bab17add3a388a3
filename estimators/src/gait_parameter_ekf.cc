#include "snake/estimators/gait_parameter_ekf.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace snake::estimators {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void Bad(const std::string& what) {
  throw std::invalid_argument("GaitParameterEkfOptions::" + what);
}

void RequirePositive(double v, const char* name) {
  if (!(std::isfinite(v) && v > 0)) Bad(std::string(name) + " must be finite and > 0, got " + std::to_string(v));
}

/// x wrapped to [lo, lo + period).
double WrapTo(double x, double lo, double period) {
  double r = std::fmod(x - lo, period);
  if (r < 0) r += period;
  return lo + r;
}

}  // namespace

std::string_view ToString(GaitEkfStatus s) {
  switch (s) {
    case GaitEkfStatus::kOk: return "ok";
    case GaitEkfStatus::kNoJoints: return "no_joints";
    case GaitEkfStatus::kResetCovariance: return "reset_covariance";
    case GaitEkfStatus::kNotInitialized: return "not_initialized";
    case GaitEkfStatus::kRejectedNonFinite: return "rejected_non_finite";
    case GaitEkfStatus::kRejectedDt: return "rejected_dt";
    case GaitEkfStatus::kRejectedDuplicateTimestamp: return "rejected_duplicate_timestamp";
    case GaitEkfStatus::kRejectedSize: return "rejected_size";
  }
  return "unknown";
}

GaitParameterEkf::GaitParameterEkf(const GaitParameterEkfOptions& options)
    : options_(options), gait_(options.gait), m_(gait_.joint_count()), p_(gait_.parameter_count()) {
  const auto& o = options_;
  if (!(o.mixing_lambda >= 0.0 && o.mixing_lambda <= 1.0)) {
    Bad("mixing_lambda must be in [0, 1], got " + std::to_string(o.mixing_lambda));
  }
  if (o.process_jacobian != GaitProcessJacobian::kThesis && o.process_jacobian != GaitProcessJacobian::kExact) {
    Bad("process_jacobian must be thesis or exact");
  }
  if (o.missing_joints != MissingJoints::kDropRows && o.missing_joints != MissingJoints::kInflateVariance) {
    Bad("missing_joints must be drop_rows or inflate_variance");
  }
  RequirePositive(o.joint_variance_rad2, "joint_variance_rad2");
  RequirePositive(o.missing_joint_variance_rad2, "missing_joint_variance_rad2");
  RequirePositive(o.default_initial_variance, "default_initial_variance");
  RequirePositive(o.min_bend_width_SL, "min_bend_width_SL");

  // psi of each parameter (a zero psi would make P- singular: every psi must be > 0).
  const GaitProcessNoise& q = o.process_noise;
  auto set = [this](int i, double v, const char* name) {
    RequirePositive(v, (std::string("process_noise.") + name).c_str());
    psi_[static_cast<std::size_t>(i)] = v;
  };
  switch (o.gait.model) {
    case GaitModel::kSerpenoid:
      set(kSerpGamma_rad, q.serp_gamma_rad2_per_s3, "serp_gamma_rad2_per_s3");
      set(kSerpBetaLat_rad, q.serp_offset_rad2_per_s3, "serp_offset_rad2_per_s3");
      set(kSerpALat_rad, q.serp_amplitude_rad2_per_s3, "serp_amplitude_rad2_per_s3");
      set(kSerpNuLat_rad_per_module, q.serp_nu_rad2_per_module2_s3, "serp_nu_rad2_per_module2_s3");
      set(kSerpBetaDor_rad, q.serp_offset_rad2_per_s3, "serp_offset_rad2_per_s3");
      set(kSerpADor_rad, q.serp_amplitude_rad2_per_s3, "serp_amplitude_rad2_per_s3");
      set(kSerpNuDor_rad_per_module, q.serp_nu_rad2_per_module2_s3, "serp_nu_rad2_per_module2_s3");
      set(kSerpDelta_rad, q.serp_delta_rad2_per_s3, "serp_delta_rad2_per_s3");
      is_angle_[kSerpDelta_rad] = true;
      phase_period_ = 2.0 * kPi;
      break;
    case GaitModel::kPipeCrawlBend:
      set(kBendAmplitude_rad_per_SL, q.bend_amplitude_rad2_per_SL2_s3, "bend_amplitude_rad2_per_SL2_s3");
      set(kBendDirection_rad, q.bend_direction_rad2_per_s3, "bend_direction_rad2_per_s3");
      set(kBendLocation_SL, q.bend_location_SL2_per_s3, "bend_location_SL2_per_s3");
      set(kBendWidth_SL, q.bend_width_SL2_per_s3, "bend_width_SL2_per_s3");
      is_angle_[kBendDirection_rad] = true;
      width_index_ = kBendWidth_SL;
      [[fallthrough]];
    case GaitModel::kHelix:
    case GaitModel::kPipeCrawl:
      set(kGamma_cycles, q.gamma_cycles2_per_s3, "gamma_cycles2_per_s3");
      set(kAmplitude, q.amplitude_per_s3, "amplitude_per_s3");
      set(kNu, q.nu_per_s3, "nu_per_s3");
      phase_period_ = (o.gait.model == GaitModel::kHelix && !o.gait.helix_phase_in_cycles) ? 2.0 * kPi : 1.0;
      break;
  }
  phase_index_ = 0;
  if (!o.wrap_angles) is_angle_.fill(false);

  const int n = 2 * p_;
  x_.setZero(n);
  P_ = GaitStateMatrix::Identity(n, n) * o.default_initial_variance;
  P0_ = P_;
  F_.setZero(n, n);
  Q_.setZero(n, n);
  FP_.setZero(n, n);
  P_pred_.setZero(n, n);
  x_pred_.setZero(n);
  H_.setZero(m_, p_);
  W_.setZero(p_, p_);
  L_.setZero(p_, p_);
  WL_.setZero(p_, p_);
  T_.setZero(p_, p_);
  Z_.setZero(p_, p_);
  A_.setZero(p_, p_);
  b_.setZero(p_);
  v_.setZero(p_);
  u_.setZero(p_);
  PZ_.setZero(n, p_);
}

void GaitParameterEkf::Reset(double time_s, std::span<const double> params, std::span<const double> rates_per_s,
                             std::span<const double> initial_variance) {
  const auto p = static_cast<std::size_t>(p_);
  if (params.size() != p || rates_per_s.size() != p) {
    throw std::invalid_argument("GaitParameterEkf::Reset: params and rates_per_s need " + std::to_string(p_) +
                                " entries each, got " + std::to_string(params.size()) + " and " +
                                std::to_string(rates_per_s.size()));
  }
  if (!initial_variance.empty() && initial_variance.size() != 2 * p) {
    throw std::invalid_argument("GaitParameterEkf::Reset: initial_variance needs 0 or " + std::to_string(2 * p_) +
                                " entries, got " + std::to_string(initial_variance.size()));
  }
  if (!std::isfinite(time_s)) throw std::invalid_argument("GaitParameterEkf::Reset: time_s must be finite");
  for (std::size_t i = 0; i < p; ++i) {
    if (!std::isfinite(params[i]) || !std::isfinite(rates_per_s[i])) {
      throw std::invalid_argument("GaitParameterEkf::Reset: parameter " + std::to_string(i) + " is not finite");
    }
  }
  for (double v : initial_variance) {
    if (!(std::isfinite(v) && v > 0)) {
      throw std::invalid_argument("GaitParameterEkf::Reset: initial_variance entries must be finite and > 0");
    }
  }
  for (int i = 0; i < p_; ++i) {
    x_(i) = params[static_cast<std::size_t>(i)];
    x_(p_ + i) = rates_per_s[static_cast<std::size_t>(i)];
  }
  ApplyBounds(&x_);
  P_.setZero();
  for (int i = 0; i < 2 * p_; ++i) {
    P_(i, i) = initial_variance.empty() ? options_.default_initial_variance
                                        : initial_variance[static_cast<std::size_t>(i)];
  }
  P0_ = P_;
  time_s_ = time_s;
  initialized_ = true;
  have_prev_cmd_ = false;
  nis_ = 0;
  used_joints_ = 0;
}

double GaitParameterEkf::ParameterSigma(int i) const { return std::sqrt(P_(i, i)); }
double GaitParameterEkf::RateSigma(int i) const { return std::sqrt(P_(p_ + i, p_ + i)); }

void GaitParameterEkf::ProcessJacobian(double dt_s, GaitStateMatrix* F, bool mixing) const {
  const int n = 2 * p_;
  F->setIdentity(n, n);
  const bool exact = mixing && options_.process_jacobian == GaitProcessJacobian::kExact;
  for (int i = 0; i < p_; ++i) {
    (*F)(i, p_ + i) = dt_s;
    if (exact) (*F)(p_ + i, p_ + i) = options_.mixing_lambda;
  }
}

void GaitParameterEkf::ProcessNoise(double dt_s, GaitStateMatrix* Q) const {
  const int n = 2 * p_;
  Q->setZero(n, n);
  for (int i = 0; i < p_; ++i) {
    const double psi = psi_[static_cast<std::size_t>(i)];
    (*Q)(i, i) = psi * dt_s * dt_s * dt_s / 3.0;
    (*Q)(i, p_ + i) = psi * dt_s * dt_s / 2.0;
    (*Q)(p_ + i, i) = (*Q)(i, p_ + i);
    (*Q)(p_ + i, p_ + i) = psi * dt_s;
  }
}

void GaitParameterEkf::PredictMean(const GaitStateVector& x, std::span<const double> commanded_rates_per_s,
                                   double dt_s, GaitStateVector* out) const {
  out->resize(2 * p_);
  const double lambda = options_.mixing_lambda;
  for (int i = 0; i < p_; ++i) {
    (*out)(i) = x(i) + x(p_ + i) * dt_s;
    (*out)(p_ + i) = lambda * x(p_ + i) + (1.0 - lambda) * commanded_rates_per_s[static_cast<std::size_t>(i)];
  }
}

double GaitParameterEkf::WrapDifference(int i, double d) const {
  if (is_angle_[static_cast<std::size_t>(i)]) return WrapTo(d, -kPi, 2.0 * kPi);
  if (i == phase_index_ && options_.wrap_phase) return WrapTo(d, -0.5 * phase_period_, phase_period_);
  return d;
}

void GaitParameterEkf::ApplyBounds(GaitStateVector* x) const {
  for (int i = 0; i < p_; ++i) {
    if (is_angle_[static_cast<std::size_t>(i)]) (*x)(i) = WrapTo((*x)(i), -kPi, 2.0 * kPi);
  }
  if (options_.wrap_phase) (*x)(phase_index_) = WrapTo((*x)(phase_index_), 0.0, phase_period_);
  if (width_index_ >= 0 && (*x)(width_index_) < options_.min_bend_width_SL) {
    (*x)(width_index_) = options_.min_bend_width_SL;
  }
}

GaitEkfStatus GaitParameterEkf::Finish(GaitEkfStatus s) {
  ++counts_[static_cast<std::size_t>(s)];
  last_ = s;
  return s;
}

GaitEkfStatus GaitParameterEkf::Update(const GaitMeasurement& z, const GaitCommand& cmd) {
  if (!initialized_) return Finish(GaitEkfStatus::kNotInitialized);
  const auto m = static_cast<std::size_t>(m_);
  const auto p = static_cast<std::size_t>(p_);
  if (z.joint_angles_rad.size() != m || (!z.joint_present.empty() && z.joint_present.size() != m) ||
      (!cmd.params.empty() && cmd.params.size() != p) || (!cmd.rates_per_s.empty() && cmd.rates_per_s.size() != p)) {
    return Finish(GaitEkfStatus::kRejectedSize);
  }
  if (!std::isfinite(z.time_s)) return Finish(GaitEkfStatus::kRejectedNonFinite);
  for (std::size_t i = 0; i < m; ++i) {
    const bool present = z.joint_present.empty() || z.joint_present[i];
    if (present && !std::isfinite(z.joint_angles_rad[i])) return Finish(GaitEkfStatus::kRejectedNonFinite);
  }
  for (double v : cmd.params) {
    if (!std::isfinite(v)) return Finish(GaitEkfStatus::kRejectedNonFinite);
  }
  for (double v : cmd.rates_per_s) {
    if (!std::isfinite(v)) return Finish(GaitEkfStatus::kRejectedNonFinite);
  }
  const double dt = z.time_s - time_s_;
  if (!std::isfinite(dt)) return Finish(GaitEkfStatus::kRejectedNonFinite);
  if (dt == 0.0) return Finish(GaitEkfStatus::kRejectedDuplicateTimestamp);
  if (dt < 0.0) return Finish(GaitEkfStatus::kRejectedDt);

  // alpha'_cmd (3.7): given, differentiated from the commanded parameters, or (no command) the
  // current rate, which turns the mixing off.
  const bool have_rates = !cmd.rates_per_s.empty();
  const bool mixing = have_rates || (!cmd.params.empty() && have_prev_cmd_);
  for (std::size_t i = 0; i < p; ++i) {
    const int k = static_cast<int>(i);
    if (have_rates) {
      cmd_rates_[i] = cmd.rates_per_s[i];
    } else if (mixing) {
      cmd_rates_[i] = WrapDifference(k, cmd.params[i] - prev_cmd_[i]) / dt;
    } else {
      cmd_rates_[i] = x_(p_ + k);
    }
  }
  if (!cmd.params.empty()) {
    for (std::size_t i = 0; i < p; ++i) prev_cmd_[i] = cmd.params[i];
    have_prev_cmd_ = true;
  } else if (!have_rates) {
    have_prev_cmd_ = false;
  }

  // Predict: P- = F P F^T + Q (reading 19).
  PredictMean(x_, std::span<const double>(cmd_rates_.data(), p), dt, &x_pred_);
  ApplyBounds(&x_pred_);
  ProcessJacobian(dt, &F_, mixing);
  ProcessNoise(dt, &Q_);
  FP_.noalias() = F_ * P_;
  P_pred_.noalias() = FP_ * F_.transpose();
  P_pred_ += Q_;
  time_s_ = z.time_s;
  // The prior of this step is the predicted mean; should that have overflowed, the last estimate.
  auto reset_to_prior = [this]() {
    if (x_pred_.allFinite()) x_ = x_pred_;
    P_ = P0_;
    nis_ = 0.0;
    return Finish(GaitEkfStatus::kResetCovariance);
  };
  // LLT does not notice a NaN or infinite pivot, so overflow is caught here.
  if (!x_pred_.allFinite() || !P_pred_.allFinite()) return reset_to_prior();

  // Measurement: h(alpha-) and H, folded into W = Ha^T R^-1 Ha, b = Ha^T R^-1 y.
  gait_.Evaluate(std::span<const double>(x_pred_.data(), p), std::span<double>(h_.data(), m), &H_);
  W_.setZero();
  b_.setZero();
  double yry = 0.0;
  int used = 0;
  const bool inflate = options_.missing_joints == MissingJoints::kInflateVariance;
  for (int i = 0; i < m_; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const bool present = z.joint_present.empty() || z.joint_present[k];
    if (!present && !inflate) continue;
    const double zi = present ? z.joint_angles_rad[k] : 0.0;
    const double w = 1.0 / (present ? options_.joint_variance_rad2 : options_.missing_joint_variance_rad2);
    const double y = zi - h_[k];
    for (int a = 0; a < p_; ++a) {
      const double wha = w * H_(i, a);
      b_(a) += wha * y;
      for (int c = 0; c <= a; ++c) W_(a, c) += wha * H_(i, c);
    }
    yry += w * y * y;
    if (present) ++used;
  }
  used_joints_ = used;
  if (used == 0) {
    x_ = x_pred_;
    P_ = P_pred_;
    FP_ = P_.transpose();
    P_ += FP_;
    P_ *= 0.5;
    nis_ = 0.0;
    return Finish(GaitEkfStatus::kNoJoints);
  }
  for (int a = 0; a < p_; ++a) {
    for (int c = a + 1; c < p_; ++c) W_(a, c) = W_(c, a);
  }

  // Parameter-space form of K = P- H^T S^-1 (header): Paa- = L L^T, A = I + L^T W L.
  llt_m_.compute(P_pred_.topLeftCorner(p_, p_));
  if (llt_m_.info() != Eigen::Success) return reset_to_prior();
  L_ = llt_m_.matrixL();
  WL_.noalias() = W_ * L_;
  A_.noalias() = L_.transpose() * WL_;
  A_.diagonal().array() += 1.0;
  llt_a_.compute(A_);
  if (llt_a_.info() != Eigen::Success) return reset_to_prior();
  T_ = WL_.transpose();
  llt_a_.solveInPlace(T_);          // A^-1 L^T W
  Z_ = W_;
  Z_.noalias() -= WL_ * T_;         // Ha^T S^-1 Ha
  v_.noalias() = L_.transpose() * b_;
  u_ = v_;
  llt_a_.solveInPlace(u_);          // A^-1 L^T b
  nis_ = yry - v_.dot(u_);          // y^T S^-1 y
  b_.noalias() -= WL_ * u_;         // Ha^T S^-1 y

  x_ = x_pred_;
  x_.noalias() += P_pred_.leftCols(p_) * b_;
  PZ_.noalias() = P_pred_.leftCols(p_) * Z_;
  P_ = P_pred_;
  P_.noalias() -= PZ_ * P_pred_.topRows(p_);
  FP_ = P_.transpose();
  P_ += FP_;
  P_ *= 0.5;
  if (!x_.allFinite() || !P_.allFinite()) return reset_to_prior();
  llt_p_.compute(P_);
  if (llt_p_.info() != Eigen::Success) return reset_to_prior();
  ApplyBounds(&x_);
  return Finish(GaitEkfStatus::kOk);
}

}  // namespace snake::estimators
