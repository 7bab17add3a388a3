#include "snake/estimators/pose_model.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "snake/common/assert.h"

namespace snake::estimators {
namespace {

// Below this |w| dt the closed forms switch to their series (relative error ~ (|w| dt)^4).
constexpr double kSmallAngle = 1e-6;

// Psi(w) q = Xi(q) w (Psi of (4.6) is linear in w).
Eigen::Matrix<double, 4, 3> Xi(const Eigen::Vector4d& q) {
  Eigen::Matrix<double, 4, 3> xi;
  xi << q(1), q(2), q(3),  //
      -q(0), q(3), -q(2),  //
      -q(3), -q(0), q(1),  //
      q(2), -q(1), -q(0);
  return xi;
}

// dq_k/dw_eff for q_k = (cos(s) I - g(r) Psi(w)) q, s = r dt / 2, r = |w|, g(r) = sin(s) / r.
Eigen::Matrix<double, 4, 3> QuaternionRateJacobian(const Eigen::Vector4d& q, const Eigen::Vector3d& w, double dt) {
  const double r = w.norm();
  const double s = 0.5 * r * dt;
  double g = 0, gp_over_r = 0;  // g(r) and g'(r) / r
  if (s < kSmallAngle) {
    g = 0.5 * dt * (1 - s * s / 6);
    gp_over_r = -dt * dt * dt / 24;
  } else {
    g = std::sin(s) / r;
    gp_over_r = (0.5 * dt * r * std::cos(s) - std::sin(s)) / (r * r * r);
  }
  const Eigen::Matrix<double, 4, 3> xi = Xi(q);
  // d(cos s)/dw = -sin(s) dt/2 w^T / r = -(dt/2) g w^T.
  return -0.5 * dt * g * q * w.transpose() - g * xi - gp_over_r * (xi * w) * w.transpose();
}

Eigen::Vector3d EffectiveRate(const PoseModelOptions& o, const Eigen::Ref<const Eigen::VectorXd>& x, double dt) {
  Eigen::Vector3d w = x.segment<3>(kRateState);
  if (o.quaternion_rate == QuaternionRate::kMidpoint) w += 0.5 * dt * x.segment<3>(kAngularAccelState);
  return w;
}

double Blend(const PoseModelOptions& o, bool has_commands) { return has_commands ? o.command_blend : 0.0; }

}  // namespace

Eigen::Vector3d RollPitchYaw(const Eigen::Matrix3d& r) {
  return {std::atan2(r(2, 1), r(2, 2)), std::asin(std::clamp(-r(2, 0), -1.0, 1.0)), std::atan2(r(1, 0), r(0, 0))};
}

Eigen::Matrix3d QuaternionToRotation(const Eigen::Vector4d& q) {
  const Eigen::Quaterniond u(q(0), q(1), q(2), q(3));
  return u.normalized().toRotationMatrix();
}

Eigen::Vector3d VeeAntisymmetric(const Eigen::Matrix3d& x) {
  return 0.5 * Eigen::Vector3d(x(2, 1) - x(1, 2), x(0, 2) - x(2, 0), x(1, 0) - x(0, 1));
}

PoseModel::PoseModel(const PoseModelOptions& options)
    : options_(options),
      m_(options.kinematics.module_count),
      kinematics_(options.kinematics),
      chassis_(options.chassis) {
  ThrowUnless(options.chassis.module_count == options.kinematics.module_count,
              "PoseModelOptions: chassis.module_count (" + std::to_string(options.chassis.module_count) +
                  ") must equal kinematics.module_count (" + std::to_string(options.kinematics.module_count) + ")");
  ThrowUnless(std::isfinite(options.accel_damping_per_s) && options.accel_damping_per_s >= 0,
              "PoseModelOptions::accel_damping_per_s must be finite and >= 0");
  ThrowUnless(std::isfinite(options.command_blend) && options.command_blend >= 0 && options.command_blend <= 1,
              "PoseModelOptions::command_blend must be in [0, 1]");
  ThrowUnless(options.gravity_m_s2.allFinite(), "PoseModelOptions::gravity_m_s2 must be finite");
  ThrowUnless(BodyFrameKindName(options.body_frame) != "?", "PoseModelOptions::body_frame is not a BodyFrameKind");
  ThrowUnless(std::isfinite(options.shape_step_s) && options.shape_step_s >= 0,
              "PoseModelOptions::shape_step_s must be finite and >= 0 (0: the filter's dt)");
}

Eigen::Matrix4d PoseModel::Psi(const Eigen::Vector3d& w) {
  Eigen::Matrix4d psi;
  psi << 0, w(0), w(1), w(2),  //
      -w(0), 0, -w(2), w(1),   //
      -w(1), w(2), 0, -w(0),   //
      -w(2), -w(1), w(0), 0;
  return psi;
}

Eigen::Matrix4d PoseModel::QuaternionStep(const Eigen::Vector3d& w, double dt) {
  // Psi^2 = -|w|^2 I, so exp(-Psi dt/2) = cos(s) I - sin(s)/|w| Psi (spec 4.3).
  const double r = w.norm();
  const double s = 0.5 * r * dt;
  const double g = s < kSmallAngle ? 0.5 * dt * (1 - s * s / 6) : std::sin(s) / r;
  return std::cos(s) * Eigen::Matrix4d::Identity() - g * Psi(w);
}

void PoseModel::Process(const Eigen::Ref<const Eigen::VectorXd>& x, double dt, std::span<const double> cmd,
                        Eigen::Ref<Eigen::VectorXd> out) const {
  const int m = m_;
  const bool has_cmd = !cmd.empty();
  SNAKE_DEMAND(x.size() == state_size() && out.size() == state_size());
  SNAKE_DEMAND(!has_cmd || cmd.size() == static_cast<size_t>(m));
  out.segment<3>(kAccelState) = std::exp(-options_.accel_damping_per_s * dt) * x.segment<3>(kAccelState);  // 4.4
  out.segment<4>(kQuaternionState) =
      QuaternionStep(EffectiveRate(options_, x, dt), dt) * x.segment<4>(kQuaternionState);                   // 4.5
  out.segment<3>(kRateState) = x.segment<3>(kRateState) + dt * x.segment<3>(kAngularAccelState);            // 4.7
  out.segment<3>(kAngularAccelState) = x.segment<3>(kAngularAccelState);                                    // 4.8
  const auto th = x.segment(kJointState, m), thd = x.segment(JointRateState(m), m),
             thdd = x.segment(JointAccelState(m), m);
  out.segment(kJointState, m) = th + dt * thd + (0.5 * dt * dt) * thdd;  // 4.9
  out.segment(JointRateState(m), m) = thd + dt * thdd;                   // 4.10
  out.segment(JointAccelState(m), m) = thdd;                             // 4.11
  // 4.12 after 4.9-4.11 (spec 4.3's order); skipped without commands.
  const double lambda = Blend(options_, has_cmd);
  if (lambda > 0) {
    for (int j = 0; j < m; ++j) {
      double& v = out(JointRateState(m) + j);
      v = (1 - lambda) * v + lambda * cmd[static_cast<size_t>(j)];
    }
  }
}

void PoseModel::ProcessJacobian(const Eigen::Ref<const Eigen::VectorXd>& x, double dt, bool has_cmd,
                                Eigen::Ref<Eigen::MatrixXd> f) const {
  const int m = m_, n = state_size();
  SNAKE_DEMAND(f.rows() == n && f.cols() == n);
  f.setZero();
  f.block<3, 3>(kAccelState, kAccelState).diagonal().setConstant(std::exp(-options_.accel_damping_per_s * dt));
  const Eigen::Vector3d w = EffectiveRate(options_, x, dt);
  const Eigen::Vector4d q = x.segment<4>(kQuaternionState);
  f.block<4, 4>(kQuaternionState, kQuaternionState) = QuaternionStep(w, dt);
  const Eigen::Matrix<double, 4, 3> dq_dw = QuaternionRateJacobian(q, w, dt);
  f.block<4, 3>(kQuaternionState, kRateState) = dq_dw;
  if (options_.quaternion_rate == QuaternionRate::kMidpoint) {
    f.block<4, 3>(kQuaternionState, kAngularAccelState) = 0.5 * dt * dq_dw;
  }
  for (int k = 0; k < 3; ++k) {
    f(kRateState + k, kRateState + k) = 1;
    f(kRateState + k, kAngularAccelState + k) = dt;
    f(kAngularAccelState + k, kAngularAccelState + k) = 1;
  }
  const double keep = 1 - Blend(options_, has_cmd);
  for (int j = 0; j < m; ++j) {
    const int t = kJointState + j, td = JointRateState(m) + j, tdd = JointAccelState(m) + j;
    f(t, t) = 1;
    f(t, td) = dt;
    f(t, tdd) = 0.5 * dt * dt;
    f(td, td) = keep;
    f(td, tdd) = keep * dt;
    f(tdd, tdd) = 1;
  }
}

void PoseModel::ApplyProcessJacobian(const Eigen::Ref<const Eigen::VectorXd>& x, double dt, bool has_cmd,
                                     const Eigen::Ref<const Eigen::MatrixXd>& in,
                                     Eigen::Ref<Eigen::MatrixXd> out) const {
  const int m = m_;
  SNAKE_DEMAND(in.rows() == state_size() && out.rows() == state_size() && in.cols() == out.cols());
  const Eigen::Vector3d w = EffectiveRate(options_, x, dt);
  const Eigen::Matrix4d phi = QuaternionStep(w, dt);
  const Eigen::Matrix<double, 4, 3> dq_dw = QuaternionRateJacobian(x.segment<4>(kQuaternionState), w, dt);
  out.middleRows<3>(kAccelState) = std::exp(-options_.accel_damping_per_s * dt) * in.middleRows<3>(kAccelState);
  out.middleRows<4>(kQuaternionState).noalias() = phi * in.middleRows<4>(kQuaternionState);
  out.middleRows<4>(kQuaternionState).noalias() += dq_dw * in.middleRows<3>(kRateState);
  if (options_.quaternion_rate == QuaternionRate::kMidpoint) {
    out.middleRows<4>(kQuaternionState).noalias() += (0.5 * dt * dq_dw) * in.middleRows<3>(kAngularAccelState);
  }
  out.middleRows<3>(kRateState) = in.middleRows<3>(kRateState) + dt * in.middleRows<3>(kAngularAccelState);
  out.middleRows<3>(kAngularAccelState) = in.middleRows<3>(kAngularAccelState);
  const double keep = 1 - Blend(options_, has_cmd);
  const auto th = in.middleRows(kJointState, m), thd = in.middleRows(JointRateState(m), m),
             thdd = in.middleRows(JointAccelState(m), m);
  out.middleRows(kJointState, m) = th + dt * thd + (0.5 * dt * dt) * thdd;
  out.middleRows(JointRateState(m), m) = keep * (thd + dt * thdd);
  out.middleRows(JointAccelState(m), m) = thdd;
}

ChainStatus PoseModel::ComputeShape(std::span<const double> theta, const Eigen::Matrix3d* reference,
                                    const ChainShape* reference_shape, ChainShape* out) const {
  std::array<Eigen::Isometry3d, kMaxModules> poses;
  const auto m = static_cast<size_t>(m_);
  const std::span<Eigen::Isometry3d> p(poses.data(), m);
  ChainStatus status = kinematics_.ForwardKinematics(theta, p);
  if (status != ChainStatus::kOk) return status;
  Eigen::Matrix3d r;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < m; ++i) c += poses[i].translation();
  c /= static_cast<double>(m);
  const Eigen::Isometry3d& head = poses[static_cast<size_t>(options_.chassis.head_index)];
  switch (options_.body_frame) {
    case BodyFrameKind::kHeadFixed:
      r = head.linear();
      c = head.translation();
      out->straight = false;
      break;
    case BodyFrameKind::kHeadOrientationCom:
      r = head.linear();
      out->straight = false;
      break;
    case BodyFrameKind::kVirtualChassis:
    case BodyFrameKind::kShapeMatching: {
      BodyFrameEstimate vc;
      status = chassis_.ComputeRelativeTo(p, reference, &vc);
      if (status != ChainStatus::kOk) return status;
      r = vc.body_in_base.linear();
      out->straight = (vc.flags & kStraight) != 0;
      // Shape matching (A.5, reading A13): the rotation that carries the reference shape (in its
      // frame, centred) onto this one (in the base frame, centred). A straight chain, now or in
      // the reference, has no rotation about its line; it keeps the SVD chassis's frame, whose
      // A.4 fallback handles that (a simplification of ShapeMatchingChassis's minimal rotation,
      // which needs state that h, a pure function, does not have).
      if (options_.body_frame == BodyFrameKind::kShapeMatching && reference_shape != nullptr && !out->straight &&
          !reference_shape->straight) {
        std::array<Eigen::Vector3d, kMaxModules> current;
        for (size_t i = 0; i < m; ++i) current[i] = poses[i].translation();
        status = WahbaRotation(std::span<const Eigen::Vector3d>(reference_shape->position_m.data(), m),
                               std::span<const Eigen::Vector3d>(current.data(), m), &r);
        if (status != ChainStatus::kOk) return status;
      }
      break;
    }
  }
  const Eigen::Matrix3d rt = r.transpose();
  out->chassis_in_base = r;
  for (size_t i = 0; i < m; ++i) {
    out->rotation[i].noalias() = rt * poses[i].linear();
    out->position_m[i].noalias() = rt * (poses[i].translation() - c);
  }
  return ChainStatus::kOk;
}

