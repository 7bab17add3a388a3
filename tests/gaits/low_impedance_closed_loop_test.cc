// The low-impedance motions in closed loop against vcan_sim's in-process chain: the host side
// (these controllers at 100 Hz on the modules' feedback) commands the emulated firmware, whose
// SEA torque loops lag and are not perfect trackers.
//
// What the emulator can and cannot show. Its world is joint space: every joint is an SEA driving
// a lumped output load, with no ground contact, no body dynamics and no coupling between joints
// except through the host's control law. So
//   - rolling in shape here is driven by the joints alone: the clocking angle sweeps because the
//     joints follow the orthogonal torques, not because the body rolls over the ground;
//   - the ground's resistance, which the thesis's torques work against, is stood in for by a
//     viscous load on each joint (kGroundDamping, SeaPlantParams::load_damping_Nms_rad). Without
//     it the spring torque is only the load's inertia torque, and "the measured torque tracks the
//     commanded one" would not be observable;
//   - sliding's curvature propagation is the joint-space advection its law produces with damped
//     joints (d theta/dt ~ lambda g(theta')), not locomotion through obstacles;
//   - the empirical gait's perturbation is HeldWorld's hand hold (a stiff damped spring in joint
//     space), not the thesis's abrupt bend.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "snake/gaits/gait_generator.h"
#include "snake/gaits/low_impedance.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace snake::gaits {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kJoints = 16;
constexpr double kHostPeriod_s = 0.01;  // 100 Hz setpoints (App. B.3.3: 100-200 Hz)
// The ground-friction stand-in (N*m*s/rad per joint) and the modules' small velocity gain.
constexpr double kGroundDamping = 2.0;
constexpr double kSmallVelocityGain = 0.1;

// The steady torque the springs carry for a feed-forward torque on a joint moving against the
// viscous load b (inertia neglected; the motions are slow next to the torque loop):
//   tau_meas = b omega,  tau_ref = tau_ff - K_v omega,
//   tau_meas = tau_ref - c omega / (1 + K)   (the torque loop with feed-forward, where the
//                                             motor's back-EMF costs c omega of torque),
// so tau_meas / tau_ref = 1 / (1 + c / (b (1 + K))) and
//    tau_meas / tau_ff = 1 / (1 + K_v / b + c / (b (1 + K))).
// c and the dimensionless torque gain K = kp tau_stall come from the emulator's motor (Model B).
struct TorqueTracking {
  double of_reference = 0, of_feedforward = 0;
};
TorqueTracking PredictedTracking(const vcan_sim::ModuleConfig& m, double velocity_gain) {
  const vcan_sim::SeaPlantParams& p = m.plant;
  const double per_amp = p.gear_ratio * p.torque_constant_Nm_A * p.gear_efficiency;  // N*m/A at the output
  const double stall_Nm = per_amp * p.supply_voltage_V / p.winding_resistance_ohm;
  const double emf_Nms = per_amp * p.back_emf_V_s_rad * p.gear_ratio / p.winding_resistance_ohm;
  const double loss = emf_Nms / (kGroundDamping * (1 + m.firmware.torque.kp * stall_Nm));
  return {1 / (1 + loss), 1 / (1 + velocity_gain / kGroundDamping + loss)};
}

vcan_sim::ChainConfig Config() {
  vcan_sim::ChainConfig c;
  c.num_modules = kJoints;
  c.seed = 9;
  c.module.plant.load_damping_Nms_rad = kGroundDamping;
  return c;
}

void SetGains(vcan_sim::Chain& chain, const ModuleGains& g) {
  for (int i = 0; i < chain.size(); ++i) {
    chain.module(i).WithConfig([&](vcan_sim::FirmwareConfig* f) {
      f->position.kp = g.position_Nm_rad;
      f->velocity.kp = g.velocity_Nms_rad;
    });
  }
}

// The wire form of a setpoint: a held position setpoint survives messages without the field
// (zero-order hold), so "no position" is sent as a present NaN, which switches the loop off.
vcan_sim::CommandUpdate ToCommand(const JointSetpoint& s) {
  vcan_sim::CommandUpdate u;
  u.has_position = true;
  u.position_rad = s.has_position ? s.position_rad : kNaN;
  u.has_velocity = true;
  u.velocity_rad_s = s.velocity_rad_s;
  u.has_torque = true;
  u.torque_Nm = s.torque_Nm;
  return u;
}

