// The gait generator: the spec's gait cases (thesis_gaits_compliance.md section 7: G1-G6, G8)
// with their tolerances, each gait's defining property, transitions (every pair of gaits
// switched mid-cycle, mid-blend switches, parameter changes, the bending mode on and off), the
// limits and their reports, bad ticks, and no allocation in Evaluate() and SetGait().
#include "snake/gaits/gait_generator.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "snake/testing/gait_spec_cases.h"

#include "snake/testing/limit_malloc.h"

namespace snake::gaits {
namespace {

using testing::ExpectAngles;

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

// No blend, no low-pass, no velocity limit: the generator's output is the gait itself.
GaitGeneratorOptions Exact(int joints = 16) {
  GaitGeneratorOptions o;
  o.joint_count = joints;
  o.blend_time_s = 0.0;
  o.parameter_time_constant_s = 0.0;
  o.max_joint_velocity_rad_s = kInf;
  o.max_time_step_s = 10.0;
  return o;
}

// The gait's angles at time t (phase integrated over one step from 0).
std::vector<double> At(const GaitParameters& p, double t_s, const GaitGeneratorOptions& o = Exact()) {
  GaitGenerator gen(o, p);
  std::vector<double> out(static_cast<std::size_t>(o.joint_count));
  const auto r = gen.Evaluate(t_s, out);
  EXPECT_EQ(r.status, GaitStatus::kOk);
  return out;
}

// G1: compound serpenoid, eq. 2.1-2.2, at t = 0.5 s.
TEST(GaitGeneratorTest, CompoundSerpenoidG1) {
  const SerpenoidParameters p{.lateral_offset_rad = 0.1,
                              .lateral_amplitude_rad = 0.6,
                              .lateral_spatial_frequency_rad_per_module = 0.4,
                              .lateral_temporal_frequency_rad_s = 2.0,
                              .dorsal_offset_rad = -0.05,
                              .dorsal_amplitude_rad = 0.3,
                              .dorsal_spatial_frequency_rad_per_module = 0.4,
                              .dorsal_temporal_frequency_rad_s = 2.0,
                              .phase_shift_rad = kPi / 4};
  ExpectAngles(At(p, 0.5),
               testing::kG1Serpenoid,
               1e-6);
}

// Eq. 2.1 with unequal temporal frequencies: the integrated dorsal phase.
TEST(GaitGeneratorTest, SerpenoidUnequalTemporalFrequencies) {
  SerpenoidParameters p{.lateral_amplitude_rad = 0.5, .lateral_spatial_frequency_rad_per_module = 0.3,
                        .lateral_temporal_frequency_rad_s = 1.5, .dorsal_amplitude_rad = 0.4,
                        .dorsal_spatial_frequency_rad_per_module = 0.6, .dorsal_temporal_frequency_rad_s = 3.0,
                        .phase_shift_rad = 0.2};
  GaitGenerator gen(Exact(), p);
  std::vector<double> out(16);
  double t = 0;
  for (int k = 0; k < 37; ++k) {
    gen.Evaluate(0.05, out);
    t += 0.05;
  }
  for (int i = 0; i < 16; ++i) {
    const double n = i + 1;
    const double want = i % 2 == 0 ? 0.5 * std::sin(1.5 * t + 0.3 * n) : 0.4 * std::sin(3.0 * t + 0.6 * n + 0.2);
    EXPECT_NEAR(out[static_cast<std::size_t>(i)], want, 1e-12) << i;
  }
}

// G2: rolling, nu = 0, delta = pi/2, A = 0.8, omega = 1 rad/s.
TEST(GaitGeneratorTest, RollingG2) {
  const RollingParameters p{.amplitude_rad = 0.8, .temporal_frequency_rad_s = 1.0};
  for (auto [t, lat, dor, tol] : {std::tuple{0.0, 0.0, 0.8, 1e-15}, std::tuple{kPi / 2, 0.8, 0.0, 1e-12},
                                  std::tuple{1.0, 0.673177, 0.432242, 1e-6}}) {
    const auto q = At(p, t);
    for (std::size_t i = 0; i < 16; ++i) EXPECT_NEAR(q[i], i % 2 == 0 ? lat : dor, tol) << "t = " << t << " i = " << i;
  }
  // Defining property at every t: all laterals equal, all dorsals equal, lat^2 + dor^2 = A^2,
  // the dorsal wave a quarter cycle ahead (dorsal(t) = lateral(t + pi/2)).
  GaitGenerator gen(Exact(), p);
  std::vector<double> q(16);
  for (int k = 0; k < 100; ++k) {
    gen.Evaluate(0.037, q);
    for (std::size_t i = 2; i < 16; ++i) EXPECT_EQ(q[i], q[i - 2]);
    EXPECT_NEAR(q[0] * q[0] + q[1] * q[1], 0.64, 1e-12);
    const double t = 0.037 * (k + 1);
    EXPECT_NEAR(q[1], 0.8 * std::sin(t + kPi / 2), 1e-12);
  }
}

// G3: Ch. 3 helix (2 pi convention), A = 1.2, nu = 0.015, gamma = 0 and gamma = 0.25.
TEST(GaitGeneratorTest, PoleClimbingHelixG3) {
  PoleClimbingParameters p{.amplitude_rad = 1.2, .spatial_frequency_cycles_per_module = 0.015,
                           .temporal_frequency_cycles_s = 0.25};
  ExpectAngles(At(p, 0.0),
               testing::kG3Helix,
               1e-6);
  const auto q = At(p, 1.0);  // gamma = 0.25 cycles
  ExpectAngles({q.begin(), q.begin() + 4}, testing::kG3HelixQuarterCycleFirst4, 1e-6);
  // The rolling helix is the same equation.
  const RollingHelixParameters h{.amplitude_rad = 1.2, .spatial_frequency_cycles_per_module = 0.015,
                                 .temporal_frequency_cycles_s = 0.25};
  EXPECT_EQ(At(h, 1.0), q);
}

// G4: helix identities: period of one cycle, travelling wave, nu = 0 is rolling.
TEST(GaitGeneratorTest, HelixIdentitiesG4) {
  const RollingHelixParameters p{.amplitude_rad = 0.9, .spatial_frequency_cycles_per_module = 0.07,
                                 .temporal_frequency_cycles_s = 0.2};
  ExpectAngles(At(p, 0.3 + 5.0), At(p, 0.3), 1e-12);  // gamma + 1
  const auto now = At(p, 0.3);
  const auto ahead = At(p, 0.3 + 2 * 0.07 / 0.2);  // gamma + 2 nu
  for (std::size_t i = 0; i + 2 < 16; ++i) EXPECT_NEAR(now[i + 2], ahead[i], 1e-12) << i;
  const RollingHelixParameters flat{.amplitude_rad = 0.8, .spatial_frequency_cycles_per_module = 0.0,
                                    .temporal_frequency_cycles_s = 1.0 / (2 * kPi)};
  ExpectAngles(At(flat, 1.3), At(RollingParameters{.amplitude_rad = 0.8, .temporal_frequency_rad_s = 1.0}, 1.3),
               1e-12);
}

// G5: base pipe crawling; the modified gait with its bending mode off is exactly the same.
TEST(GaitGeneratorTest, PipeCrawlG5AndBendOff) {
  ExpectAngles(At(PipeCrawlParameters{.amplitude_rad_per_SL = 5.6, .spatial_frequency_cycles_per_SL = 1.75}, 0.0),
               testing::kG5PipeCrawl, 1e-6);
  PipeCrawlBendParameters off;
  off.bending_mode_on = false;
  off.bend_location_SL = 0.5;  // the taper would act here (G8) if the mode were on
  off.bend_amplitude_rad_per_SL = 0.0;
  EXPECT_EQ(At(off, 0.7), At(PipeCrawlParameters{}, 0.7));
  ExpectAngles(At(off, 0.0), testing::kG5PipeCrawl, 1e-6);
}

// G6: the bend centred on lateral joint 5 (mu = 4/15), phi = 0, pi, pi/2; G8: the taper with
// A_kappa = 0 is not the bend-off gait.
TEST(GaitGeneratorTest, PipeBendG6G8) {
  PipeCrawlBendParameters p{.amplitude_rad_per_SL = 5.6, .spatial_frequency_cycles_per_SL = 1.75,
                            .bending_mode_on = true, .bend_amplitude_rad_per_SL = 8.0, .bend_direction_rad = 0.0,
                            .bend_location_SL = 4.0 / 15.0, .bend_width_SL = 0.1};
  const auto left = At(p, 0.0);
  ExpectAngles(left,
               testing::kG6BendLeft,
               1e-6);
  EXPECT_NEAR(left[4], 0.5, 1e-15);  // d_l A_kappa, the taper is 0 at the centre
  p.bend_direction_rad = kPi;
  const auto right = At(p, 0.0);
  ExpectAngles(right,
               testing::kG6BendRight,
               1e-6);
  p.bend_direction_rad = kPi / 2;
  const auto dorsal = At(p, 0.0);
  EXPECT_NEAR(dorsal[4], 0.0, 1e-15);
  EXPECT_NEAR(dorsal[3], testing::kG6BendDorsalJoint3, 1e-6);
  EXPECT_NEAR(dorsal[5], testing::kG6BendDorsalJoint5, 1e-6);
  for (std::size_t i = 12; i < 16; ++i) {
    EXPECT_NEAR(left[i], right[i], 1e-5);
    EXPECT_NEAR(left[i], dorsal[i], 1e-5);
  }
  PipeCrawlBendParameters g8 = p;
  g8.bend_amplitude_rad_per_SL = 0.0;
  g8.bend_location_SL = 0.5;
  const auto tapered = At(g8, 0.0);
  EXPECT_NEAR(tapered[1], 0.235226, 1e-6);
  EXPECT_NEAR(tapered[7], 0.001964, 1e-6);
}

// Sidewinding: the serpenoid with delta = pi/4 (A.3.1), no offsets, shared frequencies.
TEST(GaitGeneratorTest, SidewindingPhaseShiftIsQuarterPi) {
  const SidewindingParameters p{.lateral_amplitude_rad = 0.5, .dorsal_amplitude_rad = 0.35,
                                .spatial_frequency_rad_per_module = 0.7, .temporal_frequency_rad_s = -1.3};
  for (double t : {0.0, 0.4, 2.9}) {
    const auto q = At(p, t);
    for (int i = 0; i < 16; ++i) {
      const double xi = -1.3 * t + 0.7 * (i + 1);
      EXPECT_NEAR(q[static_cast<std::size_t>(i)], i % 2 == 0 ? 0.5 * std::sin(xi) : 0.35 * std::sin(xi + kPi / 4),
                  1e-12);
    }
  }
}

// Slithering: a lateral travelling wave about the steering offset; dorsal joints straight.
TEST(GaitGeneratorTest, SlitheringIsLateralUndulation) {
  const SlitheringParameters p{.amplitude_rad = 0.6, .spatial_frequency_rad_per_module = 0.5,
                               .temporal_frequency_rad_s = 2.0, .steering_offset_rad = 0.15};
  for (double t : {0.0, 0.8, 3.3}) {
    const auto q = At(p, t);
    for (int i = 0; i < 16; ++i) {
      const double want = i % 2 == 0 ? 0.15 + 0.6 * std::sin(2.0 * t + 0.5 * (i + 1)) : 0.0;
      EXPECT_NEAR(q[static_cast<std::size_t>(i)], want, 1e-12);
    }
  }
  // Travelling wave: joint n + 2 repeats joint n one 2 nu / omega later.
  const auto now = At(p, 1.0);
  const auto later = At(p, 1.0 + 2 * 0.5 / 2.0);
  for (std::size_t i = 0; i + 2 < 16; i += 2) EXPECT_NEAR(now[i + 2], later[i], 1e-12);
}

// Turn-in-place: delta = pi/2, the dorsal spatial frequency 0.6 of the lateral one.
TEST(GaitGeneratorTest, TurnInPlace) {
  const TurnInPlaceParameters p;
  for (double t : {0.0, 0.3, 1.7}) {
    const auto q = At(p, t);
    for (int i = 0; i < 16; ++i) {
      const double n = i + 1;
      const double lat = 0.26 * std::sin(2 * kPi * t + kPi / 6 * n);
      const double dor = 0.26 * std::sin(2 * kPi * t + 0.6 * kPi / 6 * n + kPi / 2);
      EXPECT_NEAR(q[static_cast<std::size_t>(i)], i % 2 == 0 ? lat : dor, 1e-12);
    }
  }
}

// The head joint dorsal instead of lateral swaps the roles.
TEST(GaitGeneratorTest, HeadJointDorsal) {
  auto o = Exact();
  o.head_joint_lateral = false;
  const auto q = At(SlitheringParameters{}, 0.4, o);
  for (std::size_t i = 0; i < 16; i += 2) EXPECT_EQ(q[i], 0.0);
  EXPECT_NE(q[1], 0.0);
}

// A frequency change never jumps the phase: the phase integrates the frequency.
TEST(GaitGeneratorTest, FrequencyChangeKeepsPhaseContinuous) {
  GaitGenerator gen(Exact(), RollingParameters{.amplitude_rad = 0.8, .temporal_frequency_rad_s = 1.0});
  std::vector<double> q(16), last(16);
  for (int k = 0; k < 100; ++k) gen.Evaluate(0.01, q);
  last = q;
  gen.SetGait(RollingParameters{.amplitude_rad = 0.8, .temporal_frequency_rad_s = 3.0});
  gen.Evaluate(0.01, q);
  for (std::size_t i = 0; i < 16; ++i) EXPECT_LE(std::abs(q[i] - last[i]), 0.8 * 3.0 * 0.01 + 1e-12);
  EXPECT_NEAR(gen.state().phase, 1.0 + 0.03, 1e-12);
}

// ---- Transitions and limits ----

constexpr double kDt = 0.01;

struct StepStats {
  double max_step = 0;  // largest joint change between ticks
  int velocity_limited = 0;
  int angle_limited = 0;
};

void Step(GaitGenerator& gen, std::vector<double>& q, StepStats& run, int ticks) {
  std::vector<double> prev(gen.last_command_rad().begin(), gen.last_command_rad().end());
  for (int k = 0; k < ticks; ++k) {
    const auto r = gen.Evaluate(kDt, q);
    ASSERT_TRUE(r.status == GaitStatus::kOk || r.status == GaitStatus::kLimited);
    for (std::size_t i = 0; i < q.size(); ++i) run.max_step = std::max(run.max_step, std::abs(q[i] - prev[i]));
    run.velocity_limited += r.velocity_limited_joints;
    run.angle_limited += r.angle_limited_joints;
    prev = q;
  }
}

// The fastest joint of each gait at its defaults, free running (no transition).
double GaitSpeed(GaitKind kind) {
  auto o = Exact();
  GaitGenerator gen(o, DefaultParameters(kind));
  std::vector<double> q(16);
  StepStats run;
  gen.Evaluate(0.0, q);
  Step(gen, q, run, 500);
  return run.max_step / kDt;
}

// Every ordered pair of gaits, switched mid-cycle: with the default limits no joint steps more
// than the velocity limit allows, and after the blend the command is the new gait's.
TEST(GaitTransitionTest, EveryPairMidCycleRespectsTheRateLimit) {
  const GaitGeneratorOptions o;  // defaults: 1 s blend, 3.456 rad/s
  const double limit_step = o.max_joint_velocity_rad_s * kDt * (1 + 1e-12);
  for (int a = 0; a < kGaitKindCount; ++a) {
    for (int b = 0; b < kGaitKindCount; ++b) {
      if (a == b) continue;
      const auto ka = static_cast<GaitKind>(a), kb = static_cast<GaitKind>(b);
      GaitGenerator gen(o, DefaultParameters(ka));
      std::vector<double> q(16);
      StepStats run;
      Step(gen, q, run, 137);  // 1.37 s: mid-cycle for every gait
      gen.SetGait(DefaultParameters(kb));
      Step(gen, q, run, 300);
      EXPECT_LE(run.max_step, limit_step) << ToString(ka) << " -> " << ToString(kb);
      EXPECT_EQ(run.angle_limited, 0);
      // 3 s after the switch the blend is over and the limiter has let go: the new gait itself.
      GaitGenerator ref(Exact(), DefaultParameters(kb));
      std::vector<double> want(16);
      for (int k = 0; k < 300; ++k) ref.Evaluate(kDt, want);
      ExpectAngles(q, want, 1e-9);
      EXPECT_FALSE(gen.Evaluate(0.0, q).blending);
    }
  }
}

// The blend, not the velocity limit, is what keeps the switch smooth: with the limit off, every
// step stays within (fastest gait + the blend's steepest slope 1.5 |offset| / T) dt, where the
// offset is at most the joint range; with no blend the same switches step.
TEST(GaitTransitionTest, BlendAloneBoundsTheStep) {
  auto o = Exact();
  o.blend_time_s = 1.0;
  double fastest = 0;
  for (int k = 0; k < kGaitKindCount; ++k) fastest = std::max(fastest, GaitSpeed(static_cast<GaitKind>(k)));
  const double bound = (fastest + 1.5 * kPi / o.blend_time_s) * kDt;
  double largest_unblended = 0;
  for (int a = 0; a < kGaitKindCount; ++a) {
    for (int b = 0; b < kGaitKindCount; ++b) {
      if (a == b) continue;
      for (double blend : {1.0, 0.0}) {
        o.blend_time_s = blend;
        GaitGenerator gen(o, DefaultParameters(static_cast<GaitKind>(a)));
        std::vector<double> q(16);
        StepStats run;
        Step(gen, q, run, 137);
        gen.SetGait(DefaultParameters(static_cast<GaitKind>(b)));
        Step(gen, q, run, 150);
        if (blend > 0) {
          EXPECT_LE(run.max_step, bound) << a << " -> " << b;
          EXPECT_EQ(run.velocity_limited, 0);
        } else {
          largest_unblended = std::max(largest_unblended, run.max_step);
        }
      }
    }
  }
  EXPECT_GT(largest_unblended, 5 * bound);
}

// A switch in the middle of a blend, and another: continuous from wherever the command is.
TEST(GaitTransitionTest, SwitchDuringBlend) {
  GaitGeneratorOptions o;
  o.max_joint_velocity_rad_s = kInf;
  GaitGenerator gen(o, SidewindingParameters{});
  std::vector<double> q(16);
  StepStats run;
  Step(gen, q, run, 200);
  gen.SetGait(PoleClimbingParameters{});
  Step(gen, q, run, 30);
  EXPECT_TRUE(gen.Evaluate(0.0, q).blending);
  gen.SetGait(TurnInPlaceParameters{});
  Step(gen, q, run, 40);
  gen.SetGait(PipeCrawlBendParameters{.bending_mode_on = true, .bend_location_SL = 0.5});
  Step(gen, q, run, 200);
  EXPECT_LE(run.max_step, (2.0 + 1.5 * kPi) * kDt);
}

// Parameter changes within a gait are low-passed: a 1 rad amplitude step moves the joints at
// most |dA/dt| + A omega = 1 / tau + A omega rad/s.
TEST(GaitTransitionTest, ParameterChangeIsLowPassed) {
  auto o = Exact();
  o.parameter_time_constant_s = 0.5;
  GaitGenerator gen(o, SlitheringParameters{.amplitude_rad = 0.2});
  std::vector<double> q(16);
  StepStats run;
  Step(gen, q, run, 77);
  run = {};  // the start (no blend here) is not the change under test
  gen.SetGait(SlitheringParameters{.amplitude_rad = 1.2});
  Step(gen, q, run, 300);
  EXPECT_LE(run.max_step, (1.0 / 0.5 + 1.2 * 2.0) * kDt);
  EXPECT_NEAR(std::get<SlitheringParameters>(gen.state().current).amplitude_rad, 1.2, 1.0 * std::exp(-3.0 / 0.5) + 1e-12);
  // Without the low-pass the same change steps.
  o.parameter_time_constant_s = 0.0;
  GaitGenerator raw(o, SlitheringParameters{.amplitude_rad = 0.2});
  StepStats raw_run;
  Step(raw, q, raw_run, 77);
  raw_run = {};
  raw.SetGait(SlitheringParameters{.amplitude_rad = 1.2});
  Step(raw, q, raw_run, 1);
  EXPECT_GT(raw_run.max_step, 3 * (1.0 / 0.5 + 1.2 * 2.0) * kDt);
}

// Every numeric parameter of every gait changed from its minimum to its maximum mid-cycle,
// with the default options: never a step past the velocity limit.
TEST(GaitTransitionTest, EveryParameterChangeRespectsTheRateLimit) {
  const GaitGeneratorOptions o;
  const double limit_step = o.max_joint_velocity_rad_s * kDt * (1 + 1e-12);
  for (int k = 0; k < kGaitKindCount; ++k) {
    const auto kind = static_cast<GaitKind>(k);
    for (const auto& range : Ranges(kind)) {
      auto p = DefaultParameters(kind);
      if (kind == GaitKind::kPipeCrawlBend) SetParameter(p, "bending_mode_on", 1.0);
      SetParameter(p, range.name, std::max(range.min, -3.0));
      GaitGenerator gen(o, p);
      std::vector<double> q(16);
      StepStats run;
      Step(gen, q, run, 113);
      SetParameter(p, range.name, std::min(range.max, 3.0));
      gen.SetGait(p);
      Step(gen, q, run, 200);
      EXPECT_LE(run.max_step, limit_step) << ToString(kind) << "::" << range.name;
    }
  }
}

// Switching the bending mode on or off blends (the taper appears at once otherwise).
TEST(GaitTransitionTest, BendModeOnOffBlends) {
  auto o = Exact();
  o.blend_time_s = 1.0;
  PipeCrawlBendParameters p{.bending_mode_on = false, .bend_location_SL = 0.5};
  GaitGenerator gen(o, p);
  std::vector<double> q(16);
  StepStats run;
  Step(gen, q, run, 50);
  p.bending_mode_on = true;
  gen.SetGait(p);
  EXPECT_TRUE(gen.state().blend_pending);
  Step(gen, q, run, 150);
  p.bending_mode_on = false;
  gen.SetGait(p);
  Step(gen, q, run, 150);
  const double speed = 0.35 * 2 * kPi * 0.3 + 0.5 * 2 * kPi * 0.3;  // pipe helix + bend, generous
  EXPECT_LE(run.max_step, (speed + 1.5 * 1.0) * kDt);
  // Back off: the plain pipe gait, phase carried on.
  EXPECT_FALSE(gen.Evaluate(0.0, q).blending);
}

TEST(GaitLimitsTest, AngleClampIsReportedPerJoint) {
  auto o = Exact();
  const SlitheringParameters p{.amplitude_rad = 1.4, .spatial_frequency_rad_per_module = 0.5,
                               .temporal_frequency_rad_s = 2.0, .steering_offset_rad = 0.5};
  GaitGenerator gen(o, p);
  std::vector<double> q(16);
  const auto r = gen.Evaluate(0.3, q);
  EXPECT_EQ(r.status, GaitStatus::kLimited);
  int flagged = 0;
  for (int i = 0; i < 16; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const double raw = i % 2 == 0 ? 0.5 + 1.4 * std::sin(0.6 + 0.5 * (i + 1)) : 0.0;
    if (std::abs(raw) > kPi / 2) {
      EXPECT_EQ(r.joint_flags[k], kJointAngleLimited) << i;
      EXPECT_EQ(q[k], std::copysign(kPi / 2, raw));
      ++flagged;
    } else {
      EXPECT_EQ(r.joint_flags[k], kJointNotLimited) << i;
      EXPECT_NEAR(q[k], raw, 1e-12);
    }
  }
  EXPECT_GT(flagged, 0);
  EXPECT_EQ(r.angle_limited_joints, flagged);
  EXPECT_EQ(r.velocity_limited_joints, 0);
}

TEST(GaitLimitsTest, VelocityClampIsReportedPerJoint) {
  auto o = Exact();
  o.max_joint_velocity_rad_s = 2.0;
  GaitGenerator gen(o, SerpenoidParameters{});  // straight
  std::vector<double> q(16);
  gen.Evaluate(0.0, q);
  gen.SetGait(RollingParameters{.amplitude_rad = 0.8, .temporal_frequency_rad_s = 0.0});  // laterals 0, dorsals 0.8
  const auto r = gen.Evaluate(0.01, q);
  EXPECT_EQ(r.status, GaitStatus::kLimited);
  EXPECT_EQ(r.velocity_limited_joints, 8);
  for (std::size_t i = 0; i < 16; ++i) {
    EXPECT_EQ(r.joint_flags[i], i % 2 == 0 ? kJointNotLimited : kJointVelocityLimited) << i;
    EXPECT_NEAR(q[i], i % 2 == 0 ? 0.0 : 0.02, 1e-15);
  }
  // It reaches the gait at the limited speed: 0.8 / 2 rad/s = 0.4 s, 40 ticks (the last one
  // limited or not by rounding).
  int limited = 1;
  for (int k = 0; k < 45; ++k) limited += gen.Evaluate(0.01, q).status == GaitStatus::kLimited ? 1 : 0;
  EXPECT_GE(limited, 39);
  EXPECT_LE(limited, 40);
  EXPECT_NEAR(q[1], 0.8, 1e-12);
  EXPECT_EQ(gen.Evaluate(0.01, q).status, GaitStatus::kOk);
}

TEST(GaitLimitsTest, ResetBlendsFromTheActualPose) {
  GaitGeneratorOptions o;
  GaitGenerator gen(o, PipeCrawlParameters{});
  std::vector<double> pose(16, 0.3), q(16);
  pose[3] = 2.0;  // outside the joint range: taken as the limit
  gen.Reset(pose);
  EXPECT_EQ(gen.last_command_rad()[3], kPi / 2);
  gen.Evaluate(kDt, q);
  // The first command after the reset is next to the pose (the blend's first step is tiny).
  for (std::size_t i = 0; i < 16; ++i) EXPECT_LE(std::abs(q[i] - (i == 3 ? kPi / 2 : 0.3)), 0.01) << i;
  EXPECT_THROW(gen.Reset(std::vector<double>(15, 0.0)), std::invalid_argument);
  pose[2] = std::nan("");
  EXPECT_THROW(gen.Reset(pose), std::invalid_argument);
}

TEST(GaitLimitsTest, BadTicksAreReportedNotThrown) {
  GaitGenerator gen(GaitGeneratorOptions{}, SidewindingParameters{});
  std::vector<double> q(16), held(16);
  for (int k = 0; k < 50; ++k) gen.Evaluate(kDt, q);
  held = q;
  for (double dt : {-0.01, std::nan(""), kInf, 0.6}) {
    std::fill(q.begin(), q.end(), 9.0);
    EXPECT_EQ(gen.Evaluate(dt, q).status, GaitStatus::kBadTimeStep) << dt;
    EXPECT_EQ(q, held);
  }
  gen.SetGait(RollingParameters{});  // the blend starts on the next good tick, and is reported
  EXPECT_TRUE(gen.Evaluate(-1.0, q).blending);
  EXPECT_EQ(q, held);
  std::vector<double> small(15, 9.0);
  EXPECT_EQ(gen.Evaluate(kDt, small).status, GaitStatus::kWrongSize);
  EXPECT_EQ(small, std::vector<double>(15, 9.0));
  EXPECT_EQ(ToString(GaitStatus::kBadTimeStep), "bad_time_step");
}

TEST(GaitLimitsTest, BadSetGaitThrowsAndKeepsTheGait) {
  GaitGenerator gen(GaitGeneratorOptions{}, RollingParameters{});
  try {
    gen.SetGait(SidewindingParameters{.temporal_frequency_rad_s = 100.0});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("SidewindingParameters::temporal_frequency_rad_s = 100"), std::string::npos);
  }
  EXPECT_EQ(gen.kind(), GaitKind::kRolling);
  EXPECT_THROW(GaitGenerator(GaitGeneratorOptions{}, PipeCrawlParameters{.amplitude_rad_per_SL = -1}),
               std::invalid_argument);
}

TEST(GaitLimitsTest, BadOptionsNameTheOption) {
  const auto message = [](GaitGeneratorOptions o) {
    try {
      GaitGenerator g(o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  GaitGeneratorOptions o;
  o.joint_count = 1;
  EXPECT_NE(message(o).find("GaitGeneratorOptions::joint_count = 1"), std::string::npos);
  o = {};
  o.joint_count = 65;
  EXPECT_NE(message(o).find("joint_count = 65 is outside the valid range [2, 64]"), std::string::npos);
  o = {};
  o.blend_time_s = -1;
  EXPECT_NE(message(o).find("blend_time_s = -1"), std::string::npos);
  o = {};
  o.parameter_time_constant_s = std::nan("");
  EXPECT_NE(message(o).find("parameter_time_constant_s"), std::string::npos);
  o = {};
  o.max_joint_angle_rad = -2.0;
  EXPECT_NE(message(o).find("max_joint_angle_rad = -2"), std::string::npos);
  o = {};
  o.max_joint_velocity_rad_s = 0.0;
  EXPECT_NE(message(o).find("max_joint_velocity_rad_s = 0"), std::string::npos);
  o = {};
  o.max_time_step_s = 0.0;
  EXPECT_NE(message(o).find("max_time_step_s = 0"), std::string::npos);
}

// Evaluate() and SetGait() (valid parameters) never allocate, for every gait, across
// switches, parameter changes, blends, clamps and bad ticks.
TEST(GaitRealTimeTest, NoAllocation) {
  for (int joints : {16, 32, 64}) {
    GaitGeneratorOptions o;
    o.joint_count = joints;
    GaitGenerator gen(o);
    std::vector<double> q(static_cast<std::size_t>(joints));
    std::vector<GaitParameters> gaits;
    for (int k = 0; k < kGaitKindCount; ++k) gaits.push_back(DefaultParameters(static_cast<GaitKind>(k)));
    gaits.push_back(PipeCrawlBendParameters{.bending_mode_on = true, .bend_location_SL = 0.4});
    gaits.push_back(SlitheringParameters{.amplitude_rad = 1.5, .steering_offset_rad = 1.0});  // clamps
    testing::LimitMalloc guard;
    for (const auto& g : gaits) {
      gen.SetGait(g);
      for (int k = 0; k < 60; ++k) gen.Evaluate(kDt, q);
    }
    gen.Evaluate(std::nan(""), q);
    gen.Evaluate(kDt, std::span<double>(q).first(1));
    EXPECT_EQ(guard.allocations(), 0) << joints;
  }
}

}  // namespace
}  // namespace snake::gaits
