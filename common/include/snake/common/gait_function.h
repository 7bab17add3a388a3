#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Core>

// The gait function theta = g(alpha) of the thesis (spec thesis_gaits_compliance.md, "the gait
// spec": sections 2.1-2.7): a pure function of the gait parameters and the joint index, with its
// analytic Jacobian (gait spec 3.8). It lives in common because two layers need the same math:
// the gaits library generates commands with it and the gait-parameter EKF (estimators) uses it as
// its measurement model, so commands and estimates share parameter vectors, order and units
// (listed per model below). Common conventions (gait spec section 7):
//   - joint index i = 0 ... m-1 from the head; the thesis's module number is n = i + 1;
//   - joint n = 1 (the head joint) is lateral, then dorsal, lateral, ... (Fig. 2.3) unless
//     GaitFunctionOptions::head_joint_lateral is false;
//   - "dorsal" waves lead the lateral ones by delta (serpenoid) or pi/2 (helix, pipe gaits).
// Time does not appear: a gait that advances with time does so through its phase parameter,
// whose EKF rate is the temporal frequency (gamma = omega t, gait spec 5.3).
namespace snake::common {

inline constexpr int kMaxGaitJoints = 64;
inline constexpr int kMaxGaitParameters = 8;

enum class GaitModel : uint8_t {
  /// Compound serpenoid curve (eq. 2.1-2.2) in phase form, 8 parameters (SerpenoidParameter):
  ///   lateral  theta = beta_lat + A_lat sin(gamma + nu_lat n)
  ///   dorsal   theta = beta_dor + A_dor sin(gamma + nu_dor n + delta)
  /// gamma = omega_lat t (rad) and delta absorbs (omega_dor - omega_lat) t, so eq. 2.1 with any
  /// omega_lat, omega_dor is covered (SerpenoidFromEquation21). Sidewinding is delta = pi/4
  /// (A.3.1), rolling nu = 0 and delta = pi/2 (A.3.2).
  kSerpenoid = 0,
  /// Ch. 3 rolling helix / pole climbing (eq. 3.1-3.3), 3 parameters [gamma, A, nu]:
  ///   lateral theta = A sin(xi), dorsal theta = A sin(xi + pi/2), xi = 2 pi (gamma + nu n)
  /// gamma in cycles (unwrapped), A in rad, nu in cycles/module (reading 2 of gait spec 6: the
  /// 2 pi of (5.2); `helix_phase_in_cycles = false` takes (3.2) as printed, xi = gamma + nu n,
  /// gamma in rad and nu in rad/module).
  kHelix = 1,
  /// Ch. 5 base pipe crawling (eq. 5.1-5.3), bending mode off, 3 parameters [gamma, A, nu]:
  ///   lateral theta = d_l A sin(xi), dorsal theta = d_l A sin(xi + pi/2), xi = 2 pi (gamma + nu l)
  /// gamma in cycles, A in rad/SL, nu in cycles/SL; l and d_l per PipeDiscretization.
  kPipeCrawl = 2,
  /// Ch. 5 modified pipe-crawling gait with the Gaussian bending mode (eq. 5.4-5.5),
  /// 7 parameters [gamma, A, nu, A_kappa, phi, mu, sigma] (PipeParameter):
  ///   lateral theta = d_l (A_l sin(xi)        + cos(phi) A_kappa g(mu, sigma, l))
  ///   dorsal  theta = d_l (A_l sin(xi + pi/2) - sin(phi) A_kappa g(mu, sigma, l))
  ///   A_l = A (1 - g(mu, 2 sigma, l))
  /// A_kappa in rad/SL, phi in rad, mu and sigma in SL. The taper acts even when A_kappa = 0
  /// (gait spec 2.7, G8): "bending mode off" is kPipeCrawl, not A_kappa = 0.
  kPipeCrawlBend = 3,
};
std::string_view ToString(GaitModel model);
/// Number of gait parameters p of a model (the EKF state has 2p entries).
int ParameterCount(GaitModel model);

/// Parameter indices of kSerpenoid (units: rad, rad/module).
enum SerpenoidParameter : int {
  kSerpGamma_rad = 0,
  kSerpBetaLat_rad,
  kSerpALat_rad,
  kSerpNuLat_rad_per_module,
  kSerpBetaDor_rad,
  kSerpADor_rad,
  kSerpNuDor_rad_per_module,
  kSerpDelta_rad,
};

/// Parameter indices of kHelix, kPipeCrawl (the first three) and kPipeCrawlBend (all seven).
enum PipeParameter : int {
  kGamma_cycles = 0,
  kAmplitude,         // rad (kHelix) or rad/SL (pipe gaits)
  kNu,                // cycles/module (kHelix) or cycles/SL (pipe gaits)
  kBendAmplitude_rad_per_SL,
  kBendDirection_rad,
  kBendLocation_SL,
  kBendWidth_SL,
};

/// Eq. 2.1-2.2 as written, with both temporal frequencies (gait spec 2.1, test G1).
struct SerpenoidEquation21 {
  double beta_lat_rad = 0;
  double amplitude_lat_rad = 0;
  double omega_lat_rad_s = 0;
  double nu_lat_rad_per_module = 0;
  double beta_dor_rad = 0;
  double amplitude_dor_rad = 0;
  double omega_dor_rad_s = 0;
  double nu_dor_rad_per_module = 0;
  double delta_rad = 0;
};
/// The kSerpenoid parameter vector at time t, and its rate (gamma' = omega_lat,
/// delta' = omega_dor - omega_lat, the rest 0).
void SerpenoidFromEquation21(const SerpenoidEquation21& eq, double time_s,
                             std::span<double, kSerpDelta_rad + 1> params,
                             std::span<double, kSerpDelta_rad + 1> rates_per_s);

/// Where the normalised position l of joint n lies (gait spec 2.5; ambiguity 11).
enum class PipeDiscretization : uint8_t {
  kEndpoints = 0,  // (a) l_n = (n - 1) / (N - 1): 0 at the head joint, 1 at the tail joint (default)
  kMidpoints = 1,  // (b) l_n = (n - 1/2) / N
};

/// Form of the unit-peak Gaussian of the bending mode (gait spec 2.7; ambiguity 10).
enum class BendGaussian : uint8_t {
  kTwoSigmaSquared = 0,  // exp(-(l - mu)^2 / (2 sigma^2)) (default)
  kSigmaSquared = 1,     // exp(-(l - mu)^2 / sigma^2)
};

/// The unit-peak Gaussian phi(mu, sigma, l) of the bending mode (eq. 5.4), for the gaits library
/// to match the measurement model.
double UnitGaussian(double l_SL, double mu_SL, double sigma_SL, BendGaussian form = BendGaussian::kTwoSigmaSquared);

struct GaitFunctionOptions {
  GaitModel model = GaitModel::kPipeCrawlBend;
  /// m, the number of joints (1 ... kMaxGaitJoints; the pipe gaits need 2 for kEndpoints).
  int joint_count = 16;
  /// Joint n = 1 is lateral (Fig. 2.3: lateral 1, 3, ..., dorsal 2, 4, ...).
  bool head_joint_lateral = true;
  /// kHelix only: xi = 2 pi (gamma + nu n) with gamma in cycles (true; reading 2) or
  /// xi = gamma + nu n (false; (3.2) as printed).
  bool helix_phase_in_cycles = true;
  /// Pipe gaits: l_n and d_l. joint_length_SL <= 0 means d_l = 1/N (reading 11's default).
  PipeDiscretization discretization = PipeDiscretization::kEndpoints;
  double joint_length_SL = 0.0;
  BendGaussian gaussian = BendGaussian::kTwoSigmaSquared;
};

/// Jacobian d theta / d alpha, m x p, sized at most 64 x 8 (never allocates).
using GaitJacobian =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxGaitJoints, kMaxGaitParameters>;

class GaitFunction {
 public:
  /// @throws std::invalid_argument naming the option: joint_count out of range, a non-finite
  /// joint length.
  explicit GaitFunction(const GaitFunctionOptions& options = {});