void Send(vcan_sim::Chain& chain, const std::vector<JointSetpoint>& s) {
  for (int i = 0; i < chain.size(); ++i) chain.module(i).SubmitCommand(ToCommand(s[static_cast<size_t>(i)]));
}

// Position commands with the firmware's normal gains: how the initial shapes are set up.
void HoldShape(vcan_sim::Chain& chain, const std::vector<double>& q, double until_s) {
  SetGains(chain, ModuleGains{5.0, 0.5});
  while (chain.time_s() < until_s) {
    for (int i = 0; i < chain.size(); ++i) {
      vcan_sim::CommandUpdate u;
      u.has_position = true;
      u.position_rad = q[static_cast<size_t>(i)];
      chain.module(i).SubmitCommand(u);
    }
    chain.RunUntil(chain.time_s() + kHostPeriod_s);
  }
}

// The modules' feedback, as the host reads it.
struct Feedback {
  std::vector<double> angle_rad = std::vector<double>(kJoints), velocity_rad_s = std::vector<double>(kJoints),
                      torque_Nm = std::vector<double>(kJoints), reference_Nm = std::vector<double>(kJoints);
};
void Read(vcan_sim::Chain& chain, Feedback* f) {
  for (int i = 0; i < chain.size(); ++i) {
    const vcan_sim::FirmwareStatus s = chain.module(i).firmware_status();
    const size_t k = static_cast<size_t>(i);
    f->angle_rad[k] = s.position_rad;
    f->velocity_rad_s[k] = s.velocity_rad_s;
    f->torque_Nm[k] = s.torque_Nm;
    f->reference_Nm[k] = s.torque_reference_Nm;
  }
}

// Unwraps b onto the branch nearest a.
double Unwrap(double a, double b) { return a + std::remainder(b - a, 2 * kPi); }

// ---- roll-in-shape ----

// The rolling arc (thesis Ch. 3 rolling: every lateral joint at A cos phi, every dorsal at
// A sin phi), the shape whose clocking angle phi the roll-in-shape torques sweep.
std::vector<double> Arc(double amplitude_rad, double phi_rad) {
  std::vector<double> q(kJoints);
  for (int i = 0; i < kJoints; ++i) {
    q[static_cast<size_t>(i)] = amplitude_rad * (i % 2 == 0 ? std::cos(phi_rad) : std::sin(phi_rad));
  }
  return q;
}

struct RollRun {
  double phi_start_rad = 0, phi_end_rad = 0;  // unwrapped, at the middle pair (joints 7, 8)
  double min_magnitude_rad = 1e9, max_magnitude_rad = 0;
  double torque_error_rms = 0, reference_rms = 0;  // measured vs the firmware's tau_ref
  double ff_slope = 0;                              // least squares measured = slope x tau_ff
  double max_cos_commanded = 0, max_cos_measured = 0;
};

// A helix of the same amplitude: the clocking angle advances by twist_rad per joint (joint i at
// phi + i twist), so the orthogonal angle (9.5), the mean of the neighbours at +-twist, is
// cos(twist) of the helix's value there.
std::vector<double> Helix(double amplitude_rad, double phi_rad, double twist_rad) {
  std::vector<double> q(kJoints);
  for (int i = 0; i < kJoints; ++i) {
    const double psi = phi_rad + twist_rad * i;
    q[static_cast<size_t>(i)] = amplitude_rad * (i % 2 == 0 ? std::cos(psi) : std::sin(psi));
  }
  return q;
}