ChainStatus PoseModel::ComputeShapes(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Matrix3d* reference,
                                     double delta, uint8_t which, PoseShapes* shapes,
                                     const ChainShape* reference_shape) const {
  SNAKE_DEMAND(shapes != nullptr && x.size() == state_size());
  const int m = m_;
  std::array<double, kMaxModules> theta{};
  const std::span<const double> th(theta.data(), static_cast<size_t>(m));
  if ((which & kShapeCentre) != 0) {
    for (int j = 0; j < m; ++j) theta[static_cast<size_t>(j)] = x(kJointState + j);
    const ChainStatus s = ComputeShape(th, reference, reference_shape, &shapes->shape[0]);
    if (s != ChainStatus::kOk) return s;
  }
  const ChainShape& centre = shapes->shape[0];
  for (int k = 1; k <= 2; ++k) {
    if ((which & (k == 1 ? kShapeMinus : kShapePlus)) == 0) continue;
    const ChainStatus s = NearbyShape(x, centre, k == 1 ? -1.0 : 1.0, delta, &shapes->shape[static_cast<size_t>(k)]);
    if (s != ChainStatus::kOk) return s;
  }
  return ChainStatus::kOk;
}

ChainStatus PoseModel::NearbyShape(const Eigen::Ref<const Eigen::VectorXd>& x, const ChainShape& centre,
                                   double sign, double delta, ChainShape* out) const {
  const int m = m_;
  std::array<double, kMaxModules> theta{};
  for (int j = 0; j < m; ++j) {
    theta[static_cast<size_t>(j)] = x(kJointState + j) + sign * delta * x(JointRateState(m) + j) +
                                    0.5 * delta * delta * x(JointAccelState(m) + j);
  }
  // The nearby shapes continue from the centre shape (spec 4.5), in every body frame.
  return ComputeShape(std::span<const double>(theta.data(), static_cast<size_t>(m)), &centre.chassis_in_base,
                      &centre, out);
}

