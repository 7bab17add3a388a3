#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Geometry>

// World models: where the chain's anchor (ChainConfig::body_frame: by default the modules' mean
// frame) is in the world, and what the environment does to the joints. Every module's world
// pose (and so its IMU reading) follows from the anchor's pose and the joint angles through
// forward kinematics. A physics-engine world can later implement the same interface by
// computing the module poses itself.
namespace snake::vcan_sim {

/// Joint state handed to the world.
struct JointState {
  std::span<const double> angle_rad;
  std::span<const double> rate_rad_s;
  /// Every module's (IMU) frame in the world at this tick, chain order; the chain always passes
  /// them (empty only where a caller has none). Worlds whose contact depends on where the body
  /// is, not only on its joint angles (a pipe junction), read them.
  std::span<const Eigen::Isometry3d> module_world_pose = {};
};

class World {
 public:
  virtual ~World() = default;
  virtual std::string name() const = 0;
  /// Pose of the chain's anchor (ChainConfig::body_frame) in the world (z up) at time t.
  virtual Eigen::Isometry3d BodyPose(double t_s) const = 0;
  /// Torques the environment applies to the joints (added to each joint's external torque).
  /// Default: none.
  virtual void JointTorques(double t_s, const JointState& joints, std::span<double> torque_Nm) const;
  /// A world that simulates the modules' bodies itself (a physics engine) returns true and
  /// writes every module's world pose for these joint angles at time t; the IMU truth is then
  /// differentiated from those poses. Kinematic worlds return false: the chain composes
  /// BodyPose() with forward kinematics and the anchor.
  virtual bool ModulePoses(double t_s, const JointState& joints, std::span<Eigen::Isometry3d> out) const {
    (void)t_s;
    (void)joints;
    (void)out;
    return false;
  }
};

/// The anchor held still, at a given tilt (roll about x, then pitch about y, then yaw about
/// z: R = Rz(yaw) Ry(pitch) Rx(roll)) and position.
class FixedWorld : public World {
 public:
  FixedWorld(double roll_rad = 0, double pitch_rad = 0, double yaw_rad = 0,
             Eigen::Vector3d position_m = Eigen::Vector3d::Zero());
  std::string name() const override { return "fixed"; }
  Eigen::Isometry3d BodyPose(double t_s) const override;

 private:
  Eigen::Isometry3d pose_;
};

/// One segment of a prescribed motion: constant Euler-angle rates and linear velocity.
struct MotionSegment {
  double duration_s = 1.0;
  double yaw_rate_rad_s = 0;
  double pitch_rate_rad_s = 0;
  double roll_rate_rad_s = 0;
  Eigen::Vector3d velocity_m_s = Eigen::Vector3d::Zero();  // world frame
};

struct PrescribedMotion {
  double initial_roll_rad = 0, initial_pitch_rad = 0, initial_yaw_rad = 0;
  Eigen::Vector3d initial_position_m = Eigen::Vector3d::Zero();
  std::vector<MotionSegment> segments;  // after the last one the motion holds still
  /// Rates change between segments over this time with a smoothstep, so angular and linear
  /// accelerations stay finite (an instant change would be an IMU impulse).
  double blend_s = 0.2;
  // Oscillations superimposed on roll and pitch (thesis_estimation.md 7.6: +-10 deg, 0.2 Hz).
  double roll_amplitude_rad = 0, roll_frequency_Hz = 0;
  double pitch_amplitude_rad = 0, pitch_frequency_Hz = 0;
};

/// A scripted world motion of the anchor (rolling at a gait's rate, yaw turns, the 7.6
/// protocol's oscillations).
class PrescribedWorld : public World {
 public:
  explicit PrescribedWorld(PrescribedMotion motion);
  std::string name() const override { return "prescribed"; }
  Eigen::Isometry3d BodyPose(double t_s) const override;

 private:
  /// Integral of the blended rates from 0 to t: (yaw, pitch, roll) angles and the position.
  void Integrate(double t_s, Eigen::Vector3d* angles, Eigen::Vector3d* position) const;

  PrescribedMotion m_;
  std::vector<double> start_s_;
};

/// A pole (the snake wraps its outside) or pipe (the snake is inside) that stops the joints
/// bending further than the shape it leaves room for: a stiff one-sided spring in joint space.
/// Each lateral/dorsal joint pair (i, i+1) is a curvature vector (theta_i, theta_i+1); when its
/// magnitude exceeds the contact amplitude A_env, the environment pushes it back radially with
/// stiffness k (half to each joint of the pair). The contact amplitude follows a schedule, so a
/// diameter change (Fig. 3.5: 10 cm to 5 cm, A_env 1.1 to 1.5 rad) is one step in it.
struct ContactPhase {
  double start_s = 0;
  double contact_amplitude_rad = 1.0;
};
struct EnvironmentConstraint {
  std::string kind = "pole";  // "pole" or "pipe" (the same joint-space model; named for reports)
  std::vector<ContactPhase> schedule{ContactPhase{}};
  double stiffness_Nm_rad = 50.0;
  double damping_Nms_rad = 0.5;
  /// For a helix of small pitch around a pole of radius r (the module radius added), a joint
  /// amplitude a gives curvature a / (2 L) (thesis_gaits_compliance.md 1.2), so the contact
  /// amplitude is 2 L / (r + r_module).
  static double PoleContactAmplitude(double pole_radius_m, double link_length_m,
                                     double module_radius_m);
};

/// Wraps a world and adds an environment constraint.
class ConstrainedWorld : public World {
 public:
  ConstrainedWorld(std::unique_ptr<World> inner, EnvironmentConstraint constraint);
  std::string name() const override { return inner_->name() + "+" + c_.kind; }
  Eigen::Isometry3d BodyPose(double t_s) const override { return inner_->BodyPose(t_s); }
  void JointTorques(double t_s, const JointState& joints, std::span<double> torque_Nm) const override;
  double ContactAmplitude(double t_s) const;