RollRun Roll(double nu, double duration_s, const std::vector<double>& shape, double twist_rad) {
  vcan_sim::Chain chain(Config(), std::make_unique<vcan_sim::FixedWorld>());
  HoldShape(chain, shape, 3.0);
  RollInShapeOptions o;
  o.joint_count = kJoints;
  o.nu_Nm_rad = nu;
  o.module_gains = {0.0, kSmallVelocityGain};
  const RollInShape dut(o);
  SetGains(chain, dut.module_gains());
  std::vector<JointSetpoint> out(kJoints);
  Feedback f;
  RollRun r;
  double phi = 0, err2 = 0, ref2 = 0, mf = 0, ff2 = 0;
  const double t0 = chain.time_s();
  int k = 0;
  while (chain.time_s() < t0 + duration_s) {
    Read(chain, &f);
    EXPECT_EQ(dut.Update(f.angle_rad, out), LowImpedanceStatus::kOk);
    // The middle 2-DOF equivalent at y-joint 8 (0-based 7): theta_y its own angle, theta_x the
    // (9.5) mean of x-joints 7 and 9, with the mean's cos(twist) shrinkage of a helix undone (1
    // for the arc), so an unchanged helix has a constant magnitude. Its torque likewise.
    const double ax = 0.5 * (f.angle_rad[6] + f.angle_rad[8]) / std::cos(twist_rad), ay = f.angle_rad[7];
    const double now_phi = std::atan2(ay, ax);
    phi = k == 0 ? now_phi : Unwrap(phi, now_phi);
    if (k == 0) r.phi_start_rad = phi;
    const double mag = std::hypot(ax, ay);
    // Past the torque loop's start-up (0.5 s) the tracking and orthogonality are measured.
    if (chain.time_s() > t0 + 0.5) {
      r.min_magnitude_rad = std::min(r.min_magnitude_rad, mag);
      r.max_magnitude_rad = std::max(r.max_magnitude_rad, mag);
      for (int i = 2; i < kJoints - 2; ++i) {  // the taper and end interpolation act at the ends
        const size_t j = static_cast<size_t>(i);
        err2 += (f.torque_Nm[j] - f.reference_Nm[j]) * (f.torque_Nm[j] - f.reference_Nm[j]);
        ref2 += f.reference_Nm[j] * f.reference_Nm[j];
        mf += f.torque_Nm[j] * out[j].torque_Nm;
        ff2 += out[j].torque_Nm * out[j].torque_Nm;
      }
      const double cx = 0.5 * (out[6].torque_Nm + out[8].torque_Nm) / std::cos(twist_rad), cy = out[7].torque_Nm;
      r.max_cos_commanded = std::max(r.max_cos_commanded, std::abs(cx * ax + cy * ay) / (std::hypot(cx, cy) * mag));
      const double mx = 0.5 * (f.torque_Nm[6] + f.torque_Nm[8]) / std::cos(twist_rad), my = f.torque_Nm[7];
      r.max_cos_measured = std::max(r.max_cos_measured, std::abs(mx * ax + my * ay) / (std::hypot(mx, my) * mag));
    }
    Send(chain, out);
    chain.RunUntil(chain.time_s() + kHostPeriod_s);
    ++k;
  }
  r.phi_end_rad = phi;
  r.torque_error_rms = std::sqrt(err2 / ref2);
  r.reference_rms = std::sqrt(ref2);
  r.ff_slope = mf / ff2;
  return r;
}

