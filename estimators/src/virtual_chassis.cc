#include "snake/estimators/virtual_chassis.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include "snake/common/assert.h"

namespace snake::estimators {
namespace {

// Below this S1 (m) all positions coincide and no frame exists.
constexpr double kCoincidentS1M = 1e-12;
// Cosines below this count as perpendicular in the initial sign rules.
constexpr double kTieCos = 1e-9;

// The zero-mean positions and their principal axes (A.1-A.3).
struct Shape {
  Eigen::Vector3d centroid;
  std::array<Eigen::Vector3d, kMaxModules> centred;
  Eigen::Matrix3d axes;  // columns v1, v2, v3: the principal directions, S1 >= S2 >= S3
  Eigen::Vector3d s;     // |P v_k|, m
};

bool AllFinite(std::span<const Eigen::Isometry3d> modules) {
  for (const auto& pose : modules) {
    if (!pose.matrix().allFinite()) return false;
  }
  return true;
}

ChainStatus Analyse(int module_count, std::span<const Eigen::Isometry3d> modules, Shape* shape) {
  if (modules.size() != static_cast<size_t>(module_count)) return ChainStatus::kWrongSize;
  if (!AllFinite(modules)) return ChainStatus::kNonFinite;
  const size_t n = modules.size();
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& pose : modules) sum += pose.translation();
  shape->centroid = sum / static_cast<double>(n);
  // Two passes (centre, then scatter) so the scatter does not lose digits to the offset.
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < n; ++i) {
    shape->centred[i] = modules[i].translation() - shape->centroid;
    scatter.noalias() += shape->centred[i] * shape->centred[i].transpose();
  }
  // A.3.5 / spec 3.1: the eigenvectors of P^T P are V of P's SVD. Eigen sorts ascending.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  if (eig.info() != Eigen::Success) return ChainStatus::kNonFinite;
  for (int k = 0; k < 3; ++k) shape->axes.col(k) = eig.eigenvectors().col(2 - k).normalized();
  for (int k = 0; k < 3; ++k) {
    double ss = 0;
    for (size_t i = 0; i < n; ++i) {
      const double d = shape->centred[i].dot(shape->axes.col(k));
      ss += d * d;
    }
    shape->s(k) = std::sqrt(ss);
  }
  if (!(shape->s(0) > kCoincidentS1M)) return ChainStatus::kDegenerateShape;
  return ChainStatus::kOk;
}

