#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

#include <Eigen/Core>

#include "snake/common/gait_function.h"
#include "snake/gaits/gait_generator.h"
#include "snake/gaits/parameter_control.h"

// The pipe-navigation controller of thesis Ch. 5 (gait spec section 5): the modified
// pipe-crawling gait with its bending mode (eq. 5.4-5.5, GaitKind::kPipeCrawlBend), every
// parameter commanded through ParameterControl (Table 5.1), the bend direction from the head's
// roll (5.4) and the junction procedure (5.5) as a state machine.
//
//   PipeNavigator nav(PipeNavigatorOptions{});       // Table 5.1; allocates nothing afterwards
//   nav.RequestTurn(BendDirection::kRight);           // operator, outside the cycle
//   each tick (20 Hz, after the caller's gait-parameter EKF update):
//     auto s = nav.Update(ekf.params(), head_roll_rad, dt_s, joint_commands_rad);
//     if (nav.telemetry().reseed_bend_estimate) { ...seed the EKF's bend entries (SeedBend)... }
//     the next EKF update mixes with nav.command_rates_per_s()
//
// Parameter vector: common::PipeParameter's order, [gamma, A, nu, A_kappa, phi, mu, sigma]
// (cycles, rad/SL, cycles/SL, rad/SL, rad, SL, SL), the EKF's and the gait function's.
//
// Junction procedure (5.5; the thesis stops at "from then on everything runs autonomously"):
//   kStraight      bending mode off: the joints follow eq. 5.1 exactly (ambiguity 13). The bend
//                  entries of the command are parked: A_kappa = 0, mu = parked_bend_location_SL
//                  (off the body), so a 7-parameter EKF's model equals eq. 5.1 to within the
//                  taper's reach (at the default -1 SL: exp(-1 / (8 0.1^2)) ~ 4e-6 of A at the
//                  head joint, less further back).
//   RequestTurn(d) -> kBendInitialising: the bend is placed at the head (mu = initial location,
//                  A_kappa = initial amplitude) and held there, manual, for initialise_time_s,
//                  so the lagging joints form it and the EKF locks onto it. The caller reseeds
//                  the EKF's bend entries on that tick (telemetry().reseed_bend_estimate, SeedBend):
//                  with A_kappa ~ 0 the estimate of mu is unobservable (gait spec 3.7) and would
//                  never find the new bend. Reading: the thesis's "initializes" as a short hold;
//                  0 s is the immediate reading.
//   -> kPassing    mu, A_kappa per their ParameterControl (compliant: passed tail-ward, the
//                  amplitude complying to the junction), phi from the roll.
//   -> kStraight   once the estimated mu > 1 + bend_off_sigmas sigma (reading of 5.5 step 5;
//                  default 5: 1.5 SL at sigma = 0.1, where the tail's 2 sigma taper is 4%).
//   CancelTurn()   from a pending request or either bend state to kStraight (an operator abort).
// Switching the bend on or off jumps the desired joint angles; the velocity limit (applied last,
// reported) spreads the jump over a few ticks. The jumped parameters' command rates are 0 on
// that tick (not a 1/dt spike into the EKF's mixing).
//
// Bend direction (5.4, ambiguity 12), fixed once and checked on vcan_sim's forward kinematics
// (tests/gaits/pipe_navigation_test.cc, P2): phi_cmd = wrap(psi_world - roll_head + c), c = 0,
//   psi_world: kLeft 0, kDown +pi/2, kRight pi, kUp -pi/2;
//   roll_head: the head module's right-handed rotation about its tail-ward backbone axis (+z of
//   its frame), 0 when the head's lateral axis (+x, toward which a positive lateral joint angle
//   turns the head, i.e. the "left" of phi = 0) points to the world's left (HeadRoll()).
// phi = +pi/2 puts the bend in the dorsal joints with the sign -A_kappa (eq. 5.4), which turns
// the head toward its +y: down at roll 0. Rolling +90 deg therefore moves "left" from phi = 0
// (lateral plane) to phi = -pi/2 (dorsal plane). mu is never clamped (P4).
namespace snake::gaits {

inline constexpr std::size_t kPipeParameterCount = 7;
using PipeVector = std::array<double, kPipeParameterCount>;

/// The world direction of a junction's branch, as the operator gives it (5.4).
enum class BendDirection : uint8_t { kLeft = 0, kRight = 1, kUp = 2, kDown = 3 };
std::string_view ToString(BendDirection direction);
/// psi_world of the direction (see the header comment): left 0, down pi/2, right pi, up -pi/2.
double WorldAngle_rad(BendDirection direction);

enum class JunctionState : uint8_t {
  kStraight = 0,          // bending mode off
  kBendInitialising = 1,  // the bend held at the head
  kPassing = 2,           // the bend passed tail-ward, compliant
};
std::string_view ToString(JunctionState state);

/// The head's roll about its backbone (header comment) from its orientation in the world
/// (z up; columns: the head frame's axes). NaN when the head points within 1 deg of vertical,
/// where "left" is not defined (the caller holds its last roll or uses another module).
/// Axes of vcan_sim's and the estimators' module frame: backbone +z toward the tail, lateral +x.
double HeadRoll_rad(const Eigen::Matrix3d& world_from_head);

/// Table 5.1: gamma manual (rate omega, not reported: 0.3 cycles/s taken, as the generator's
/// default), A compliant rho1 = 1.5 rad/SL, nu manual fixed, A_kappa compliant rho2 = 2.0
/// rad/SL, phi automatic (the roll), mu compliant rho3 = 0.05 SL, sigma manual fixed.
std::array<ParameterControl, kPipeParameterCount> Table51Controls();

struct PipeNavigatorOptions {
  /// joint_count, head joint, discretization (ambiguity 11), Gaussian (ambiguity 10), joint
  /// limits and the longest tick. Its blend_time_s and parameter_time_constant_s are not used:
  /// the compliant law is exact (C1), no blend or low-pass acts on the commands.
  GaitGeneratorOptions gait;