// Rolls `shape` both ways for 4 s at |nu| = 2 and checks it against the damped-joint model:
// for the arc the joints turn at omega = |tau_meas| / b = slope nu |theta| / b, so the clocking
// angle sweeps at slope nu / b; a helix's (9.5) mean shrinks its torques by cos(twist).
void ExpectRollsInShape(const char* label, const std::vector<double>& shape, double twist_rad) {
  const double duration_s = 4.0, nu = 2.0;
  const RollRun pos = Roll(nu, duration_s, shape, twist_rad), neg = Roll(-nu, duration_s, shape, twist_rad);
  const TorqueTracking tracking = PredictedTracking(Config().module, kSmallVelocityGain);
  const double sweep_rad = std::cos(twist_rad) * tracking.of_feedforward * nu / kGroundDamping * duration_s;
  std::printf("%s: predicted tau_meas / tau_ref %.3f, / tau_ff %.3f, sweep %.3f rad\n", label, tracking.of_reference,
              tracking.of_feedforward, sweep_rad);
  for (const RollRun* r : {&pos, &neg}) {
    std::printf("%s: phi %.3f -> %.3f rad, |theta| [%.3f, %.3f], torque error %.3f of rms, slope %.3f, "
                "max |cos| commanded %.3f measured %.3f\n",
                label, r->phi_start_rad, r->phi_end_rad, r->min_magnitude_rad, r->max_magnitude_rad,
                r->torque_error_rms, r->ff_slope, r->max_cos_commanded, r->max_cos_measured);
  }
  // The sweep within 15 % (the torque loop's start-up and lag, and the load's inertia, which the
  // prediction neglects), and in the direction of nu's sign.
  EXPECT_NEAR(pos.phi_end_rad - pos.phi_start_rad, sweep_rad, 0.15 * sweep_rad) << label << ": nu > 0, phi up";
  EXPECT_NEAR(neg.phi_end_rad - neg.phi_start_rad, -sweep_rad, 0.15 * sweep_rad) << label << ": nu < 0, phi down";
  for (const RollRun* r : {&pos, &neg}) {
    // Rolling in shape: the middle curvature keeps its 0.5 rad magnitude, apart from a slow
    // outward spiral. The joints realize the torque a lag T after it is commanded (host period,
    // velocity filter, torque loop), when the curvature has turned on by Omega T: the torque
    // leans outward by delta = Omega T and the magnitude grows as exp(delta phi). Measured:
    // about 25 % over the 3.2 rad sweep (delta ~ 0.07 rad, T ~ 90 ms). Bounds: delta < 0.1
    // rad (6 deg) of lag, and no shrinking beyond 10 %.
    EXPECT_GT(r->min_magnitude_rad, 0.45) << label;
    EXPECT_LT(r->max_magnitude_rad, 0.5 * std::exp(0.1 * std::abs(r->phi_end_rad - r->phi_start_rad))) << label;
    // The thesis's ~20 % torque accuracy: measured vs the torque loop's reference (predicted
    // error 1 - of_reference, about 15 %).
    EXPECT_LT(r->torque_error_rms, 0.2) << label;
    // Against the host's command: the predicted fraction within 0.05 (lag, inertia).
    EXPECT_NEAR(r->ff_slope, tracking.of_feedforward, 0.05) << label;
    // Orthogonal to the curvature: commanded exactly for the ideal arc and helix (the 2-DOF
    // curvature and torque are built the same way), measured within 0.2 (78-102 deg).
    EXPECT_LT(r->max_cos_commanded, 0.05) << label;
    EXPECT_LT(r->max_cos_measured, 0.2) << label;
  }
}

TEST(LowImpedanceClosedLoopTest, RollInShapeRollsTheArcWithOrthogonalTrackedTorques) {
  ExpectRollsInShape("arc", Arc(0.5, 0.3), 0);
}

TEST(LowImpedanceClosedLoopTest, RollInShapeRollsAHelixInShape) {
  // A helix twisting 0.3 rad per joint (a pitch of about 21 modules). Each joint's torque is
  // cos(0.3) = 0.955 of the arc's for the same magnitude. The helix's phase at the measured joint
  // is phi + 7 twist, which only offsets phi.
  ExpectRollsInShape("helix", Helix(0.5, 0.3, 0.3), 0.3);
}

// ---- sliding ----

// A lateral travelling-wave shape, 16 modules per wavelength: the x-joints' angles are zero
// (curve inflection points, where |theta'| is largest) at joints 0 and 8 and peak at 4 and 12.
// The dorsal joints are straight.
constexpr double kWaveNumber = 2 * kPi / 16;
std::vector<double> Wave(double amplitude_rad) {
  std::vector<double> q(kJoints, 0.0);
  for (int i = 0; i < kJoints; i += 2) q[static_cast<size_t>(i)] = amplitude_rad * std::sin(kWaveNumber * i);
  return q;
}

// The wave's spatial phase over the interior x-joints 2..14: theta ~ A sin(k i + phase).
double SpatialPhase(const std::vector<double>& q) {
  double s = 0, c = 0;
  for (int i = 2; i <= kJoints - 2; i += 2) {
    s += q[static_cast<size_t>(i)] * std::sin(kWaveNumber * i);
    c += q[static_cast<size_t>(i)] * std::cos(kWaveNumber * i);
  }
  return std::atan2(c, s);
}

struct SlideRun {
  double phase_shift_rad = 0;        // emulated
  double ideal_phase_shift_rad = 0;  // the damped-joint model
  std::vector<double> mean_abs_torque_Nm = std::vector<double>(kJoints, 0.0);  // first 0.5 s
  std::vector<double> first_command_Nm = std::vector<double>(kJoints, 0.0);
  double head_angle_amplitude_rad = 0, head_angle_quadrature = 0;  // on sin and -cos of omega t
  double head_torque_amplitude_Nm = 0;
};

