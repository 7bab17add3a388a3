#include "snake/estimators/pose_model.h"

#include <array>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>
#include <unsupported/Eigen/MatrixFunctions>

#include "snake/testing/limit_malloc.h"

// Spec 7.3 (PM-1 ... PM-5) and 7.4 (MM-1 ... MM-6) on the SEA Snake chain of kinematics.h.
namespace snake::estimators {
namespace {

constexpr double kPi = 3.14159265358979323846;

PoseModelOptions Options(int m) {
  PoseModelOptions o;
  o.kinematics.module_count = m;
  o.chassis.module_count = m;
  return o;
}

Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d h;
  h << 0, -w(2), w(1), w(2), 0, -w(0), -w(1), w(0), 0;
  return h;
}

// A static state with the VC-2 planar lateral wave (A = 0.7, nu = pi/4) on the odd joints, the
// lateral ones of a level SEA Snake chain (kinematics.h).
Eigen::VectorXd PlanarWaveState(int m) {
  Eigen::VectorXd x = Eigen::VectorXd::Zero(PoseStateSize(m));
  x(kQuaternionState) = 1;
  for (int j = 0; j < m; ++j) x(kJointState + j) = j % 2 == 1 ? 0.7 * std::sin(kPi / 4 * j) : 0.0;
  return x;
}

Eigen::VectorXd RandomState(int m, std::mt19937* rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::VectorXd x(PoseStateSize(m));
  for (int i = 0; i < x.size(); ++i) x(i) = 0.5 * n(*rng);
  x.segment<4>(kQuaternionState).normalize();
  return x;
}

// ---- 7.3 Process model ----

// A5's delta: the filter step unless shape_step_s sets its own.
TEST(PoseModelTest, ShapeStepIsTheFilterStepUnlessSet) {
  PoseModelOptions o;
  o.kinematics.module_count = 4;
  o.chassis.module_count = 4;
  EXPECT_EQ(PoseModel(o).ShapeStep(0.05), 0.05);
  o.shape_step_s = 0.01;
  EXPECT_EQ(PoseModel(o).ShapeStep(0.05), 0.01);
}

// ZYX Euler angles invert R = Rz(yaw) Ry(pitch) Rx(roll), including near the pitch poles and at
// yaw = pi (atan2's branch), and clamp a pitch entry rounded past 1.
TEST(PoseModelTest, RollPitchYawInvertsZyx) {
  for (const Eigen::Vector3d& rpy : {Eigen::Vector3d(0.3, -0.2, 1.1), Eigen::Vector3d(-2.9, 1.4, -0.4),
                                     Eigen::Vector3d(0.1, -1.5, 3.14159), Eigen::Vector3d(0, 0, 0)}) {
    const Eigen::Matrix3d r = (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    EXPECT_LT((RollPitchYaw(r) - rpy).norm(), 1e-9) << rpy.transpose();
  }
  Eigen::Matrix3d pole = Eigen::AngleAxisd(-kPi / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  pole(2, 0) = 1 + 1e-15;
  EXPECT_NEAR(RollPitchYaw(pole).y(), -kPi / 2, 1e-12);  // asin(-1), not NaN
}

TEST(PoseModelTest, Pm1QuaternionClosedFormEqualsMatrixExponential) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::Vector3d w(n(rng), n(rng), n(rng));
    const Eigen::Matrix4d psi = PoseModel::Psi(w);
    EXPECT_LT((psi * psi + w.squaredNorm() * Eigen::Matrix4d::Identity()).norm(), 1e-14);
    const Eigen::Matrix4d expm = (-0.5 * 0.05 * psi).exp();
    EXPECT_LT((PoseModel::QuaternionStep(w, 0.05) - expm).cwiseAbs().maxCoeff(), 1e-14) << trial;
  }
  // |w| -> 0: the series branch.
  const Eigen::Vector3d tiny(1e-9, -2e-9, 3e-9);
  EXPECT_LT((PoseModel::QuaternionStep(tiny, 0.05) - (-0.025 * PoseModel::Psi(tiny)).exp()).norm(), 1e-16);
}

TEST(PoseModelTest, Pm2ConstantYawRate) {
  const PoseModel dut(Options(8));
  Eigen::VectorXd x = Eigen::VectorXd::Zero(dut.state_size()), next = x;
  x(kQuaternionState) = 1;
  x(kRateState + 2) = 1;  // w = (0, 0, 1) rad/s
  const Eigen::Matrix3d step = (Hat(Eigen::Vector3d(0, 0, 1)) * 0.05).exp();
  for (int k = 0; k < 20; ++k) {
    const Eigen::Matrix3d before = QuaternionToRotation(x.segment<4>(kQuaternionState));
    dut.Process(x, 0.05, {}, next);
    x = next;
    EXPECT_LT((QuaternionToRotation(x.segment<4>(kQuaternionState)) - before * step).cwiseAbs().maxCoeff(), 1e-15);
  }
  EXPECT_NEAR(x(kQuaternionState + 0), 0.877583, 1e-6);
  EXPECT_NEAR(x(kQuaternionState + 1), 0, 1e-15);
  EXPECT_NEAR(x(kQuaternionState + 2), 0, 1e-15);
  EXPECT_NEAR(x(kQuaternionState + 3), 0.479426, 1e-6);
  EXPECT_NEAR(x(kQuaternionState + 0), std::cos(0.5), 1e-14);
  const Eigen::Matrix3d r = QuaternionToRotation(x.segment<4>(kQuaternionState));
  EXPECT_NEAR(std::atan2(r(1, 0), r(0, 0)) * 180 / kPi, 57.2958, 1e-4);
}

TEST(PoseModelTest, Pm3AccelerationDamping) {
  const PoseModel dut(Options(8));  // tau = 20 by default
  Eigen::VectorXd x = PlanarWaveState(8), next = x;
  x(kAccelState) = 1;
  dut.Process(x, 0.05, {}, next);
  EXPECT_NEAR(next(kAccelState), 0.367879, 1e-6);
  for (int k = 1; k < 10; ++k) {
    x = next;
    dut.Process(x, 0.05, {}, next);
  }
  EXPECT_NEAR(next(kAccelState), std::exp(-10.0), 1e-15);
}

TEST(PoseModelTest, Pm4JointChainAndCommandBlending) {
  const int m = 4;
  PoseModelOptions o = Options(m);
  Eigen::VectorXd x = PlanarWaveState(m), next = x;
  for (int j = 0; j < m; ++j) {
    x(kJointState + j) = 0;
    x(JointRateState(m) + j) = 1;
    x(JointAccelState(m) + j) = 2;
  }
  o.command_blend = 0;
  PoseModel(o).Process(x, 0.05, {}, next);
  EXPECT_NEAR(next(kJointState), 0.0525, 1e-15);
  EXPECT_NEAR(next(JointRateState(m)), 1.1, 1e-15);
  EXPECT_NEAR(next(JointAccelState(m)), 2, 1e-15);
  o.command_blend = 0.25;
  const PoseModel blend(o);
  const std::vector<double> zero(m, 0.0), two(m, 2.0);
  blend.Process(x, 0.05, zero, next);
  EXPECT_NEAR(next(JointRateState(m)), 0.825, 1e-15);
  EXPECT_NEAR(next(kJointState), 0.0525, 1e-15);
  blend.Process(x, 0.05, two, next);
  EXPECT_NEAR(next(JointRateState(m)), 1.325, 1e-15);
  // Without commands (4.12) is skipped even with lambda = 0.25.
  blend.Process(x, 0.05, {}, next);
  EXPECT_NEAR(next(JointRateState(m)), 1.1, 1e-15);
}

TEST(PoseModelTest, Pm5ProcessJacobianMatchesCentralDifferences) {
  const int m = 6;
  std::mt19937 rng(5);
  for (QuaternionRate rate : {QuaternionRate::kPrevious, QuaternionRate::kMidpoint}) {
    for (bool cmd : {false, true}) {
      PoseModelOptions o = Options(m);
      o.quaternion_rate = rate;
      const PoseModel dut(o);
      const int n = dut.state_size();
      Eigen::VectorXd x = RandomState(m, &rng);
      x.segment<3>(kRateState) << 0.8, -1.2, 0.4;
      const std::vector<double> c(m, 0.3);
      const std::span<const double> cs = cmd ? std::span<const double>(c) : std::span<const double>();
      Eigen::MatrixXd f(n, n), fd(n, n);
      dut.ProcessJacobian(x, 0.05, cmd, f);
      Eigen::VectorXd xp = x, xm = x, yp(n), ym(n);
      const double eps = 1e-5;
      for (int k = 0; k < n; ++k) {
        xp(k) += eps;
        xm(k) -= eps;
        dut.Process(xp, 0.05, cs, yp);
        dut.Process(xm, 0.05, cs, ym);
        fd.col(k) = (yp - ym) / (2 * eps);
        xp(k) = x(k);
        xm(k) = x(k);
      }
      EXPECT_LT((f - fd).cwiseAbs().maxCoeff(), 1e-6);
      // The structured product equals F times a matrix.
      const Eigen::MatrixXd in = Eigen::MatrixXd::Random(n, 7);
      Eigen::MatrixXd out(n, 7);
      dut.ApplyProcessJacobian(x, 0.05, cmd, in, out);
      EXPECT_LT((out - f * in).cwiseAbs().maxCoeff(), 1e-13);
    }
  }
  // Near-zero rate: the series branches.
  const PoseModel dut(Options(3));
  Eigen::VectorXd x = PlanarWaveState(3);
  x.segment<3>(kRateState) << 1e-9, 0, 0;
  Eigen::MatrixXd f(dut.state_size(), dut.state_size());
  dut.ProcessJacobian(x, 0.05, false, f);
  Eigen::VectorXd xp = x, xm = x, yp(x.size()), ym(x.size());
  xp(kRateState + 1) += 1e-5;
  xm(kRateState + 1) -= 1e-5;
  dut.Process(xp, 0.05, {}, yp);
  dut.Process(xm, 0.05, {}, ym);
  EXPECT_LT(((yp - ym) / 2e-5 - f.col(kRateState + 1)).cwiseAbs().maxCoeff(), 1e-9);
}

// ---- 7.4 Measurement model ----

class MeasurementTest : public ::testing::Test {
 protected:
  static constexpr int kM = 16;
  MeasurementTest() : dut_(Options(kM)), z_(PoseMeasurementSize(kM)) {}
  void Measure(const Eigen::VectorXd& x, double delta = 0.05) {
    ASSERT_EQ(dut_.Measure(x, nullptr, delta, &shapes_, z_), ChainStatus::kOk);
  }
  Eigen::Vector3d Accel(int i) const { return z_.segment<3>(AccelRow(kM, i)); }
  Eigen::Vector3d Gyro(int i) const { return z_.segment<3>(GyroRow(kM, i)); }
  const Eigen::Matrix3d& W(int i) const { return shapes_.shape[0].rotation[static_cast<size_t>(i)]; }