  /// Table 5.1, indexed by common::PipeParameter.
  std::array<ParameterControl, kPipeParameterCount> control = Table51Controls();
  /// The commands before the first tick (manual parameters start from these; gamma, A, nu and
  /// sigma). Not thesis values except nu = 1.75 and sigma = 0.1; A = 5.6 rad/SL is Fig. 8.2's
  /// +-0.35 rad at d_l = 1/16 (gait spec 2.5).
  PipeVector initial_command{0.0, 5.6, 1.75, 0.0, 0.0, -1.0, 0.1};

  /// The bend's start (5.5 step 2): mu at the head and an initial A_kappa (not reported; Fig.
  /// 5.7 shows 6-12 rad/SL, 8 taken).
  double initial_bend_location_SL = 0.0;
  double initial_bend_amplitude_rad_per_SL = 8.0;
  /// How long the bend is held at the head before it is passed, [0, 60] s (reading above).
  double initialise_time_s = 0.5;
  /// Bend off once the estimated mu > 1 + bend_off_sigmas sigma, (0, 100].
  double bend_off_sigmas = 5.0;
  /// mu while the bending mode is off (kStraight): off the body, [-10, -0.5] or [1.5, 10] SL.
  double parked_bend_location_SL = -1.0;

  /// phi_cmd = wrap(psi_world + roll_sign roll + direction_offset_rad): -1 and 0 for the roll
  /// of HeadRoll_rad() and the bellows joint axes (checked on vcan_sim's kinematics, P2).
  double roll_sign = -1.0;
  double direction_offset_rad = 0.0;
};
// The A, A_kappa and sigma commands are kept within Ranges(kPipeCrawlBend) ([0, 40] rad/SL,
// [0.02, 1] SL), each clamp reported (telemetry().clamped_parameters): a free compliant
// amplitude grows until something resists it. mu and phi are never clamped (P4; phi is wrapped).

/// @throws std::invalid_argument naming the first bad option, its value and its valid range.
void Validate(const PipeNavigatorOptions& options);

enum class NavigatorStatus : uint8_t {
  kOk = 0,              // commands written, no limit acted
  kLimited = 1,         // commands written, a joint or parameter limit acted (telemetry)
  kBadTimeStep = 2,     // dt not finite, <= 0 or > max_time_step_s: last command repeated
  kWrongSize = 3,       // estimate not 7 or joint span not joint_count entries: nothing written
  kNonFiniteInput = 4,  // an estimate entry used by a law, or the roll, not finite: last command repeated
  kNonFiniteCommand = 5,// the gait gave a non-finite angle: last command repeated
};
std::string_view ToString(NavigatorStatus status);

enum class TurnRequestStatus : uint8_t {
  kAccepted = 0,
  kBusy = 1,        // a turn is in progress: cancel it first
  kNothingToCancel = 2,
};
std::string_view ToString(TurnRequestStatus status);

/// What the navigator did on its last tick (plain data, for the telemetry stream).
struct PipeNavigatorTelemetry {
  JunctionState state = JunctionState::kStraight;
  double time_in_state_s = 0;
  uint64_t transition_count = 0;
  bool turn_pending = false;  // RequestTurn() accepted, applied on the next tick
  BendDirection requested_direction = BendDirection::kLeft;
  uint64_t turns_completed = 0;
  uint64_t turns_cancelled = 0;
  NavigatorStatus status = NavigatorStatus::kOk;
  uint64_t ticks = 0;
  double time_s = 0;
  /// True on the tick the bend is initialised: seed the EKF's bend entries (SeedBend).
  bool reseed_bend_estimate = false;
  bool bending_mode_on = false;
  double head_roll_rad = 0;
  double world_angle_rad = 0;  // psi_world of the requested direction
  PipeVector estimate{};
  PipeVector command{};
  PipeVector command_rate_per_s{};
  uint8_t clamped_parameters = 0;  // bit i: parameter i was kept in its range
  GaitResult joints;               // the joint limits' flags and counts (kind kPipeCrawlBend)
};

class PipeNavigator {
 public:
  /// @throws std::invalid_argument (Validate()).
  explicit PipeNavigator(const PipeNavigatorOptions& options = {});