void PoseModel::AssembleMeasurement(const Eigen::Ref<const Eigen::VectorXd>& x, const PoseShapes& shapes,
                                    double delta, Eigen::Ref<Eigen::VectorXd> z) const {
  Assemble(x, shapes.shape[0], shapes.shape[1], shapes.shape[2], delta, z);
}

void PoseModel::Assemble(const Eigen::Ref<const Eigen::VectorXd>& x, const ChainShape& s0, const ChainShape& sm,
                         const ChainShape& sp, double delta, Eigen::Ref<Eigen::VectorXd> z) const {
  const int m = m_;
  SNAKE_DEMAND(z.size() == measurement_size());
  const Eigen::Matrix3d vt = QuaternionToRotation(x.segment<4>(kQuaternionState)).transpose();
  // V^T (g + a): gravity (4.16) and world acceleration (4.17) in B.
  const Eigen::Vector3d specific_b = vt * (options_.gravity_m_s2 + x.segment<3>(kAccelState));
  const Eigen::Vector3d w = x.segment<3>(kRateState), wd = x.segment<3>(kAngularAccelState);
  const double inv_d2 = 1.0 / (delta * delta), inv_d = 1.0 / delta;
  for (int i = 0; i < m; ++i) {
    const auto u = static_cast<size_t>(i);
    z(EncoderRow(m, i)) = x(kJointState + i);  // 4.14
    const Eigen::Matrix3d& wi = s0.rotation[u];
    // p_ddot^i in B by the second difference of the three shapes (A5).
    Eigen::Vector3d acc_b = (sp.position_m[u] - 2 * s0.position_m[u] + sm.position_m[u]) * inv_d2 + specific_b;
    if (options_.rigid_rotation_terms) {
      const Eigen::Vector3d p = s0.position_m[u];
      const Eigen::Vector3d pd = (sp.position_m[u] - sm.position_m[u]) * (0.5 * inv_d);
      acc_b += wd.cross(p) + w.cross(w.cross(p)) + 2 * w.cross(pd);
    }
    z.segment<3>(AccelRow(m, i)).noalias() = wi.transpose() * acc_b;  // 4.15-4.17
    Eigen::Vector3d w_int;
    if (options_.gyro_difference == GyroDifference::kBackward) {
      // Reading A4: the module-frame increment vee(W^-T W^0 - I) / delta.
      w_int = VeeAntisymmetric(sm.rotation[u].transpose() * wi) * inv_d;
    } else {
      w_int = wi.transpose() * VeeAntisymmetric(sp.rotation[u] * sm.rotation[u].transpose()) * (0.5 * inv_d);
    }
    z.segment<3>(GyroRow(m, i)).noalias() = w_int + wi.transpose() * w;  // 4.19
  }
}