// 3t^2 - 2t^3 on [0, 1]: the weight of the principal axes in the straight-to-bent blend.
double Smoothstep(double t) {
  t = std::clamp(t, 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// A.4 classes from the singular values (spec 3.5's reading) and the principal axes' weight.
void Classify(const VirtualChassisOptions& o, const Eigen::Vector3d& s, uint8_t* flags, double* principal_weight) {
  const double r21 = s(1) / s(0);
  const double r32 = s(1) > 0 ? s(2) / s(1) : 0.0;
  *flags = 0;
  const bool straight = r21 <= o.straight_ratio || s(1) < o.straight_s2_m;
  if (straight) *flags |= kStraight;
  if (r21 > o.ambiguous_ratio) *flags |= kAmbiguousXY;
  if (!straight && s(2) >= o.straight_s2_m && r32 > o.ambiguous_ratio) *flags |= kAmbiguousYZ;
  if (straight) {
    *principal_weight = 0;
  } else if (o.determined_ratio <= o.straight_ratio) {
    *principal_weight = 1;
  } else {
    *principal_weight = Smoothstep((r21 - o.straight_ratio) / (o.determined_ratio - o.straight_ratio));
  }
}

void PrincipalFrame(const VirtualChassisOptions& o, const Eigen::Vector3d& up_in_head, const Shape& shape,
                    const Eigen::Isometry3d& head, const Eigen::Matrix3d* reference, BodyFrameEstimate* out) {
  uint8_t flags = 0;
  double w = 1;
  Classify(o, shape.s, &flags, &w);
  Eigen::Vector3d x = shape.axes.col(0);
  if (reference != nullptr) {
    if (x.dot(reference->col(0)) < 0) x = -x;  // A.2.1
  } else {
    flags |= kInitialSigns;
    if (x.dot(head.translation() - shape.centroid) < 0) x = -x;  // A11: toward the head
  }
  const Eigen::Vector3d up = head.linear() * up_in_head;
  Eigen::Vector3d y_p = shape.axes.col(1) - shape.axes.col(1).dot(x) * x;
  y_p.normalize();
  if (reference != nullptr) {
    if (y_p.dot(reference->col(1)) < 0) y_p = -y_p;  // A.2.1
  } else {
    // A11: z . up >= 0. Where z is perpendicular to up (a shape bent only about a horizontal
    // axis: its plane is vertical) that test is decided by rounding, so within kTieCos it is
    // y . up >= 0 instead.
    const double z_up = x.cross(y_p).dot(up);
    if (std::abs(z_up) < kTieCos ? y_p.dot(up) < 0 : z_up < 0) y_p = -y_p;
  }
  Eigen::Vector3d y = y_p;
  if (w < 1) {
    // Fallback (A.6.2): the roll about x fixed to the head module, z_f = up perpendicular to x.
    Eigen::Vector3d u = up - up.dot(x) * x;
    if (u.norm() < 1e-6) {
      // Up along the backbone (a misconfigured up_in_head): the head axis most perpendicular to x.
      int best = 0;
      for (int k = 1; k < 3; ++k) {
        if (std::abs(head.linear().col(k).dot(x)) < std::abs(head.linear().col(best).dot(x))) best = k;
      }
      u = head.linear().col(best) - head.linear().col(best).dot(x) * x;
    }
    const Eigen::Vector3d z_f = u.normalized();
    const Eigen::Vector3d y_f = z_f.cross(x);
    if (w <= 0) {
      y = y_f;
    } else {
      // Turn about x from y_f toward y_p by the fraction w of the angle between them.
      const double angle = w * std::atan2(y_p.dot(z_f), y_p.dot(y_f));
      y = std::cos(angle) * y_f + std::sin(angle) * z_f;
    }
  }
  out->body_in_base.setIdentity();
  out->body_in_base.linear().col(0) = x;
  out->body_in_base.linear().col(1) = y;
  out->body_in_base.linear().col(2) = x.cross(y);  // right-handed (A.2.1)
  out->body_in_base.translation() = shape.centroid;
  out->singular_values_m = shape.s;
  out->flags = flags;
  out->fallback_weight = 1 - w;
}

// R = V M U^T of C = U S V^T (A.8-A.10); returns S2(C) / S1(C).
double Kabsch(const Eigen::Matrix3d& c, Eigen::Matrix3d* rotation) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(c, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const double d = svd.matrixU().determinant() * svd.matrixV().determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Vector3d m(1, 1, d);
  *rotation = svd.matrixV() * m.asDiagonal() * svd.matrixU().transpose();
  const Eigen::Vector3d s = svd.singularValues();
  return s(0) > 0 ? s(1) / s(0) : 0.0;
}

// The smallest rotation taking unit a to unit b (a . b >= 0 here).
Eigen::Matrix3d MinimalRotation(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return Eigen::Quaterniond::FromTwoVectors(a, b).toRotationMatrix();
}

void CheckOptions(const VirtualChassisOptions& o) {
  ThrowUnless(o.module_count >= 3 && o.module_count <= kMaxModules,
              "VirtualChassisOptions::module_count must be in 3.." + std::to_string(kMaxModules) + ", got " +
                  std::to_string(o.module_count));
  ThrowUnless(o.head_index >= 0 && o.head_index < o.module_count,
              "VirtualChassisOptions::head_index must be in 0..module_count-1, got " + std::to_string(o.head_index));
  ThrowUnless(o.up_in_head.allFinite() && o.up_in_head.norm() > 1e-9,
              "VirtualChassisOptions::up_in_head must be a finite non-zero vector");
  ThrowUnless(std::isfinite(o.straight_ratio) && o.straight_ratio >= 0 && o.straight_ratio < 1,
              "VirtualChassisOptions::straight_ratio must be in [0, 1), got " + std::to_string(o.straight_ratio));
  ThrowUnless(std::isfinite(o.determined_ratio) && o.determined_ratio >= o.straight_ratio && o.determined_ratio <= 1,
              "VirtualChassisOptions::determined_ratio must be in [straight_ratio, 1], got " +
                  std::to_string(o.determined_ratio));
  ThrowUnless(std::isfinite(o.straight_s2_m) && o.straight_s2_m >= 0,
              "VirtualChassisOptions::straight_s2_m must be finite and >= 0, got " + std::to_string(o.straight_s2_m));
  ThrowUnless(std::isfinite(o.ambiguous_ratio) && o.ambiguous_ratio > 0 && o.ambiguous_ratio <= 1,
              "VirtualChassisOptions::ambiguous_ratio must be in (0, 1], got " + std::to_string(o.ambiguous_ratio));
}

}  // namespace

VirtualChassis::VirtualChassis(const VirtualChassisOptions& options) : options_(options) {
  CheckOptions(options);
  up_unit_ = options.up_in_head.normalized();
}

ChainStatus VirtualChassis::Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out) {
  const ChainStatus status = ComputeRelativeTo(modules, has_previous_ ? &previous_ : nullptr, out);
  if (status == ChainStatus::kOk) SetPrevious(out->body_in_base.linear());
  return status;
}

