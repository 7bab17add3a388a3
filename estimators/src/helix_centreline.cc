#include "snake/estimators/helix_centreline.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>

#include <unsupported/Eigen/NonLinearOptimization>
#include <unsupported/Eigen/NumericalDiff>

#include "snake/common/assert.h"
#include "snake/common/random.h"

namespace snake::estimators {
namespace {

VirtualChassisOptions ChassisOptions(const HelixCentrelineOptions& o) {
  VirtualChassisOptions c;
  c.module_count = o.module_count;
  c.head_index = o.head_index;
  return c;
}

// The 4 parameters around the start frame (v0, e1, e2, a0): v = normalise(v0 + p0 e1 + p1 e2)
// (p0, p1: tangents of the two axis angles), a = a0 + p2 e1 + p3 e2.
struct StartFrame {
  Eigen::Vector3d v0, e1, e2, a0;
  void Line(const Eigen::Vector4d& p, Eigen::Vector3d* point, Eigen::Vector3d* axis) const {
    *axis = (v0 + p(0) * e1 + p(1) * e2).normalized();
    *point = a0 + p(2) * e1 + p(3) * e2;
  }
};

// d_i - mean(d) (A.5-A.6) as Levenberg-Marquardt's residual vector.
struct CylinderResiduals {
  using Scalar = double;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;

  const StartFrame* frame;
  std::span<const Eigen::Vector3d> positions;

  int inputs() const { return 4; }
  int values() const { return static_cast<int>(positions.size()); }
  int operator()(const Eigen::VectorXd& p, Eigen::VectorXd& f) const {
    Eigen::Vector3d a, v;
    frame->Line(p.head<4>(), &a, &v);
    double mean = 0;
    for (size_t i = 0; i < positions.size(); ++i) {
      const Eigen::Vector3d r = positions[i] - a;
      f(static_cast<Eigen::Index>(i)) = (r - r.dot(v) * v).norm();
      mean += f(static_cast<Eigen::Index>(i));
    }
    f.array() -= mean / static_cast<double>(positions.size());
    return 0;
  }
};

// mean(d_i) of A.5: the links' mean distance from the line through `point` along unit `axis`.
double MeanDistance(std::span<const Eigen::Vector3d> positions, const Eigen::Vector3d& point,
                    const Eigen::Vector3d& axis) {
  double sum = 0;
  for (const auto& x : positions) {
    const Eigen::Vector3d r = x - point;
    sum += (r - r.dot(axis) * axis).norm();
  }
  return sum / static_cast<double>(std::max<size_t>(positions.size(), 1));
}

}  // namespace

HelixCentreline::HelixCentreline(const HelixCentrelineOptions& options)
    : options_(options), chassis_(ChassisOptions(options)) {
  const auto& o = options;
  ThrowUnless(o.module_count >= 5 && o.module_count <= kMaxModules,
              "HelixCentrelineOptions::module_count must be in 5.." + std::to_string(kMaxModules) + ", got " +
                  std::to_string(o.module_count));
  ThrowUnless(o.reference_index >= -1 && o.reference_index < o.module_count,
              "HelixCentrelineOptions::reference_index must be -1 (the middle link) or in 0..module_count-1, got " +
                  std::to_string(o.reference_index));
  ThrowUnless(o.restarts >= 0 && o.restarts <= 1000,
              "HelixCentrelineOptions::restarts must be in 0..1000, got " + std::to_string(o.restarts));
  ThrowUnless(std::isfinite(o.restart_angle_rad) && o.restart_angle_rad >= 0 && o.restart_angle_rad < 1.5,
              "HelixCentrelineOptions::restart_angle_rad must be in [0, 1.5), got " +
                  std::to_string(o.restart_angle_rad));
  ThrowUnless(std::isfinite(o.restart_offset_fraction) && o.restart_offset_fraction >= 0,
              "HelixCentrelineOptions::restart_offset_fraction must be finite and >= 0");
  ThrowUnless(o.principal_axis_starts >= 1 && o.principal_axis_starts <= 3,
              "HelixCentrelineOptions::principal_axis_starts must be 1, 2 or 3, got " +
                  std::to_string(o.principal_axis_starts));
  ThrowUnless(o.max_evaluations >= 10, "HelixCentrelineOptions::max_evaluations must be >= 10, got " +
                                           std::to_string(o.max_evaluations));
}

double HelixCentreline::Residual(std::span<const Eigen::Vector3d> positions, const Eigen::Vector3d& point,
                                 const Eigen::Vector3d& axis) {
  std::array<double, kMaxModules> d{};
  double mean = 0;
  const size_t n = std::min(positions.size(), d.size());
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d r = positions[i] - point;
    d[i] = (r - r.dot(axis) * axis).norm();
    mean += d[i];
  }
  mean /= static_cast<double>(std::max<size_t>(n, 1));
  double e = 0;
  for (size_t i = 0; i < n; ++i) e += (d[i] - mean) * (d[i] - mean);
  return e;
}