  int joint_count() const { return m_; }
  int parameter_count() const { return p_; }
  GaitModel model() const { return options_.model; }
  const GaitFunctionOptions& options() const { return options_; }

  bool IsLateral(int joint) const { return lateral_[static_cast<std::size_t>(joint)]; }
  /// The module number n of the gait equations (joint + 1) and, for the pipe gaits, l and d_l.
  double ModuleNumber(int joint) const { return static_cast<double>(joint + 1); }
  double NormalizedPosition_SL(int joint) const { return l_[static_cast<std::size_t>(joint)]; }
  double JointLength_SL(int joint) const { return d_[static_cast<std::size_t>(joint)]; }

  /// theta of one joint. `params` has parameter_count() entries; no checks (hot path).
  double Angle(std::span<const double> params, int joint) const;
  /// theta of one joint and its gradient (parameter_count() entries) by the analytic formulas.
  double AngleAndGradient(std::span<const double> params, int joint, std::span<double> gradient) const;
  /// All m joint angles, and optionally the m x p Jacobian (resized, no allocation).
  void Evaluate(std::span<const double> params, std::span<double> angles_rad,
                GaitJacobian* jacobian = nullptr) const;

 private:
  GaitFunctionOptions options_;
  int m_ = 0;
  int p_ = 0;
  double gauss_k_ = 2.0;  // g = exp(-(l - mu)^2 / (k sigma^2))
  std::array<bool, kMaxGaitJoints> lateral_{};
  std::array<double, kMaxGaitJoints> l_{};
  std::array<double, kMaxGaitJoints> d_{};
};

}  // namespace snake::common