ChainStatus VirtualChassis::ComputeRelativeTo(std::span<const Eigen::Isometry3d> modules,
                                              const Eigen::Matrix3d* reference, BodyFrameEstimate* out) const {
  SNAKE_DEMAND(out != nullptr);
  if (reference != nullptr && !reference->allFinite()) return ChainStatus::kNonFinite;
  Shape shape;
  const ChainStatus status = Analyse(options_.module_count, modules, &shape);
  if (status != ChainStatus::kOk) return status;
  PrincipalFrame(options_, up_unit_, shape, modules[static_cast<size_t>(options_.head_index)], reference, out);
  return ChainStatus::kOk;
}

ChainStatus WahbaRotation(std::span<const Eigen::Vector3d> a, std::span<const Eigen::Vector3d> b,
                          Eigen::Matrix3d* rotation) {
  SNAKE_DEMAND(rotation != nullptr);
  if (a.size() != b.size() || a.size() < 3 || a.size() > static_cast<size_t>(kMaxModules)) {
    return ChainStatus::kWrongSize;
  }
  Eigen::Vector3d ca = Eigen::Vector3d::Zero(), cb = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) {
    if (!a[i].allFinite() || !b[i].allFinite()) return ChainStatus::kNonFinite;
    ca += a[i];
    cb += b[i];
  }
  ca /= static_cast<double>(a.size());
  cb /= static_cast<double>(b.size());
  Eigen::Matrix3d c = Eigen::Matrix3d::Zero();  // A B^T (A.7)
  for (size_t i = 0; i < a.size(); ++i) c.noalias() += (a[i] - ca) * (b[i] - cb).transpose();
  const double ratio = Kabsch(c, rotation);
  return ratio > 1e-12 ? ChainStatus::kOk : ChainStatus::kDegenerateShape;
}

ShapeMatchingChassis::ShapeMatchingChassis(const VirtualChassisOptions& options)
    : initial_(options), module_count_(options.module_count) {}

ChainStatus ShapeMatchingChassis::Compute(std::span<const Eigen::Isometry3d> modules, BodyFrameEstimate* out) {
  SNAKE_DEMAND(out != nullptr);
  Shape shape;
  const ChainStatus status = Analyse(module_count_, modules, &shape);
  if (status != ChainStatus::kOk) return status;
  const auto n = static_cast<size_t>(module_count_);
  BodyFrameEstimate est;
  Eigen::Matrix3d r;
  Eigen::Vector3d axis = shape.axes.col(0);
  if (!has_previous_) {
    PrincipalFrame(initial_.options(), initial_.options().up_in_head.normalized(), shape,
                   modules[static_cast<size_t>(initial_.options().head_index)], nullptr, &est);
    r = est.body_in_base.linear();
    if (axis.dot(r.col(0)) < 0) axis = -axis;
  } else {
    double principal_weight = 1;
    Classify(initial_.options(), shape.s, &est.flags, &principal_weight);
    if (axis.dot(previous_axis_) < 0) axis = -axis;
    if ((est.flags & kStraight) != 0 || previous_straight_) {
      // No rotation about a line is observable: follow the line by the smallest rotation.
      r = MinimalRotation(previous_axis_, axis) * previous_;
    } else {
      Eigen::Matrix3d c = Eigen::Matrix3d::Zero();  // A B^T (A.7), A = previous shape in its frame
      for (size_t i = 0; i < n; ++i) c.noalias() += previous_shape_[i] * shape.centred[i].transpose();
      Kabsch(c, &r);
    }
    est.fallback_weight = (est.flags & kStraight) != 0 ? 1.0 : 0.0;
  }
  for (size_t i = 0; i < n; ++i) previous_shape_[i] = r.transpose() * shape.centred[i];
  previous_ = r;
  previous_axis_ = axis;
  previous_straight_ = (est.flags & kStraight) != 0;
  has_previous_ = true;
  out->body_in_base.setIdentity();
  out->body_in_base.linear() = r;
  out->body_in_base.translation() = shape.centroid;
  out->singular_values_m = shape.s;
  out->flags = est.flags;
  out->fallback_weight = est.fallback_weight;
  return ChainStatus::kOk;
}

ChainStatus ExpressInBody(const Eigen::Isometry3d& body_in_base, std::span<const Eigen::Isometry3d> in_base,
                          std::span<Eigen::Isometry3d> in_body) {
  if (in_base.size() != in_body.size()) return ChainStatus::kWrongSize;
  if (!body_in_base.matrix().allFinite()) return ChainStatus::kNonFinite;
  const Eigen::Isometry3d inverse = body_in_base.inverse(Eigen::Isometry);
  for (size_t i = 0; i < in_base.size(); ++i) in_body[i] = inverse * in_base[i];
  return ChainStatus::kOk;
}

}  // namespace snake::estimators
