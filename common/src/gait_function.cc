#include "snake/common/gait_function.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace snake::common {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

[[noreturn]] void Bad(const std::string& what) {
  throw std::invalid_argument("GaitFunctionOptions::" + what);
}

}  // namespace

std::string_view ToString(GaitModel model) {
  switch (model) {
    case GaitModel::kSerpenoid: return "serpenoid";
    case GaitModel::kHelix: return "helix";
    case GaitModel::kPipeCrawl: return "pipe_crawl";
    case GaitModel::kPipeCrawlBend: return "pipe_crawl_bend";
  }
  return "unknown";
}

int ParameterCount(GaitModel model) {
  switch (model) {
    case GaitModel::kSerpenoid: return 8;
    case GaitModel::kHelix: return 3;
    case GaitModel::kPipeCrawl: return 3;
    case GaitModel::kPipeCrawlBend: return 7;
  }
  return 0;
}

void SerpenoidFromEquation21(const SerpenoidEquation21& eq, double time_s,
                             std::span<double, kSerpDelta_rad + 1> params,
                             std::span<double, kSerpDelta_rad + 1> rates_per_s) {
  params[kSerpGamma_rad] = eq.omega_lat_rad_s * time_s;
  params[kSerpBetaLat_rad] = eq.beta_lat_rad;
  params[kSerpALat_rad] = eq.amplitude_lat_rad;
  params[kSerpNuLat_rad_per_module] = eq.nu_lat_rad_per_module;
  params[kSerpBetaDor_rad] = eq.beta_dor_rad;
  params[kSerpADor_rad] = eq.amplitude_dor_rad;
  params[kSerpNuDor_rad_per_module] = eq.nu_dor_rad_per_module;
  params[kSerpDelta_rad] = eq.delta_rad + (eq.omega_dor_rad_s - eq.omega_lat_rad_s) * time_s;
  for (double& r : rates_per_s) r = 0.0;
  rates_per_s[kSerpGamma_rad] = eq.omega_lat_rad_s;
  rates_per_s[kSerpDelta_rad] = eq.omega_dor_rad_s - eq.omega_lat_rad_s;
}

double UnitGaussian(double l_SL, double mu_SL, double sigma_SL, BendGaussian form) {
  const double k = form == BendGaussian::kTwoSigmaSquared ? 2.0 : 1.0;
  const double e = l_SL - mu_SL;
  return std::exp(-e * e / (k * sigma_SL * sigma_SL));
}

GaitFunction::GaitFunction(const GaitFunctionOptions& options) : options_(options) {
  const int model = static_cast<int>(options.model);
  if (model < 0 || model > static_cast<int>(GaitModel::kPipeCrawlBend)) {
    Bad("model must be one of serpenoid, helix, pipe_crawl, pipe_crawl_bend, got " + std::to_string(model));
  }
  const bool pipe = options.model == GaitModel::kPipeCrawl || options.model == GaitModel::kPipeCrawlBend;
  const int min_joints = pipe && options.discretization == PipeDiscretization::kEndpoints ? 2 : 1;
  if (options.joint_count < min_joints || options.joint_count > kMaxGaitJoints) {
    Bad("joint_count must be in " + std::to_string(min_joints) + ".." + std::to_string(kMaxGaitJoints) +
        " for this model, got " + std::to_string(options.joint_count));
  }
  if (!std::isfinite(options.joint_length_SL)) Bad("joint_length_SL must be finite");
  if (options.discretization != PipeDiscretization::kEndpoints &&
      options.discretization != PipeDiscretization::kMidpoints) {
    Bad("discretization must be endpoints or midpoints");
  }
  if (options.gaussian != BendGaussian::kTwoSigmaSquared && options.gaussian != BendGaussian::kSigmaSquared) {
    Bad("gaussian must be two_sigma_squared or sigma_squared");
  }
  m_ = options.joint_count;
  p_ = ParameterCount(options.model);
  gauss_k_ = options.gaussian == BendGaussian::kTwoSigmaSquared ? 2.0 : 1.0;
  const double n_joints = static_cast<double>(m_);
  for (int i = 0; i < m_; ++i) {
    const auto k = static_cast<std::size_t>(i);
    lateral_[k] = (i % 2 == 0) == options.head_joint_lateral;
    l_[k] = options.discretization == PipeDiscretization::kEndpoints
                ? static_cast<double>(i) / (n_joints - 1.0)
                : (static_cast<double>(i) + 0.5) / n_joints;
    d_[k] = options.joint_length_SL > 0 ? options.joint_length_SL : 1.0 / n_joints;
  }
}

double GaitFunction::Angle(std::span<const double> params, int joint) const {
  std::array<double, kMaxGaitParameters> unused{};
  return AngleAndGradient(params, joint, unused);
}