  const PipeNavigatorOptions& options() const { return options_; }
  int joint_count() const { return options_.gait.joint_count; }
  const PipeNavigatorTelemetry& telemetry() const { return t_; }
  JunctionState state() const { return t_.state; }
  /// alpha_cmd and alpha'_cmd of the last tick (phi differenced unwrapped, P3).
  const PipeVector& command() const { return t_.command; }
  const PipeVector& command_rates_per_s() const { return t_.command_rate_per_s; }
  std::span<const double> last_joint_command_rad() const {
    return std::span<const double>(last_joint_rad_).first(static_cast<std::size_t>(joint_count()));
  }

  /// Operator: start a junction toward `direction` (applied on the next tick). Outside the cycle.
  /// @returns kBusy while a turn is pending or in progress (cancel first).
  /// @throws std::invalid_argument for a direction that is not an enumerator.
  TurnRequestStatus RequestTurn(BendDirection direction);
  /// Operator abort: the bend off at once (on the next tick). @returns kNothingToCancel when straight.
  TurnRequestStatus CancelTurn();
  /// The manual rate of a parameter (e.g. gamma's omega, cycles/s). @throws std::invalid_argument
  /// for a bad index or a non-finite rate. Allocation-free.
  void SetManualRate(int parameter, double rate_per_s);

  /// Writes the bend's initial values into the bend entries of an EKF seed (7 entries: estimate
  /// in, seed out), the rest untouched. @throws std::invalid_argument on a wrong size.
  void SeedBend(std::span<double> params, std::span<double> rates_per_s) const;

  /// One tick: `estimate` is the EKF's alpha_hat (7 entries), `head_roll_rad` HeadRoll_rad() of
  /// the pose estimator's head orientation. Writes joint_count() joint commands (limits last).
  /// Real-time safe: no allocation, no exception.
  NavigatorStatus Update(std::span<const double> estimate, double head_roll_rad, double dt_s,
                         std::span<double> joint_commands_rad) noexcept;

 private:
  void Enter(JunctionState next);
  NavigatorStatus Hold(NavigatorStatus status, std::span<double> out) noexcept;

  PipeNavigatorOptions options_;
  common::GaitFunction base_;  // eq. 5.1 (kPipeCrawl)
  common::GaitFunction bend_;  // eq. 5.4-5.5 (kPipeCrawlBend)
  PipeVector min_{}, max_{};   // parameter ranges (A, A_kappa, sigma; others +-inf)
  // State.
  PipeNavigatorTelemetry t_;
  bool started_ = false;
  bool cancel_pending_ = false;
  std::array<double, kMaxJoints> last_joint_rad_{};
};

}  // namespace snake::gaits