  PoseModel dut_;
  PoseShapes shapes_;
  Eigen::VectorXd z_;
};

TEST_F(MeasurementTest, Mm1Static) {
  const Eigen::VectorXd x = PlanarWaveState(kM);
  Measure(x);
  const Eigen::Vector3d g(0, 0, 9.81);
  for (int i = 0; i < kM; ++i) {
    EXPECT_LT((Accel(i) - W(i).transpose() * g).norm(), 1e-12) << i;
    EXPECT_NEAR(Accel(i).norm(), 9.81, 1e-12);
    EXPECT_LT(Gyro(i).norm(), 1e-12);
    EXPECT_EQ(z_(EncoderRow(kM, i)), x(kJointState + i));
  }
}

TEST_F(MeasurementTest, Mm2PureBodyRotation) {
  Eigen::VectorXd x = PlanarWaveState(kM);
  Measure(x);
  const Eigen::VectorXd static_z = z_;
  const Eigen::Vector3d w(0.1, -0.2, 0.3);
  x.segment<3>(kRateState) = w;
  Measure(x);
  for (int i = 0; i < kM; ++i) {
    EXPECT_LT((Gyro(i) - W(i).transpose() * w).norm(), 1e-12) << i;
    EXPECT_LT((Accel(i) - static_z.segment<3>(AccelRow(kM, i))).norm(), 1e-12);
  }
}

TEST_F(MeasurementTest, Mm3WorldAcceleration) {
  Eigen::VectorXd x = PlanarWaveState(kM);
  x(kAccelState) = 1;
  Measure(x);
  for (int i = 0; i < kM; ++i) {
    EXPECT_LT((Accel(i) - W(i).transpose() * Eigen::Vector3d(1, 0, 9.81)).norm(), 1e-12) << i;
  }
}

TEST_F(MeasurementTest, Mm4GyrosEitherSideOfAJointDifferByItsRate) {
  for (int j : {2, 7, 12}) {
    Eigen::VectorXd x = PlanarWaveState(kM);
    x(JointRateState(kM) + j) = 0.5;
    Measure(x, 1e-4);
    // Joint j turns module j+1 about module j's y axis (kinematics.h).
    const Eigen::Vector3d diff = W(j + 1) * Gyro(j + 1) - W(j) * Gyro(j);
    const Eigen::Vector3d expected = 0.5 * W(j).col(1);
    EXPECT_LT((diff - expected).norm(), 1e-3) << j;
  }
}

TEST_F(MeasurementTest, Mm5GravityTellsTheJointAngle) {
  // A pitched and rolled chassis, so no joint axis is parallel to gravity; change theta_j only.
  for (int j : {3, 8}) {
    for (double angle : {-0.6, -0.1, 0.2, 0.9}) {
      Eigen::VectorXd x = PlanarWaveState(kM);
      const Eigen::Quaterniond q(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()) *
                                 Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()));
      x.segment<4>(kQuaternionState) << q.w(), q.x(), q.y(), q.z();
      x(kJointState + j) = angle;
      Measure(x);
      // Module j+1's frame is module j's turned by Ry(theta_j), then twisted by -90 deg about z.
      const Eigen::Matrix3d twist = Eigen::AngleAxisd(-kPi / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      const Eigen::Vector3d a_j = Accel(j), a_next = twist * Accel(j + 1);
      // Recover theta_j from the two gravity vectors: the signed angle about y between their
      // projections on the x-z plane (R_y(theta) maps a_next onto a_j).
      const double recovered = std::atan2(a_next(2), a_next(0)) - std::atan2(a_j(2), a_j(0));
      EXPECT_NEAR(std::remainder(recovered, 2 * kPi), angle, 1e-9) << j << " " << angle;
    }
  }
}