SlideRun Slide(double lambda, double duration_s, double tracking) {
  vcan_sim::Chain chain(Config(), std::make_unique<vcan_sim::FixedWorld>());
  const std::vector<double> start = Wave(0.5);
  HoldShape(chain, start, 3.0);
  SlidingOptions o;
  o.joint_count = kJoints;
  o.lambda = lambda;
  o.head_amplitude_Nm = 1.0;
  o.head_frequency_rad_s = kPi;  // 0.5 Hz
  o.module_gains = {0.0, kSmallVelocityGain};
  const Sliding dut(o);
  SetGains(chain, dut.module_gains());
  std::vector<JointSetpoint> out(kJoints), ideal_out(kJoints);
  std::vector<double> ideal = start;
  Feedback f;
  SlideRun r;
  Read(chain, &f);
  const double phase0 = SpatialPhase(f.angle_rad);
  const double t0 = chain.time_s();
  int k = 0, torque_samples = 0;
  double hs = 0, hc = 0, ts = 0, tc = 0;
  while (chain.time_s() < t0 + duration_s - 1e-9) {
    const double t = chain.time_s() - t0;
    Read(chain, &f);
    EXPECT_EQ(dut.Update(t, f.angle_rad, out), LowImpedanceStatus::kOk);
    if (k == 0) {
      for (size_t j = 0; j < out.size(); ++j) r.first_command_Nm[j] = out[j].torque_Nm;
    }
    if (t < 0.5) {
      for (size_t j = 0; j < out.size(); ++j) r.mean_abs_torque_Nm[j] += std::abs(f.torque_Nm[j]);
      ++torque_samples;
    }
    // The head's fundamental at the drive frequency over whole drive periods.
    hs += f.angle_rad[0] * std::sin(kPi * t);
    hc += -f.angle_rad[0] * std::cos(kPi * t);
    ts += f.torque_Nm[0] * std::sin(kPi * t);
    tc += f.torque_Nm[0] * std::cos(kPi * t);
    // The model: every joint moves at omega = tracking tau_ff / b (the springs carry `tracking`
    // of the command against the load b), integrated at the host rate.
    dut.Update(t, ideal, ideal_out);
    for (size_t j = 0; j < ideal.size(); ++j) {
      ideal[j] += tracking * ideal_out[j].torque_Nm / kGroundDamping * kHostPeriod_s;
    }
    Send(chain, out);
    chain.RunUntil(chain.time_s() + kHostPeriod_s);
    ++k;
  }
  Read(chain, &f);
  r.phase_shift_rad = std::remainder(SpatialPhase(f.angle_rad) - phase0, 2 * kPi);
  r.ideal_phase_shift_rad = std::remainder(SpatialPhase(ideal) - SpatialPhase(start), 2 * kPi);
  for (double& v : r.mean_abs_torque_Nm) v /= torque_samples;
  r.head_angle_amplitude_rad = 2 * hs / k;
  r.head_angle_quadrature = 2 * hc / k;
  r.head_torque_amplitude_Nm = 2 * std::hypot(ts, tc) / k;
  return r;
}