ChainStatus PoseModel::Measure(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Matrix3d* reference,
                               double delta, PoseShapes* shapes, Eigen::Ref<Eigen::VectorXd> z,
                               const ChainShape* reference_shape) const {
  const ChainStatus s = ComputeShapes(x, reference, delta, kShapeAll, shapes, reference_shape);
  if (s != ChainStatus::kOk) return s;
  AssembleMeasurement(x, *shapes, delta, z);
  return ChainStatus::kOk;
}

ChainStatus PoseModel::MeasurementJacobian(const Eigen::Ref<const Eigen::VectorXd>& x,
                                           const Eigen::Matrix3d* reference, double delta, double step,
                                           std::span<PoseShapes, 3> scratch, Eigen::Ref<Eigen::MatrixXd> z_scratch,
                                           Eigen::Ref<Eigen::MatrixXd> h, const ChainShape* reference_shape) const {
  const int m = m_, n = state_size();
  SNAKE_DEMAND(h.rows() == measurement_size() && h.cols() == n);
  SNAKE_DEMAND(z_scratch.rows() == measurement_size() && z_scratch.cols() >= 2);
  PoseShapes& base = scratch[0];
  ChainStatus s = ComputeShapes(x, reference, delta, kShapeAll, &base, reference_shape);
  if (s != ChainStatus::kOk) return s;
  // The perturbed state lives in column 0 of the caller's x copy: perturb in place on a copy.
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxPoseStates, 1> xp = x;
  for (int c = 0; c < n; ++c) {
    // Which shapes a column changes: none for the rigid states, the nearby ones for theta_dot
    // and theta_ddot, all three for theta.
    const bool nearby = c >= kJointState;
    const bool centre = c >= kJointState && c < JointRateState(m);
    for (int side = 0; side < 2; ++side) {
      xp(c) = x(c) + (side == 0 ? step : -step);
      PoseShapes& ps = scratch[static_cast<size_t>(1 + side)];
      const ChainShape* s0 = &base.shape[0];
      const ChainShape* sm = &base.shape[1];
      const ChainShape* sp = &base.shape[2];
      if (centre) {
        s = ComputeShapes(xp, reference, delta, kShapeAll, &ps, reference_shape);
        if (s != ChainStatus::kOk) return s;
        s0 = &ps.shape[0];
      } else if (nearby) {
        s = NearbyShape(xp, base.shape[0], -1.0, delta, &ps.shape[1]);
        if (s == ChainStatus::kOk) s = NearbyShape(xp, base.shape[0], 1.0, delta, &ps.shape[2]);
        if (s != ChainStatus::kOk) return s;
      }
      if (nearby) {
        sm = &ps.shape[1];
        sp = &ps.shape[2];
      }
      Assemble(xp, *s0, *sm, *sp, delta, z_scratch.col(side));
    }
    xp(c) = x(c);
    h.col(c) = (z_scratch.col(0) - z_scratch.col(1)) * (0.5 / step);
  }
  return ChainStatus::kOk;
}

}  // namespace snake::estimators
