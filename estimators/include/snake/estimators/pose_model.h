#pragma once

#include <array>
#include <cstdint>
#include <span>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "snake/estimators/body_frames.h"
#include "snake/estimators/kinematics.h"
#include "snake/estimators/virtual_chassis.h"

// The process and measurement models of the pose-and-shape estimator (thesis Ch. 4.2.3-4.2.5;
// ../shared/spec/thesis_estimation.md 4.2-4.5, "the spec").
//
// State (eq. 4.3, spec 4.2's order), n = 13 + 3m:
//   x = [a(3) q(4) w(3) w_dot(3) theta(m) theta_dot(m) theta_ddot(m)]
//   a: world acceleration of the body frame (m/s^2, world frame N, z up);
//   q: Hamilton quaternion, scalar first, rotation body -> world (reading A2);
//   w, w_dot: body-frame angular rate (rad/s) and acceleration (rad/s^2);
//   theta, theta_dot, theta_ddot: joint angles (rad) and two derivatives.
// Measurement (eq. 4.13), 7m: z = [phi(m) alpha(3m) gamma(3m)], each IMU's 3 axes contiguous.
// The body frame B is recomputed inside h for every shape: the SVD virtual chassis by default,
// or one of the other frames of Table 4.6 (PoseModelOptions::body_frame).
namespace snake::estimators {

inline constexpr int kPoseRigidStates = 13;
inline constexpr int kAccelState = 0;         // a
inline constexpr int kQuaternionState = 3;    // q (w, x, y, z)
inline constexpr int kRateState = 7;          // w
inline constexpr int kAngularAccelState = 10; // w_dot
inline constexpr int kJointState = 13;        // theta
inline constexpr int kMaxPoseStates = kPoseRigidStates + 3 * kMaxModules;
inline constexpr int kMaxPoseMeasurements = 7 * kMaxModules;

constexpr int PoseStateSize(int m) { return kPoseRigidStates + 3 * m; }
constexpr int PoseMeasurementSize(int m) { return 7 * m; }
constexpr int JointRateState(int m) { return kJointState + m; }
constexpr int JointAccelState(int m) { return kJointState + 2 * m; }
constexpr int EncoderRow(int /*m*/, int i) { return i; }
constexpr int AccelRow(int m, int i) { return m + 3 * i; }
constexpr int GyroRow(int m, int i) { return 4 * m + 3 * i; }

/// Which angular rate the quaternion step (4.5) uses (spec 4.3: ambiguous).
enum class QuaternionRate : uint8_t {
  kPrevious,  // w_{k-1}, van der Merwe (the spec's reading; default)
  kMidpoint,  // w_{k-1} + w_dot_{k-1} dt / 2
};

/// The internal gyro term (4.18, reading A4).
enum class GyroDifference : uint8_t {
  kBackward,  // vee(W^-T W^0 - I) / delta: the thesis's two timesteps k-1, k (default)
  kCentral,   // W^0T vee(W^+ W^-T - I) / (2 delta): the spec's "allowed refinement"
};

struct PoseModelOptions {
  KinematicsOptions kinematics;       // module_count is the chain's m
  VirtualChassisOptions chassis;      // its module_count must equal kinematics.module_count
  /// The body frame of the model (Table 4.6, spec 3.8). The thesis's baseline frame is not stated
  /// (A14); the SVD virtual chassis is the default. kShapeMatching continues from the shape
  /// passed as `reference_shape` (the posterior's); without one it starts as the SVD chassis.
  BodyFrameKind body_frame = BodyFrameKind::kVirtualChassis;
  double accel_damping_per_s = 20;    // tau of (4.4) (spec 4.11: ~20 1/s)
  double command_blend = 0.25;        // lambda of (4.12) (spec 4.11: ~0.25); 0 = no blending
  QuaternionRate quaternion_rate = QuaternionRate::kPrevious;
  Eigen::Vector3d gravity_m_s2 = Eigen::Vector3d(0, 0, 9.81);  // reading A3: z up, +9.81
  /// delta of the Taylor-projected nearby shapes (reading A5); 0 = the filter step's dt.
  double shape_step_s = 0;
  GyroDifference gyro_difference = GyroDifference::kBackward;
  /// Reading A6: the rigid-rotation terms w_dot x p + w x (w x p) + 2 w x p_dot of B's own
  /// rotation are not in (4.17); off by default for fidelity to the thesis.
  bool rigid_rotation_terms = false;
};

/// One shape of the chain in its virtual chassis: W^i (module -> body rotation) and p^i (m).
struct ChainShape {
  std::array<Eigen::Matrix3d, kMaxModules> rotation{};
  std::array<Eigen::Vector3d, kMaxModules> position_m{};
  Eigen::Matrix3d chassis_in_base = Eigen::Matrix3d::Identity();  // B's rotation in the base frame
  bool straight = false;  // the chain was straight (VirtualChassis's class 2) when this was computed
};

/// The three shapes h needs: theta (index 0), theta^- (1) and theta^+ (2) (spec 4.5).
struct PoseShapes {
  std::array<ChainShape, 3> shape{};
};
enum PoseShapeBit : uint8_t { kShapeCentre = 1, kShapeMinus = 2, kShapePlus = 4, kShapeAll = 7 };

using PoseVector = Eigen::VectorXd;
using PoseMatrix = Eigen::MatrixXd;

/// f, F and h of spec 4.3-4.5. Configuration only; every method is const, allocation-free and
/// thread-safe (scratch space comes from the caller or the stack).
class PoseModel {
 public:
  /// @throws std::invalid_argument naming the bad option.
  explicit PoseModel(const PoseModelOptions& options = {});