TEST(LowImpedanceClosedLoopTest, SlidingTorquesPeakAtInflectionsAndPropagateByLambdaSign) {
  const double duration_s = 2.0;  // a whole head-drive period (0.5 Hz)
  const double tracking = PredictedTracking(Config().module, kSmallVelocityGain).of_feedforward;
  const SlideRun head = Slide(1.0, duration_s, tracking), tail = Slide(-1.0, duration_s, tracking);
  for (const SlideRun* r : {&head, &tail}) {
    std::printf("slide: phase shift %.3f rad (model %.3f); head angle %.3f on -cos, %.3f on sin; head torque %.3f\n",
                r->phase_shift_rad, r->ideal_phase_shift_rad, r->head_angle_quadrature, r->head_angle_amplitude_rad,
                r->head_torque_amplitude_Nm);
    std::printf("  mean |tau| over the first 0.5 s (x-joints 2..14):");
    for (int i = 2; i <= 14; i += 2) std::printf(" %.3f", r->mean_abs_torque_Nm[static_cast<size_t>(i)]);
    std::printf("\n");
  }
  for (const SlideRun* r : {&head, &tail}) {
    // The torques are largest at the inflection point (x-joint 8, theta = 0; the discrete
    // |theta'| = A sin(2k) / 2 = 0.177, so sqrt = 0.42 N*m, to 0.01 for the settled shape's
    // error) and least at the crests (joints 4 and 12, theta' = 0), commanded and measured.
    for (int i = 2; i <= 14; i += 2) {
      if (i == 8) continue;
      EXPECT_LT(std::abs(r->first_command_Nm[static_cast<size_t>(i)]), std::abs(r->first_command_Nm[8])) << i;
      EXPECT_LT(r->mean_abs_torque_Nm[static_cast<size_t>(i)], r->mean_abs_torque_Nm[8]) << i;
    }
    EXPECT_NEAR(std::abs(r->first_command_Nm[8]), std::sqrt(0.5 * std::sin(kWaveNumber * 2) / 2), 1e-2);
    EXPECT_LT(std::abs(r->first_command_Nm[4]), 0.05);
    // The head drive: joint 1's angle integrates the 1 N*m, 0.5 Hz torque through the damping,
    // amplitude tracking A / (b omega) = 0.13 rad, a quarter period behind (on -cos omega t).
    // 20 % for the lag and the neighbours' coupling through the derivative.
    const double head_rad = tracking * 1.0 / (kGroundDamping * kPi);
    EXPECT_NEAR(r->head_angle_quadrature, head_rad, 0.2 * head_rad);
    EXPECT_LT(std::abs(r->head_angle_amplitude_rad), 0.3 * head_rad);
    // The head's measured torque: the drive's 1 N*m times the torque loop's predicted fraction.
    const double head_Nm = 1.0 * PredictedTracking(Config().module, kSmallVelocityGain).of_reference;
    EXPECT_NEAR(r->head_torque_amplitude_Nm, head_Nm, 0.2);
  }
  // Propagation: lambda > 0 carries the wave toward the head (its spatial phase grows), lambda <
  // 0 toward the tail, as much as the damped-joint model predicts within 25 % (torque lag).
  EXPECT_GT(head.phase_shift_rad, 0.2);
  EXPECT_LT(tail.phase_shift_rad, -0.2);
  for (const SlideRun* r : {&head, &tail}) {
    EXPECT_NEAR(r->phase_shift_rad, r->ideal_phase_shift_rad, 0.25 * std::abs(r->ideal_phase_shift_rad));
  }
}

// ---- empirical gaits ----

// Slithering (gait spec: a lateral travelling wave) with a 4 s period: 400 samples at 100 Hz.
constexpr double kGaitPeriod_s = 4.0;
constexpr double kNormalPositionGain = 5.0;  // the firmware's default position gain

// Step 2 of spec 10.3: the position gait on the nominal (free) world with the normal gains,
// recorded after one settling cycle, two cycles long.
GaitRecording RecordSlithering() {
  vcan_sim::Chain chain(Config(), std::make_unique<vcan_sim::FixedWorld>());
  SetGains(chain, ModuleGains{kNormalPositionGain, 0.5});
  GaitGeneratorOptions go;
  go.joint_count = kJoints;
  GaitGenerator gait(go, SlitheringParameters{.amplitude_rad = 0.6, .spatial_frequency_rad_per_module = 0.5,
                                              .temporal_frequency_rad_s = 2 * kPi / kGaitPeriod_s});
  GaitRecorder recorder(GaitRecorderOptions{.joint_count = kJoints, .sample_rate_Hz = 100,
                                            .cycle_period_s = kGaitPeriod_s, .cycles = 2,
                                            .settle_s = kGaitPeriod_s});
  std::vector<double> q(kJoints);
  Feedback f;
  while (!recorder.complete()) {
    Read(chain, &f);
    recorder.Record(f.angle_rad, f.velocity_rad_s, f.torque_Nm);
    gait.Evaluate(kHostPeriod_s, q);
    for (int i = 0; i < kJoints; ++i) {
      vcan_sim::CommandUpdate u;
      u.has_position = true;
      u.position_rad = q[static_cast<size_t>(i)];
      chain.module(i).SubmitCommand(u);
    }
    chain.RunUntil(chain.time_s() + kHostPeriod_s);
  }
  return recorder.recording();
}