// The formulas of gait spec 3.8 (pipe gaits, helix) and their serpenoid analogues. Written once
// with the gradient: the value and the derivatives share every transcendental.
double GaitFunction::AngleAndGradient(std::span<const double> a, int joint, std::span<double> grad) const {
  const auto k = static_cast<std::size_t>(joint);
  const bool lat = lateral_[k];
  const double n = ModuleNumber(joint);
  switch (options_.model) {
    case GaitModel::kSerpenoid: {
      for (int j = 0; j < 8; ++j) grad[static_cast<std::size_t>(j)] = 0.0;
      const double amp = lat ? a[kSerpALat_rad] : a[kSerpADor_rad];
      const double nu = lat ? a[kSerpNuLat_rad_per_module] : a[kSerpNuDor_rad_per_module];
      const double xi = a[kSerpGamma_rad] + nu * n + (lat ? 0.0 : a[kSerpDelta_rad]);
      const double s = std::sin(xi);
      const double c = std::cos(xi);
      grad[kSerpGamma_rad] = amp * c;
      if (lat) {
        grad[kSerpBetaLat_rad] = 1.0;
        grad[kSerpALat_rad] = s;
        grad[kSerpNuLat_rad_per_module] = amp * n * c;
        return a[kSerpBetaLat_rad] + amp * s;
      }
      grad[kSerpBetaDor_rad] = 1.0;
      grad[kSerpADor_rad] = s;
      grad[kSerpNuDor_rad_per_module] = amp * n * c;
      grad[kSerpDelta_rad] = amp * c;
      return a[kSerpBetaDor_rad] + amp * s;
    }
    case GaitModel::kHelix: {
      const double scale = options_.helix_phase_in_cycles ? kTwoPi : 1.0;
      const double xi = scale * (a[kGamma_cycles] + a[kNu] * n) + (lat ? 0.0 : std::numbers::pi / 2);
      const double s = std::sin(xi);
      const double c = std::cos(xi);
      const double amp = a[kAmplitude];
      grad[kGamma_cycles] = scale * amp * c;
      grad[kAmplitude] = s;
      grad[kNu] = scale * amp * n * c;
      return amp * s;
    }
    case GaitModel::kPipeCrawl:
    case GaitModel::kPipeCrawlBend: {
      const double l = l_[k];
      const double d = d_[k];
      const double xi = kTwoPi * (a[kGamma_cycles] + a[kNu] * l);
      // Lateral uses sin(xi); dorsal sin(xi + pi/2) = cos(xi), whose xi-derivative is -sin(xi).
      const double s = lat ? std::sin(xi) : std::cos(xi);
      const double ds = lat ? std::cos(xi) : -std::sin(xi);
      const double amp = a[kAmplitude];
      if (options_.model == GaitModel::kPipeCrawl) {
        grad[kGamma_cycles] = d * amp * kTwoPi * ds;
        grad[kAmplitude] = d * s;
        grad[kNu] = d * amp * kTwoPi * l * ds;
        return d * amp * s;
      }
      const double bend_amp = a[kBendAmplitude_rad_per_SL];
      const double phi = a[kBendDirection_rad];
      const double mu = a[kBendLocation_SL];
      const double sigma = a[kBendWidth_SL];
      const double e = l - mu;
      const double ks2 = gauss_k_ * sigma * sigma;
      const double g = std::exp(-e * e / ks2);          // phi(mu, sigma, l)
      const double big_g = std::exp(-e * e / (4.0 * ks2));  // phi(mu, 2 sigma, l)
      const double dg_dmu = g * 2.0 * e / ks2;
      const double dg_dsigma = g * 2.0 * e * e / (ks2 * sigma);
      const double dbig_g_dmu = big_g * 2.0 * e / (4.0 * ks2);
      const double dbig_g_dsigma = big_g * 2.0 * e * e / (4.0 * ks2 * sigma);
      // Bend direction factor: cos(phi) on lateral joints, -sin(phi) on dorsal ones.
      const double dir = lat ? std::cos(phi) : -std::sin(phi);
      const double ddir = lat ? -std::sin(phi) : -std::cos(phi);
      const double taper = 1.0 - big_g;
      grad[kGamma_cycles] = d * amp * taper * kTwoPi * ds;
      grad[kAmplitude] = d * taper * s;
      grad[kNu] = d * amp * taper * kTwoPi * l * ds;
      grad[kBendAmplitude_rad_per_SL] = d * dir * g;
      grad[kBendDirection_rad] = d * ddir * bend_amp * g;
      grad[kBendLocation_SL] = d * (-amp * s * dbig_g_dmu + dir * bend_amp * dg_dmu);
      grad[kBendWidth_SL] = d * (-amp * s * dbig_g_dsigma + dir * bend_amp * dg_dsigma);
      return d * (amp * taper * s + dir * bend_amp * g);
    }
  }
  return 0.0;
}

void GaitFunction::Evaluate(std::span<const double> params, std::span<double> angles_rad,
                            GaitJacobian* jacobian) const {
  std::array<double, kMaxGaitParameters> grad{};
  if (jacobian != nullptr) jacobian->resize(m_, p_);
  for (int i = 0; i < m_; ++i) {
    angles_rad[static_cast<std::size_t>(i)] = AngleAndGradient(params, i, grad);
    if (jacobian != nullptr) {
      for (int j = 0; j < p_; ++j) (*jacobian)(i, j) = grad[static_cast<std::size_t>(j)];
    }
  }
}

}  // namespace snake::common