TEST_F(MeasurementTest, Mm6ContinuityAndSymmetricJacobian) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  Eigen::VectorXd x = PlanarWaveState(kM);
  for (int j = 0; j < kM; ++j) {
    x(JointRateState(kM) + j) = 0.3 * n(rng);
    x(JointAccelState(kM) + j) = n(rng);
  }
  x.segment<3>(kRateState) << 0.2, 0.1, -0.3;
  Measure(x);
  const Eigen::VectorXd z0 = z_;
  const Eigen::Matrix3d ref = shapes_.shape[0].chassis_in_base;
  const int nz = PoseMeasurementSize(kM), ns = PoseStateSize(kM);
  Eigen::VectorXd zp(nz), zm(nz);
  PoseShapes s;
  double worst_asym = 0, worst_jump = 0;
  const double eps = 1e-6;
  Eigen::MatrixXd fd(nz, ns);
  for (int k = 0; k < ns; ++k) {
    Eigen::VectorXd xp = x, xm = x;
    xp(k) += eps;
    xm(k) -= eps;
    ASSERT_EQ(dut_.Measure(xp, &ref, 0.05, &s, zp), ChainStatus::kOk);
    ASSERT_EQ(dut_.Measure(xm, &ref, 0.05, &s, zm), ChainStatus::kOk);
    worst_jump = std::max(worst_jump, std::max((zp - z0).cwiseAbs().maxCoeff(), (zm - z0).cwiseAbs().maxCoeff()));
    fd.col(k) = (zp - zm) / (2 * eps);
    // Forward against backward differences: they differ by eps h'' (h'' ~ 40 in the
    // accelerometer rows, which divide by delta^2), so this check uses eps = 1e-7.
    const double e7 = 1e-7;
    xp(k) = x(k) + e7;
    xm(k) = x(k) - e7;
    ASSERT_EQ(dut_.Measure(xp, &ref, 0.05, &s, zp), ChainStatus::kOk);
    ASSERT_EQ(dut_.Measure(xm, &ref, 0.05, &s, zm), ChainStatus::kOk);
    const Eigen::VectorXd forward = (zp - z0) / e7, backward = (z0 - zm) / e7;
    worst_asym = std::max(worst_asym, (forward - backward).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst_jump, 1e-3);  // continuous: a 1e-6 step moves h by O(1e-6 / delta^2)
  EXPECT_LT(worst_asym, 1e-5);
  // The structured H (shapes reused per column) equals plain central differences of h.
  std::array<PoseShapes, 3> scratch;
  Eigen::MatrixXd zs(nz, 2), h(nz, ns);
  ASSERT_EQ(dut_.MeasurementJacobian(x, &ref, 0.05, eps, scratch, zs, h), ChainStatus::kOk);
  EXPECT_LT((h - fd).cwiseAbs().maxCoeff(), 1e-9);
  // Encoder block = identity on theta; w_dot does not enter h (A6 off).
  EXPECT_LT((h.block(0, kJointState, kM, kM) - Eigen::MatrixXd::Identity(kM, kM)).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_LT(h.middleCols<3>(kAngularAccelState).cwiseAbs().maxCoeff(), 1e-12);
}

TEST_F(MeasurementTest, RigidRotationTermsAndCentralGyroOptions) {
  PoseModelOptions o = Options(kM);
  o.rigid_rotation_terms = true;
  o.gyro_difference = GyroDifference::kCentral;
  const PoseModel alt(o);
  Eigen::VectorXd x = PlanarWaveState(kM);
  const Eigen::Vector3d w(0, 0, 1.5);
  x.segment<3>(kRateState) = w;
  Eigen::VectorXd z(PoseMeasurementSize(kM));
  PoseShapes s;
  ASSERT_EQ(alt.Measure(x, nullptr, 0.05, &s, z), ChainStatus::kOk);
  for (int i = 0; i < kM; ++i) {
    const Eigen::Matrix3d& wi = s.shape[0].rotation[static_cast<size_t>(i)];
    const Eigen::Vector3d p = s.shape[0].position_m[static_cast<size_t>(i)];
    const Eigen::Vector3d expected = wi.transpose() * (Eigen::Vector3d(0, 0, 9.81) + w.cross(w.cross(p)));
    EXPECT_LT((z.segment<3>(AccelRow(kM, i)) - expected).norm(), 1e-12);  // centripetal added
    EXPECT_LT((z.segment<3>(GyroRow(kM, i)) - wi.transpose() * w).norm(), 1e-12);
  }
}

TEST(PoseModelTest, DoesNotAllocate) {
  const int m = 16;
  const PoseModel dut(Options(m));
  std::mt19937 rng(2);
  const Eigen::VectorXd x = RandomState(m, &rng);
  Eigen::VectorXd out(dut.state_size()), z(dut.measurement_size());
  Eigen::MatrixXd f(dut.state_size(), dut.state_size()), h(dut.measurement_size(), dut.state_size()),
      zs(dut.measurement_size(), 2), in = Eigen::MatrixXd::Random(dut.state_size(), 5), o(dut.state_size(), 5);
  std::array<PoseShapes, 3> scratch;
  const std::vector<double> cmd(m, 0.1);
  snake::testing::LimitMalloc guard;
  dut.Process(x, 0.05, cmd, out);
  dut.ProcessJacobian(x, 0.05, true, f);
  dut.ApplyProcessJacobian(x, 0.05, true, in, o);
  EXPECT_EQ(dut.Measure(x, nullptr, 0.05, &scratch[0], z), ChainStatus::kOk);
  const Eigen::Matrix3d ref = scratch[0].shape[0].chassis_in_base;
  EXPECT_EQ(dut.MeasurementJacobian(x, &ref, 0.05, 1e-6, scratch, zs, h), ChainStatus::kOk);
  EXPECT_EQ(guard.allocations(), 0);
}

// ---- The body frames of Table 4.6 inside h (spec 3.8) ----

PoseModelOptions FrameOptions(int m, BodyFrameKind kind) {
  PoseModelOptions o = Options(m);
  o.body_frame = kind;
  return o;
}

TEST(PoseModelBodyFrameTest, HeadFixedFrameIsTheHeadModule) {
  const int m = 16;
  const PoseModel dut(FrameOptions(m, BodyFrameKind::kHeadFixed));
  std::mt19937 rng(41);
  const Eigen::VectorXd x = RandomState(m, &rng);
  PoseShapes shapes;
  Eigen::VectorXd z(dut.measurement_size());
  ASSERT_EQ(dut.Measure(x, nullptr, 0.05, &shapes, z), ChainStatus::kOk);
  for (const ChainShape& s : shapes.shape) {
    EXPECT_LT((s.rotation[0] - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_LT(s.position_m[0].norm(), 1e-12);
  }
  // The head neither moves nor turns in its own frame: its gyro sees the body rate alone and its
  // accelerometer only V^T (g + a).
  const Eigen::Matrix3d v = QuaternionToRotation(x.segment<4>(kQuaternionState));
  EXPECT_LT((z.segment<3>(GyroRow(m, 0)) - x.segment<3>(kRateState)).norm(), 1e-9);
  const Eigen::Vector3d specific = v.transpose() * (Eigen::Vector3d(0, 0, 9.81) + x.segment<3>(kAccelState));
  EXPECT_LT((z.segment<3>(AccelRow(m, 0)) - specific).norm(), 1e-6);
}

TEST(PoseModelBodyFrameTest, HeadOrientationComFrameIsCentredWithTheHeadsAxes) {
  const int m = 16;
  const PoseModel com(FrameOptions(m, BodyFrameKind::kHeadOrientationCom));
  const PoseModel head(FrameOptions(m, BodyFrameKind::kHeadFixed));
  std::mt19937 rng(42);
  const Eigen::VectorXd x = RandomState(m, &rng);
  PoseShapes a, b;
  ASSERT_EQ(com.ComputeShapes(x, nullptr, 0.05, kShapeAll, &a), ChainStatus::kOk);
  ASSERT_EQ(head.ComputeShapes(x, nullptr, 0.05, kShapeAll, &b), ChainStatus::kOk);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero(), head_sum = Eigen::Vector3d::Zero();
  for (int i = 0; i < m; ++i) {
    const auto u = static_cast<size_t>(i);
    sum += a.shape[0].position_m[u];
    head_sum += b.shape[0].position_m[u];
    EXPECT_LT((a.shape[0].rotation[u] - b.shape[0].rotation[u]).norm(), 1e-12);
  }
  EXPECT_LT(sum.norm(), 1e-12);
  for (int i = 0; i < m; ++i) {
    const auto u = static_cast<size_t>(i);
    EXPECT_LT((a.shape[0].position_m[u] - (b.shape[0].position_m[u] - head_sum / m)).norm(), 1e-12);
  }
}

double ShapeResidual(const ChainShape& a, const ChainShape& b, int m) {
  double r = 0;
  for (int i = 0; i < m; ++i) {
    r += (a.position_m[static_cast<size_t>(i)] - b.position_m[static_cast<size_t>(i)]).squaredNorm();
  }
  return r;
}

TEST(PoseModelBodyFrameTest, ShapeMatchingFrameAlignsWithTheReferenceShape) {
  const int m = 16;
  const PoseModel sm(FrameOptions(m, BodyFrameKind::kShapeMatching));
  const PoseModel vc(Options(m));
  const Eigen::VectorXd x = PlanarWaveState(m);
  PoseShapes ref, a, b;
  // Without a reference shape it is the SVD chassis (its first frame, spec 3.6).
  ASSERT_EQ(sm.ComputeShapes(x, nullptr, 0.05, kShapeCentre, &ref), ChainStatus::kOk);
  ASSERT_EQ(vc.ComputeShapes(x, nullptr, 0.05, kShapeCentre, &b), ChainStatus::kOk);
  EXPECT_LT((ref.shape[0].chassis_in_base - b.shape[0].chassis_in_base).norm(), 1e-12);
  // The same shape maps onto itself.
  const Eigen::Matrix3d* rot = &ref.shape[0].chassis_in_base;
  ASSERT_EQ(sm.ComputeShapes(x, rot, 0.05, kShapeCentre, &a, &ref.shape[0]), ChainStatus::kOk);
  EXPECT_LT((a.shape[0].chassis_in_base - ref.shape[0].chassis_in_base).norm(), 1e-9);
  // A changed shape: the frame minimises the distance to the reference shape (A.7), so no
  // other rotation - the SVD chassis's or a small turn of its own - comes closer.
  std::mt19937 rng(43);
  std::normal_distribution<double> n(0, 0.1);
  Eigen::VectorXd y = x;
  for (int j = 0; j < m; ++j) y(kJointState + j) += n(rng);
  ASSERT_EQ(sm.ComputeShapes(y, rot, 0.05, kShapeCentre, &a, &ref.shape[0]), ChainStatus::kOk);
  ASSERT_EQ(vc.ComputeShapes(y, rot, 0.05, kShapeCentre, &b), ChainStatus::kOk);
  const double best = ShapeResidual(a.shape[0], ref.shape[0], m);
  EXPECT_LT(best, ShapeResidual(b.shape[0], ref.shape[0], m));
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Matrix3d turn = (Hat(Eigen::Vector3d(n(rng), n(rng), n(rng)) * 0.1)).exp();
    ChainShape c = a.shape[0];
    for (int i = 0; i < m; ++i) c.position_m[static_cast<size_t>(i)] = turn * c.position_m[static_cast<size_t>(i)];
    EXPECT_LE(best, ShapeResidual(c, ref.shape[0], m) + 1e-15) << trial;
  }
}

TEST(PoseModelBodyFrameTest, ShapeMatchingNearbyShapesContinueFromTheCentre) {
  const int m = 16;
  const PoseModel sm(FrameOptions(m, BodyFrameKind::kShapeMatching));
  const PoseModel vc(Options(m));
  Eigen::VectorXd x = PlanarWaveState(m);
  for (int j = 0; j < m; ++j) x(JointRateState(m) + j) = 0.5 * std::cos(0.7 * j);
  PoseShapes ref, s, v;
  ASSERT_EQ(sm.ComputeShapes(x, nullptr, 0.05, kShapeCentre, &ref), ChainStatus::kOk);
  const auto turn = [](const PoseShapes& p, int k) {
    return Eigen::AngleAxisd(p.shape[static_cast<size_t>(k)].chassis_in_base.transpose() * p.shape[0].chassis_in_base)
        .angle();
  };
  std::array<double, 2> sm_turn{}, vc_turn{};
  const std::array<double, 2> deltas{0.05, 0.005};
  for (size_t d = 0; d < 2; ++d) {
    ASSERT_EQ(sm.ComputeShapes(x, &ref.shape[0].chassis_in_base, deltas[d], kShapeAll, &s, &ref.shape[0]),
              ChainStatus::kOk);
    ASSERT_EQ(vc.ComputeShapes(x, &ref.shape[0].chassis_in_base, deltas[d], kShapeAll, &v), ChainStatus::kOk);
    sm_turn[d] = turn(s, 1);
    vc_turn[d] = turn(v, 1);
  }
  // Continuous: the frame of theta - theta_dot delta turns by O(delta) from the centre's (no
  // jump), and by less than the principal axes turn, which is what A.5 is for.
  EXPECT_GT(sm_turn[1], 0);
  EXPECT_NEAR(sm_turn[0] / sm_turn[1], 10, 1);
  EXPECT_LT(sm_turn[0], vc_turn[0]);
}

TEST(PoseModelBodyFrameTest, ShapeMatchingKeepsTheSvdFrameOfAStraightChain) {
  const int m = 8;
  const PoseModel sm(FrameOptions(m, BodyFrameKind::kShapeMatching));
  const PoseModel vc(Options(m));
  Eigen::VectorXd x = Eigen::VectorXd::Zero(PoseStateSize(m));
  x(kQuaternionState) = 1;
  PoseShapes ref, a, b;
  ASSERT_EQ(sm.ComputeShapes(x, nullptr, 0.05, kShapeCentre, &ref), ChainStatus::kOk);
  EXPECT_TRUE(ref.shape[0].straight);
  ASSERT_EQ(sm.ComputeShapes(x, &ref.shape[0].chassis_in_base, 0.05, kShapeCentre, &a, &ref.shape[0]),
            ChainStatus::kOk);
  ASSERT_EQ(vc.ComputeShapes(x, &ref.shape[0].chassis_in_base, 0.05, kShapeCentre, &b), ChainStatus::kOk);
  EXPECT_LT((a.shape[0].chassis_in_base - b.shape[0].chassis_in_base).norm(), 1e-12);
}

TEST(PoseModelBodyFrameTest, EveryFrameIsAllocationFree) {
  const int m = 16;
  for (BodyFrameKind kind : {BodyFrameKind::kHeadFixed, BodyFrameKind::kHeadOrientationCom,
                             BodyFrameKind::kVirtualChassis, BodyFrameKind::kShapeMatching}) {
    const PoseModel dut(FrameOptions(m, kind));
    std::mt19937 rng(44);
    const Eigen::VectorXd x = RandomState(m, &rng);
    Eigen::VectorXd z(dut.measurement_size());
    Eigen::MatrixXd h(dut.measurement_size(), dut.state_size()), zs(dut.measurement_size(), 2);
    std::array<PoseShapes, 3> scratch;
    ASSERT_EQ(dut.Measure(x, nullptr, 0.05, &scratch[0], z), ChainStatus::kOk);
    const ChainShape ref = scratch[0].shape[0];
    snake::testing::LimitMalloc guard;
    EXPECT_EQ(dut.Measure(x, &ref.chassis_in_base, 0.05, &scratch[0], z, &ref), ChainStatus::kOk);
    EXPECT_EQ(dut.MeasurementJacobian(x, &ref.chassis_in_base, 0.05, 1e-6, scratch, zs, h, &ref), ChainStatus::kOk);
    EXPECT_EQ(guard.allocations(), 0) << BodyFrameKindName(kind);
  }
}

TEST(PoseModelTest, RejectsBadOptions) {
  PoseModelOptions o = Options(8);
  o.chassis.module_count = 9;
  EXPECT_THROW(PoseModel{o}, std::invalid_argument);
  o = Options(8);
  o.command_blend = 1.5;
  EXPECT_THROW(PoseModel{o}, std::invalid_argument);
  o = Options(8);
  o.accel_damping_per_s = -1;
  EXPECT_THROW(PoseModel{o}, std::invalid_argument);
  o = Options(8);
  o.body_frame = static_cast<BodyFrameKind>(9);
  EXPECT_THROW(PoseModel{o}, std::invalid_argument);
}

}  // namespace
}  // namespace snake::estimators