struct PlaybackRun {
  double rms_error_rad = 0;            // all joints, the whole playback
  double held_max_error_rad = 0;       // held joints, during the hold
  double held_max_torque_Nm = 0;       // held joints' measured |tau|, during the hold
  double held_corrective_max_Nm = 0;   // held joints' max |tau_meas - tau_smooth|, during the hold
  double held_after_rms_error_rad = 0; // held joints, 1-4 s after the release
  double held_late_rms_error_rad = 0;  // held joints, the last cycle (4-7 s after the release)
};

constexpr double kHoldStart_s = 2.0, kHoldDuration_s = 3.0;  // playback time
const std::vector<int> kHeldJoints{6, 7, 8, 9};

// Plays the recording for three cycles (12 s) from its first pose, optionally with a hold.
PlaybackRun Play(const EmpiricalGaitPlayer& player, bool hold) {
  const double setup_s = 3.0;
  std::unique_ptr<vcan_sim::World> world = std::make_unique<vcan_sim::FixedWorld>();
  if (hold) {
    world = std::make_unique<vcan_sim::HeldWorld>(
        std::move(world), vcan_sim::HoldOptions{.start_s = setup_s + kHoldStart_s, .duration_s = kHoldDuration_s,
                                                .joints = kHeldJoints});
  }
  vcan_sim::Chain chain(Config(), std::move(world));
  std::vector<JointSetpoint> out(kJoints);
  player.Update(0, out);
  std::vector<double> first(kJoints);
  for (size_t j = 0; j < first.size(); ++j) first[j] = out[j].position_rad;
  HoldShape(chain, first, setup_s);
  SetGains(chain, player.module_gains());
  Feedback f;
  PlaybackRun r;
  double all2 = 0, late2 = 0, after2 = 0;
  int all_n = 0, late_n = 0, after_n = 0;
  const double t0 = chain.time_s();
  while (chain.time_s() < t0 + 3 * kGaitPeriod_s - 1e-9) {
    const double t = chain.time_s() - t0;
    Read(chain, &f);
    EXPECT_EQ(player.Update(t, out), LowImpedanceStatus::kOk);
    for (int i = 0; i < kJoints; ++i) {
      const size_t j = static_cast<size_t>(i);
      const double e = f.angle_rad[j] - out[j].position_rad;
      all2 += e * e;
      ++all_n;
      const bool held = std::find(kHeldJoints.begin(), kHeldJoints.end(), i) != kHeldJoints.end();
      if (!held) continue;
      if (t >= kHoldStart_s && t < kHoldStart_s + kHoldDuration_s) {
        r.held_max_error_rad = std::max(r.held_max_error_rad, std::abs(e));
        r.held_max_torque_Nm = std::max(r.held_max_torque_Nm, std::abs(f.torque_Nm[j]));
        r.held_corrective_max_Nm = std::max(r.held_corrective_max_Nm, std::abs(f.torque_Nm[j] - out[j].torque_Nm));
      }
      if (t >= kHoldStart_s + kHoldDuration_s + 1 && t < 2 * kGaitPeriod_s) {
        after2 += e * e;
        ++after_n;
      }
      if (t >= 2 * kGaitPeriod_s) {
        late2 += e * e;
        ++late_n;
      }
    }
    Send(chain, out);
    chain.RunUntil(chain.time_s() + kHostPeriod_s);
  }
  r.rms_error_rad = std::sqrt(all2 / all_n);
  r.held_late_rms_error_rad = std::sqrt(late2 / late_n);
  r.held_after_rms_error_rad = std::sqrt(after2 / after_n);
  return r;
}

double Rms(const std::vector<double>& x) {
  double s = 0;
  for (double v : x) s += v * v;
  return std::sqrt(s / static_cast<double>(x.size()));
}