ChainStatus HelixCentreline::Compute(std::span<const Eigen::Isometry3d> modules, const Eigen::Vector3d* previous_axis,
                                     HelixCentrelineEstimate* out) const {
  SNAKE_DEMAND(out != nullptr);
  const auto m = static_cast<size_t>(options_.module_count);
  if (modules.size() != m) return ChainStatus::kWrongSize;
  if (previous_axis != nullptr && !previous_axis->allFinite()) return ChainStatus::kNonFinite;
  BodyFrameEstimate vc;
  const ChainStatus status = chassis_.ComputeRelativeTo(modules, nullptr, &vc);  // checks finiteness
  if (status != ChainStatus::kOk) return status;

  std::array<Eigen::Vector3d, kMaxModules> p;
  for (size_t i = 0; i < m; ++i) p[i] = modules[i].translation();
  const std::span<const Eigen::Vector3d> positions(p.data(), m);
  const Eigen::Matrix3d axes = vc.body_in_base.linear();
  const Eigen::Vector3d p_bar = vc.body_in_base.translation();
  HelixCentrelineEstimate est;
  est.start_residual_m2 = Residual(positions, p_bar, axes.col(0));
  double best_residual = est.start_residual_m2;
  Eigen::Vector3d best_point = p_bar, best_axis = axes.col(0);
  Rng rng(options_.seed);
  const double spread = std::tan(options_.restart_angle_rad);
  for (int k = 0; k < options_.principal_axis_starts; ++k) {
    // The start frame: v0 the k-th principal axis, e1 and e2 the other two.
    StartFrame frame;
    frame.v0 = axes.col(k);
    frame.e1 = axes.col((k + 1) % 3);
    frame.e2 = axes.col((k + 2) % 3);
    frame.a0 = p_bar;
    const double start_radius = MeanDistance(positions, frame.a0, frame.v0);
    CylinderResiduals functor{&frame, positions};
    Eigen::NumericalDiff<CylinderResiduals> numerical(functor);
    for (int start = 0; start <= options_.restarts; ++start) {
      Eigen::VectorXd x = Eigen::VectorXd::Zero(4);
      if (start > 0) {
        x << spread * rng.Normal(), spread * rng.Normal(),
            options_.restart_offset_fraction * start_radius * rng.Normal(),
            options_.restart_offset_fraction * start_radius * rng.Normal();
      }
      Eigen::LevenbergMarquardt<Eigen::NumericalDiff<CylinderResiduals>> lm(numerical);
      lm.parameters.maxfev = options_.max_evaluations;
      lm.parameters.xtol = 1e-14;
      lm.parameters.ftol = 1e-16;
      (void)lm.minimize(x);
      est.evaluations += lm.nfev;
      ++est.starts;
      if (!x.allFinite()) continue;
      Eigen::Vector3d a, v;
      frame.Line(x.head<4>(), &a, &v);
      const double e = Residual(positions, a, v);
      if (e < best_residual) {
        best_residual = e;
        best_point = a;
        best_axis = v;
        est.start_axis = k;
      }
    }
  }

  const Eigen::Vector3d a = best_point;
  Eigen::Vector3d v = best_axis;
  // z: continuous with the previous axis, else toward the head.
  const bool flip = previous_axis != nullptr
                        ? v.dot(*previous_axis) < 0
                        : v.dot(p[static_cast<size_t>(options_.head_index)] - p_bar) < 0;
  if (flip) v = -v;
  const size_t ref = options_.reference_index >= 0 ? static_cast<size_t>(options_.reference_index) : m / 2;
  const Eigen::Vector3d r = p[ref] - a;
  const Eigen::Vector3d y = r - r.dot(v) * v;
  const double radius = MeanDistance(positions, a, v);
  if (!(y.norm() > 1e-9 * std::max(radius, 1e-3))) return ChainStatus::kDegenerateShape;
  Eigen::Matrix3d rot;
  rot.col(1) = y.normalized();
  rot.col(2) = v;
  rot.col(0) = rot.col(1).cross(rot.col(2));  // x = y x z (spec 3.3: right-handed)
  est.body_in_base.setIdentity();
  est.body_in_base.linear() = rot;
  est.body_in_base.translation() = a + (p_bar - a).dot(v) * v;
  est.axis = v;
  est.radius_m = radius;
  est.residual_m2 = best_residual;
  est.start_angle_rad = std::acos(std::min(1.0, std::abs(v.dot(axes.col(0)))));
  *out = est;
  return ChainStatus::kOk;
}

}  // namespace snake::estimators