 protected:
  /// The wall's push on every joint pair (i, i+1) whose curvature magnitude exceeds
  /// limit_rad(i) (added to torque_Nm; the inner world's torques are not included).
  template <class Limit>
  void PushPairs(const JointState& joints, Limit limit_rad, std::span<double> torque_Nm) const;

  std::unique_ptr<World> inner_;
  EnvironmentConstraint c_;
};

/// The world direction of a bend between two module frames (+z of a module frame runs toward
/// the tail): the direction, about the tail side's forward axis, in which the head side is
/// turned. 0 when, travelling head-ward, the body turns to the world's left (z up); pi/2 down,
/// pi right, -pi/2 up. The pipe navigator's convention (gaits/pipe_navigation.h).
double BendWorldAngle_rad(const Eigen::Matrix3d& world_from_head_side, const Eigen::Matrix3d& world_from_tail_side);

/// A junction of a pipe (thesis 5.1, Fig. 5.5: a T or a 45/90 deg bend into a lateral) for
/// ConstrainedWorld's joint-space pipe. The body does not translate in a kinematic world, so
/// the junction moves along the body instead, tail-ward, as the robot would crawl past it:
/// its centre is at location_SL(t) = start_location_SL + travel_SL_per_s (t - start_s) (0 the
/// head joint, 1 the tail joint), and it covers window_SL. Inside it, the wall is open toward
/// the branch: a joint pair whose bend points within half_width_rad of branch_angle_rad (the
/// world direction of BendWorldAngle_rad, from the pair's module frames) may bend to
/// branch_amplitude_rad; any other bend there, and every bend elsewhere, meets the pipe's wall
/// at its contact amplitude. Before start_s there is no junction.
struct JunctionOptions {
  double start_s = 0;
  double start_location_SL = 0;
  double travel_SL_per_s = 0.15;
  double window_SL = 0.3;
  double branch_angle_rad = 3.14159265358979323846;  // right
  double half_width_rad = 0.7853981633974483;        // 45 deg
  double branch_amplitude_rad = 1.5;
};

class JunctionWorld : public ConstrainedWorld {
 public:
  /// @throws std::invalid_argument naming a bad option (non-finite values, start_s < 0, a
  /// window <= 0, a half width outside (0, pi], a branch amplitude below the pipe's).
  JunctionWorld(std::unique_ptr<World> inner, EnvironmentConstraint pipe, JunctionOptions junction);
  std::string name() const override { return ConstrainedWorld::name() + "+junction"; }
  /// @throws std::invalid_argument if joints.module_world_pose is not one pose per joint.
  void JointTorques(double t_s, const JointState& joints, std::span<double> torque_Nm) const override;
  /// The junction's centre along the body at t (SL); NaN before start_s.
  double Location_SL(double t_s) const;
  /// Whether joint pair (i, i+1) of m joints is open toward the branch at t with these poses.
  bool PairOpen(double t_s, int i, std::span<const Eigen::Isometry3d> module_world_pose) const;
  const JunctionOptions& junction() const { return j_; }

 private:
  JunctionOptions j_;
};

/// A hand holding the chain (thesis Fig. 3.6: the snake is held for 3 s; under position
/// compliance its gait stalls, then resumes). From start_s for duration_s every held joint is
/// pulled back to the angle it had when the hold began, by a stiff damped spring in joint space;
/// outside the window the hold adds nothing.
struct HoldOptions {
  double start_s = 0;
  double duration_s = 3;
  double stiffness_Nm_rad = 100;  // well above the SEA springs' (App. B: ~8 Nm/rad)
  double damping_Nms_rad = 1;
  std::vector<int> joints;        // 0-based; empty = every joint
};

/// Wraps a world and adds a hold. The held angles are captured on the first JointTorques call
/// inside the window: the world is stepped by the chain's one thread, so that state is mutable.
class HeldWorld : public World {
 public:
  /// @throws std::invalid_argument naming a bad option (negative time, stiffness or damping,
  /// a duration <= 0, a negative joint index); JointTorques throws it at the hold's start for a
  /// joint index beyond the chain.
  HeldWorld(std::unique_ptr<World> inner, HoldOptions hold);
  std::string name() const override { return inner_->name() + "+hold"; }
  Eigen::Isometry3d BodyPose(double t_s) const override { return inner_->BodyPose(t_s); }
  void JointTorques(double t_s, const JointState& joints, std::span<double> torque_Nm) const override;
  bool ModulePoses(double t_s, const JointState& joints, std::span<Eigen::Isometry3d> out) const override {
    return inner_->ModulePoses(t_s, joints, out);
  }
  bool Holding(double t_s) const { return t_s >= h_.start_s && t_s < h_.start_s + h_.duration_s; }

 private:
  std::unique_ptr<World> inner_;
  HoldOptions h_;
  mutable std::vector<double> held_rad_;  // empty until the hold begins
};

/// R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Matrix3d EulerZyx(double yaw, double pitch, double roll);

}  // namespace snake::vcan_sim