  const PoseModelOptions& options() const { return options_; }
  int module_count() const { return m_; }
  int state_size() const { return PoseStateSize(m_); }
  int measurement_size() const { return PoseMeasurementSize(m_); }
  const ChainKinematics& kinematics() const { return kinematics_; }
  const VirtualChassis& chassis() const { return chassis_; }
  /// delta of the nearby shapes for a filter step of dt_s: shape_step_s, or dt_s when it is 0 (A5).
  double ShapeStep(double dt_s) const { return options_.shape_step_s > 0 ? options_.shape_step_s : dt_s; }

  /// exp(-Psi dt / 2) of (4.5)-(4.6) in closed form: cos(s) I - sin(s)/|w| Psi, s = |w| dt / 2.
  static Eigen::Matrix4d QuaternionStep(const Eigen::Vector3d& rate_rad_s, double dt_s);
  /// Psi of (4.6).
  static Eigen::Matrix4d Psi(const Eigen::Vector3d& rate_rad_s);

  /// out = f(x, dt) (4.4-4.12), without renormalising q (f preserves |q| exactly; the filters
  /// renormalise). `joint_rate_cmd_rad_s` empty: no commands, (4.12) skipped; else m entries.
  void Process(const Eigen::Ref<const Eigen::VectorXd>& x, double dt_s, std::span<const double> joint_rate_cmd_rad_s,
               Eigen::Ref<Eigen::VectorXd> out) const;
  /// F = df/dx (spec 4.3: analytic, including dq/dw), n x n.
  void ProcessJacobian(const Eigen::Ref<const Eigen::VectorXd>& x, double dt_s, bool has_commands,
                       Eigen::Ref<Eigen::MatrixXd> jacobian) const;
  /// out = F in, exploiting F's block structure (O(n) per column instead of O(n^2)).
  void ApplyProcessJacobian(const Eigen::Ref<const Eigen::VectorXd>& x, double dt_s, bool has_commands,
                            const Eigen::Ref<const Eigen::MatrixXd>& in, Eigen::Ref<Eigen::MatrixXd> out) const;

  /// The shapes selected by `which` (PoseShapeBit) of x: theta^s = theta + s theta_dot delta +
  /// theta_ddot delta^2 / 2. The centre shape's chassis signs follow `reference` (the VC of the
  /// previous posterior; null = the initial sign rules), the nearby shapes' follow the centre's
  /// (spec 4.5). A nearby shape needs the centre shape already in `shapes`. `reference_shape`:
  /// the shape the shape-matching chassis continues from (A.5; ignored by the other frames).
  ChainStatus ComputeShapes(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Matrix3d* reference,
                            double delta_s, uint8_t which, PoseShapes* shapes,
                            const ChainShape* reference_shape = nullptr) const;
  /// z = h(x) from its shapes (4.14-4.19).
  void AssembleMeasurement(const Eigen::Ref<const Eigen::VectorXd>& x, const PoseShapes& shapes, double delta_s,
                           Eigen::Ref<Eigen::VectorXd> z) const;
  /// z = h(x, reference): ComputeShapes + AssembleMeasurement.
  ChainStatus Measure(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Matrix3d* reference, double delta_s,
                      PoseShapes* shapes, Eigen::Ref<Eigen::VectorXd> z,
                      const ChainShape* reference_shape = nullptr) const;
  /// H = dh/dx by central differences with a fixed reference (spec 4.6), 7m x n. Columns of the
  /// rigid states reuse the shapes of x; theta_dot/theta_ddot columns recompute only the nearby
  /// shapes. `scratch`: 3 PoseShapes; `z_scratch`: 7m x 2.
  ChainStatus MeasurementJacobian(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Matrix3d* reference,
                                  double delta_s, double step, std::span<PoseShapes, 3> scratch,
                                  Eigen::Ref<Eigen::MatrixXd> z_scratch, Eigen::Ref<Eigen::MatrixXd> jacobian,
                                  const ChainShape* reference_shape = nullptr) const;

 private:
  ChainStatus ComputeShape(std::span<const double> theta_rad, const Eigen::Matrix3d* reference,
                           const ChainShape* reference_shape, ChainShape* out) const;
  ChainStatus NearbyShape(const Eigen::Ref<const Eigen::VectorXd>& x, const ChainShape& centre, double sign,
                          double delta_s, ChainShape* out) const;
  void Assemble(const Eigen::Ref<const Eigen::VectorXd>& x, const ChainShape& centre, const ChainShape& minus,
                const ChainShape& plus, double delta_s, Eigen::Ref<Eigen::VectorXd> z) const;

  PoseModelOptions options_;
  int m_;
  ChainKinematics kinematics_;
  VirtualChassis chassis_;
};

/// Rotation matrix (body -> world) of a scalar-first quaternion, normalised first.
Eigen::Matrix3d QuaternionToRotation(const Eigen::Vector4d& q);
/// ZYX (yaw-pitch-roll) Euler angles (roll, pitch, yaw) in rad of R = Rz(yaw) Ry(pitch) Rx(roll):
/// the spec's reading of the thesis's unstated convention (5.1, A17). Pitch in [-pi/2, pi/2].
Eigen::Vector3d RollPitchYaw(const Eigen::Matrix3d& r);
/// vee of the antisymmetric part: 0.5 [X32 - X23, X13 - X31, X21 - X12] (1-based).
Eigen::Vector3d VeeAntisymmetric(const Eigen::Matrix3d& x);

}  // namespace snake::estimators