TEST(LowImpedanceClosedLoopTest, EmpiricalGaitFollowsOnNominalGroundAndYieldsToAHold) {
  const GaitRecording recording = RecordSlithering();
  ASSERT_EQ(recording.samples, 800);
  EmpiricalPlaybackOptions low;  // K_theta = 1 (0.2 x normal), K_v = 0.5, span 5, circular
  EmpiricalPlaybackOptions stiff = low;
  stiff.module_gains.position_Nm_rad = kNormalPositionGain;
  // The same low gains without the recorded feed-forward (omega and tau zeroed): what the
  // recorded torques and velocities contribute.
  GaitRecording positions_only = recording;
  std::fill(positions_only.velocity_rad_s.begin(), positions_only.velocity_rad_s.end(), 0.0);
  std::fill(positions_only.torque_Nm.begin(), positions_only.torque_Nm.end(), 0.0);
  const EmpiricalGaitPlayer low_player(recording, low), stiff_player(recording, stiff),
      no_ff_player(positions_only, low);
  const PlaybackRun nominal = Play(low_player, false);
  const PlaybackRun no_ff = Play(no_ff_player, false);
  const PlaybackRun held = Play(low_player, true);
  const PlaybackRun held_stiff = Play(stiff_player, true);
  std::printf("recorded: angle rms %.3f rad, torque rms %.3f N*m\n", Rms(recording.angle_rad),
              Rms(recording.torque_Nm));
  for (const PlaybackRun* r : {&nominal, &no_ff, &held, &held_stiff}) {
    std::printf("playback: rms error %.4f rad; held: max error %.3f rad, max |tau| %.3f N*m, corrective %.3f N*m, "
                "rms error after %.4f, late %.4f rad\n",
                r->rms_error_rad, r->held_max_error_rad, r->held_max_torque_Nm, r->held_corrective_max_Nm,
                r->held_after_rms_error_rad, r->held_late_rms_error_rad);
  }
  // Nominal ground: the recorded torques and velocities reproduce the recorded motion with the
  // low position gain. Measured 0.046 rad (2.6 deg, 18 % of the 0.26 rad signal; the torque
  // loop's 15 % shortfall is what the position and velocity terms make up). Bound 0.06 rad, well
  // inside the thesis's ~10 deg low-gain errors, and without the feed-forward the same gains
  // barely move the joints (error ~ the signal itself).
  EXPECT_LT(nominal.rms_error_rad, 0.06);
  EXPECT_GT(no_ff.rms_error_rad, 3 * nominal.rms_error_rad);
  // The hold (3 s on joints 7-10): the held joints deviate far more than on nominal ground
  // (0.72 vs 0.12 rad) ...
  EXPECT_GT(held.held_max_error_rad, 0.5);
  EXPECT_GT(held.held_max_error_rad, 4 * nominal.held_max_error_rad);
  // ... without large corrective torques: |tau_meas - tau_smooth| is bounded by the playback
  // law K_theta |e| + K_v |omega_s| (+ 0.3 N*m for the torque loop's error), and is well below
  // what the normal position gain applies under the same hold (measured 1.09 vs 3.98 N*m).
  double max_omega = 0;
  for (int i : kHeldJoints) {
    for (int k = 0; k < recording.samples; ++k) {
      max_omega = std::max(max_omega, std::abs(low_player.smoothed().at(low_player.smoothed().velocity_rad_s, i, k)));
    }
  }
  const ModuleGains& g = low_player.module_gains();
  EXPECT_LT(held.held_corrective_max_Nm,
            g.position_Nm_rad * held.held_max_error_rad + g.velocity_Nms_rad * max_omega + 0.3);
  EXPECT_LT(held.held_corrective_max_Nm, 0.4 * held_stiff.held_corrective_max_Nm);
  // ... and return afterwards (Fig. 9.6-9.7: gradually): the error falls from the hold's 0.72 rad
  // to 0.15 rad 1-4 s after the release and 0.08 rad 4-7 s after, within 2x the nominal
  // error of the same joints (0.045 rad) by then. The return is slow by design: its time constant is
  // about (b + K_v) / K_theta = 2.5 s.
  EXPECT_LT(held.held_after_rms_error_rad, 0.3 * held.held_max_error_rad);
  EXPECT_LT(held.held_late_rms_error_rad, held.held_after_rms_error_rad);
  EXPECT_LT(held.held_late_rms_error_rad, 2 * nominal.held_late_rms_error_rad);
}

}  // namespace
}  // namespace snake::gaits
