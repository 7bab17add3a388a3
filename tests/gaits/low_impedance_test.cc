// The low-impedance motion controllers on their own (spec thesis_sea_control.md 10 and test cases
// T32-T39 of 12.7), their option errors, and that their cycles do not allocate. The closed-loop
// behaviour against the emulator is in low_impedance_closed_loop_test.cc.
#include "snake/gaits/low_impedance.h"

#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "snake/testing/limit_malloc.h"

namespace snake::gaits {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Spec 12.7's T32-T35 setup: x-joints 1, 3, 5 and y-joints 2, 4, 6 (0-based 0, 2, 4 / 1, 3, 5).
const std::vector<double> kT32Angles{0.2, 0.4, -0.1, 0.3, 0.5, -0.2};

RollInShapeOptions T32Options(double nu, double end_weight) {
  RollInShapeOptions o;
  o.joint_count = 6;
  o.nu_Nm_rad = nu;
  o.taper.end_weight = end_weight;
  return o;
}

std::vector<JointSetpoint> Setpoints(const RollInShape& dut, const std::vector<double>& angles) {
  std::vector<JointSetpoint> out(angles.size());
  EXPECT_EQ(dut.Update(angles, out), LowImpedanceStatus::kOk);
  return out;
}

// The spec's values are given to 4-5 decimals; the formulas are exact, so 1e-4 / 1e-5 is the
// rounding of the spec's printed numbers and 1e-12 the arithmetic.
TEST(RollInShapeTest, T32WithoutTaper) {
  const RollInShape dut(T32Options(2.0, 1.0));
  const std::vector<JointSetpoint> out = Setpoints(dut, kT32Angles);
  const double expected[] = {-0.8, 0.1, -0.7, 0.4, -0.1, 1.0};
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_NEAR(out[i].torque_Nm, expected[i], 1e-12) << "joint " << i + 1;
    EXPECT_TRUE(dut.IsLateral(static_cast<int>(i)) == (i % 2 == 0));
  }
}

TEST(RollInShapeTest, T33TaperSignAndNoPosition) {
  const RollInShape dut(T32Options(2.0, 2.0 / 3.0));
  const std::vector<JointSetpoint> out = Setpoints(dut, kT32Angles);
  const double expected[] = {-0.53333, 0.1, -0.7, 0.4, -0.1, 0.66667};
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_NEAR(out[i].torque_Nm, expected[i], 1e-5) << "joint " << i + 1;
    EXPECT_EQ(out[i].velocity_rad_s, 0.0) << "damping: velocity 0 everywhere";
    EXPECT_FALSE(out[i].has_position) << "no position field";
  }
  const std::vector<JointSetpoint> reversed = Setpoints(RollInShape(T32Options(-2.0, 2.0 / 3.0)), kT32Angles);
  for (size_t i = 0; i < 6; ++i) EXPECT_EQ(reversed[i].torque_Nm, -out[i].torque_Nm) << "joint " << i + 1;
}

TEST(RollInShapeTest, LinearTaperAndDorsalHead) {
  // Taper over 3 joints: 2/3, 7/9, 8/9, then 1 (reading A17's linear option).
  RollInShapeOptions o;
  o.joint_count = 8;
  o.taper.joints = 3;
  const RollInShape dut(o);
  const double w[] = {2.0 / 3, 7.0 / 9, 8.0 / 9, 1, 1, 8.0 / 9, 7.0 / 9, 2.0 / 3};
  for (size_t i = 0; i < 8; ++i) EXPECT_NEAR(dut.Weight(static_cast<int>(i)), w[i], 1e-12) << i;
  // A dorsal head swaps every joint's role (and so every torque's sign for the same angles).
  RollInShapeOptions a = T32Options(2.0, 1.0), b = a;
  b.head_joint_lateral = false;
  const std::vector<JointSetpoint> x = Setpoints(RollInShape(a), kT32Angles);
  const std::vector<JointSetpoint> y = Setpoints(RollInShape(b), kT32Angles);
  for (size_t i = 0; i < 6; ++i) EXPECT_EQ(y[i].torque_Nm, -x[i].torque_Nm);
}

TEST(RollInShapeTest, T34Orthogonality) {
  // The 2-DOF equivalent (a, b): torque (-nu b, nu a).
  std::mt19937 rng(34);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  RollInShapeOptions o;
  o.joint_count = 2;
  o.taper.end_weight = 1;
  o.nu_Nm_rad = 1.7;
  const RollInShape dut(o);
  for (int k = 0; k < 1000; ++k) {
    // Two joints (x then y): each one's orthogonal angle is the other's.
    const std::vector<double> ab{u(rng), u(rng)};
    const std::vector<JointSetpoint> t = Setpoints(dut, ab);
    EXPECT_NEAR(t[0].torque_Nm * ab[0] + t[1].torque_Nm * ab[1], 0, 1e-12);
    EXPECT_NEAR(std::hypot(t[0].torque_Nm, t[1].torque_Nm), 1.7 * std::hypot(ab[0], ab[1]), 1e-12);
  }
}

TEST(RollInShapeTest, ClampAndBadInputs) {
  RollInShapeOptions o = T32Options(20.0, 1.0);
  o.max_torque_Nm = 5;
  const RollInShape dut(o);
  std::vector<JointSetpoint> out(6);
  EXPECT_EQ(dut.Update(kT32Angles, out), LowImpedanceStatus::kLimited);
  EXPECT_EQ(out[5].torque_Nm, 5.0);   // 20 x 0.5 = 10, clamped
  EXPECT_EQ(out[0].torque_Nm, -5.0);  // -20 x 0.4
  EXPECT_NEAR(out[1].torque_Nm, 1.0, 1e-12);
  std::vector<JointSetpoint> short_out(5, JointSetpoint{9, 9, true, 9});
  EXPECT_EQ(dut.Update(kT32Angles, short_out), LowImpedanceStatus::kWrongSize);
  EXPECT_EQ(short_out[0].torque_Nm, 9.0) << "nothing written";
  std::vector<double> bad = kT32Angles;
  bad[3] = kNaN;
  EXPECT_EQ(dut.Update(bad, out), LowImpedanceStatus::kNonFinite);
  for (const JointSetpoint& s : out) {
    EXPECT_EQ(s.torque_Nm, 0.0);
    EXPECT_EQ(s.velocity_rad_s, 0.0);
    EXPECT_FALSE(s.has_position);
  }
}

// T35's setup: x-joints 1, 3, 5, 7 = [0, 0.2, 0.6, 0.6]; the y-joints have other values, which
// the x-joints' derivatives must not see.
const std::vector<double> kT35Angles{0.0, 0.3, 0.2, -0.1, 0.6, 0.2, 0.6, 0.5};

SlidingOptions T35Options(double lambda, bool head_drive) {
  SlidingOptions o;
  o.joint_count = 8;
  o.lambda = lambda;
  o.head_drive = head_drive;
  return o;
}

std::vector<JointSetpoint> Setpoints(const Sliding& dut, double t, const std::vector<double>& angles) {
  std::vector<JointSetpoint> out(angles.size());
  EXPECT_EQ(dut.Update(t, angles, out), LowImpedanceStatus::kOk);
  return out;
}

TEST(SlidingTest, T35SquareRootLaw) {
  const Sliding dut(T35Options(1.0, true));
  EXPECT_NEAR(dut.Derivative(kT35Angles, 0), 0.1, 1e-12);  // one-sided
  EXPECT_NEAR(dut.Derivative(kT35Angles, 2), 0.15, 1e-12);
  EXPECT_NEAR(dut.Derivative(kT35Angles, 4), 0.1, 1e-12);
  EXPECT_NEAR(dut.Derivative(kT35Angles, 6), 0.0, 1e-12);  // one-sided
  const std::vector<JointSetpoint> out = Setpoints(dut, 0.3, kT35Angles);
  EXPECT_NEAR(out[2].torque_Nm, 0.38730, 1e-5);
  EXPECT_NEAR(out[4].torque_Nm, 0.31623, 1e-5);
  EXPECT_NEAR(out[6].torque_Nm, 0.0, 1e-12);
  EXPECT_NEAR(out[0].torque_Nm, dut.HeadTorque(0.3), 1e-12) << "the head drive overrides";
  for (const JointSetpoint& s : out) {
    EXPECT_EQ(s.velocity_rad_s, 0.0);
    EXPECT_FALSE(s.has_position);
  }
  const std::vector<JointSetpoint> no_head = Setpoints(Sliding(T35Options(1.0, false)), 0.3, kT35Angles);
  EXPECT_NEAR(no_head[0].torque_Nm, 0.21082, 1e-5) << "0.31623 x taper 2/3";
  EXPECT_NEAR(dut.Law(-0.25), -0.5, 1e-12);
  const Sliding flipped(T35Options(-1.0, false));
  EXPECT_NEAR(flipped.Law(-0.25), 0.5, 1e-12);
  const std::vector<JointSetpoint> f = Setpoints(flipped, 0.3, kT35Angles);
  for (size_t i = 0; i < 8; ++i) EXPECT_EQ(f[i].torque_Nm, -no_head[i].torque_Nm) << i;
  EXPECT_EQ(dut.Law(0.0), 0.0) << "sign(0) = 0";
}

TEST(SlidingTest, T36LinearLaw) {
  SlidingOptions o = T35Options(1.0, true);
  o.law = SlidingLaw::kLinear;
  const std::vector<JointSetpoint> out = Setpoints(Sliding(o), 0.3, kT35Angles);
  EXPECT_NEAR(out[2].torque_Nm, 0.15, 1e-12);
  EXPECT_NEAR(out[4].torque_Nm, 0.1, 1e-12);
}

TEST(SlidingTest, MetreUnitAndSingleSameTypeJoint) {
  SlidingOptions o = T35Options(1.0, false);
  o.unit = BackboneUnit::kMetre;
  o.module_length_m = 0.064;
  const Sliding dut(o);
  EXPECT_NEAR(dut.Derivative(kT35Angles, 2), 0.15 / 0.064, 1e-12);
  EXPECT_NEAR(Setpoints(dut, 0, kT35Angles)[2].torque_Nm, std::sqrt(0.15 / 0.064), 1e-12);
  // Three joints: joint 1 (y) has no other y-joint, so theta' = 0.
  SlidingOptions three = T35Options(1.0, false);
  three.joint_count = 3;
  const Sliding d3(three);
  EXPECT_EQ(d3.Derivative(std::vector<double>{0.1, 0.7, -0.4}, 1), 0.0);
}

TEST(SlidingTest, T37HeadOscillation) {
  SlidingOptions o = T35Options(1.0, true);
  o.head_amplitude_Nm = 1.0;
  o.head_frequency_rad_s = 2 * kPi * 0.5;
  const Sliding dut(o);
  EXPECT_NEAR(dut.HeadTorque(0.5), 1.0, 1e-9);
  EXPECT_NEAR(dut.HeadTorque(1.0), 0.0, 1e-9);
  EXPECT_NEAR(Setpoints(dut, 0.5, kT35Angles)[0].torque_Nm, 1.0, 1e-9) << "not tapered";
}

TEST(SlidingTest, BadInputs) {
  const Sliding dut(T35Options(1.0, true));
  std::vector<JointSetpoint> out(8);
  EXPECT_EQ(dut.Update(kNaN, kT35Angles, out), LowImpedanceStatus::kNonFinite);
  for (const JointSetpoint& s : out) EXPECT_EQ(s.torque_Nm, 0.0);
  std::vector<JointSetpoint> wrong(7);
  EXPECT_EQ(dut.Update(0, kT35Angles, wrong), LowImpedanceStatus::kWrongSize);
  SlidingOptions big = T35Options(100.0, false);
  std::vector<JointSetpoint> o2(8);
  EXPECT_EQ(Sliding(big).Update(0, kT35Angles, o2), LowImpedanceStatus::kLimited);
  EXPECT_EQ(o2[2].torque_Nm, 7.0);
}

TEST(SmoothZeroLagTest, T38MatlabSpan5) {
  const std::vector<double> x{0, 0, 0, 0, 10, 0, 0, 0, 0};
  std::vector<double> y(x.size());
  SmoothZeroLag(x, {5, SmoothingEnds::kShrinking}, y);
  const double expected[] = {0, 0, 2, 2, 2, 2, 2, 0, 0};
  for (size_t k = 0; k < x.size(); ++k) EXPECT_NEAR(y[k], expected[k], 1e-12) << k;
  // The endpoint rule: y(1) = x1, y(2) = mean(x1..x3).
  const std::vector<double> r{3, 5, 10, 1, 2, 8, 4};
  std::vector<double> s(r.size());
  SmoothZeroLag(r, {5, SmoothingEnds::kShrinking}, s);
  EXPECT_NEAR(s[0], 3, 1e-12);
  EXPECT_NEAR(s[1], 6, 1e-12);
  EXPECT_NEAR(s[3], (5 + 10 + 1 + 2 + 8) / 5.0, 1e-12);
  EXPECT_NEAR(s[5], (2 + 8 + 4) / 3.0, 1e-12);
  EXPECT_NEAR(s[6], 4, 1e-12);
  // Span 1 is the identity.
  SmoothZeroLag(r, {1, SmoothingEnds::kShrinking}, s);
  EXPECT_EQ(s, r);
}

TEST(SmoothZeroLagTest, T38CircularSinusoidHasZeroPhase) {
  const double gain = (1 + 2 * std::cos(2 * kPi / 20) + 2 * std::cos(4 * kPi / 20)) / 5;
  EXPECT_NEAR(gain, 0.904029, 1e-6);
  for (double phase : {0.0, 0.7, 2.1}) {
    std::vector<double> x(20), y(20);
    for (size_t k = 0; k < 20; ++k) x[k] = std::sin(2 * kPi * static_cast<double>(k) / 20 + phase);
    SmoothZeroLag(x, {5, SmoothingEnds::kCircular}, y);
    // y = gain x sample by sample: the same phase; 1e-12 is the running sum's rounding.
    for (size_t k = 0; k < 20; ++k) EXPECT_NEAR(y[k], gain * x[k], 1e-12) << k;
  }
}

TEST(SmoothZeroLagTest, CircularMatchesTheWrappedMeanForEverySpan) {
  // Against the definition y_k = mean(x_{(k + d) mod n}, |d| <= h), every odd span up to n.
  std::mt19937 rng(38);
  std::uniform_real_distribution<double> u(-2, 2);
  for (int n = 1; n <= 9; ++n) {
    std::vector<double> x(static_cast<size_t>(n)), y(x.size());
    for (double& v : x) v = u(rng);
    for (int span = 1; span <= n; span += 2) {
      SmoothZeroLag(x, {span, SmoothingEnds::kCircular}, y);
      const int h = span / 2;
      for (int k = 0; k < n; ++k) {
        double sum = 0;
        for (int d = -h; d <= h; ++d) sum += x[static_cast<size_t>(((k + d) % n + n) % n)];
        EXPECT_NEAR(y[static_cast<size_t>(k)], sum / span, 1e-12) << "n " << n << " span " << span << " k " << k;
      }
    }
  }
}

TEST(SmoothZeroLagTest, BadOptions) {
  std::vector<double> x(4, 1.0), y(4);
  try {
    SmoothZeroLag(x, {4, SmoothingEnds::kShrinking}, y);
    ADD_FAILURE() << "even span accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("span_samples = 4"), std::string::npos) << e.what();
  }
  EXPECT_THROW(SmoothZeroLag(x, {0, SmoothingEnds::kShrinking}, y), std::invalid_argument);
  EXPECT_THROW(SmoothZeroLag(x, {5, SmoothingEnds::kCircular}, y), std::invalid_argument);  // 5 > 4
  std::vector<double> y3(3);
  EXPECT_THROW(SmoothZeroLag(x, {3, SmoothingEnds::kShrinking}, y3), std::invalid_argument);
  EXPECT_THROW(SmoothZeroLag(x, {3, static_cast<SmoothingEnds>(7)}, y), std::invalid_argument);
}

GaitRecorderOptions SmallRecorder() {
  GaitRecorderOptions o;
  o.joint_count = 2;
  o.sample_rate_Hz = 100;
  o.cycle_period_s = 0.05;  // 5 samples
  o.cycles = 2;
  o.settle_s = 0.02;        // 2 samples
  return o;
}

TEST(GaitRecorderTest, SettlesThenRecordsWholeCycles) {
  GaitRecorder dut(SmallRecorder());
  EXPECT_EQ(dut.samples_per_cycle(), 5);
  EXPECT_EQ(dut.recording().samples, 10);
  std::vector<RecordStatus> statuses;
  for (int k = 0; k < 13; ++k) {
    const double a[] = {0.1 * k, -0.1 * k}, w[] = {1.0 * k, 2.0 * k}, t[] = {0.01 * k, 0.02 * k};
    statuses.push_back(dut.Record(a, w, t));
  }
  EXPECT_EQ(statuses[0], RecordStatus::kSettling);
  EXPECT_EQ(statuses[1], RecordStatus::kSettling);
  for (size_t k = 2; k < 12; ++k) EXPECT_EQ(statuses[k], RecordStatus::kRecorded) << k;
  EXPECT_EQ(statuses[12], RecordStatus::kComplete);
  EXPECT_TRUE(dut.complete());
  const GaitRecording& r = dut.recording();
  EXPECT_NEAR(r.at(r.angle_rad, 0, 0), 0.2, 1e-12) << "first sample after settling";
  EXPECT_NEAR(r.at(r.velocity_rad_s, 1, 9), 22.0, 1e-12);
  EXPECT_NEAR(r.at(r.torque_Nm, 0, 9), 0.11, 1e-12);
  const double ok[] = {0, 0}, bad[] = {kNaN, 0}, one[] = {0};
  GaitRecorder again(SmallRecorder());
  EXPECT_EQ(again.Record(bad, ok, ok), RecordStatus::kNonFinite);
  EXPECT_EQ(again.Record(one, ok, ok), RecordStatus::kWrongSize);
}

// A recording where every joint holds constant (theta, omega, tau): smoothing leaves it as it is.
GaitRecording Constant(int joints, int samples, double a, double w, double t) {
  GaitRecording r;
  r.joint_count = joints;
  r.samples = samples;
  r.angle_rad.assign(static_cast<size_t>(joints * samples), a);
  r.velocity_rad_s.assign(r.angle_rad.size(), w);
  r.torque_Nm.assign(r.angle_rad.size(), t);
  return r;
}

TEST(EmpiricalGaitPlayerTest, T39PlaybackWiring) {
  // theta_rec = 0.3, omega_s = 1.2, tau_s = 0.8; measured theta = 0.1, omega = 1.0; gains 1, 0.5.
  EmpiricalPlaybackOptions o;
  o.module_gains = {1.0, 0.5};
  const EmpiricalGaitPlayer dut(Constant(3, 10, 0.3, 1.2, 0.8), o);
  std::vector<JointSetpoint> out(3);
  EXPECT_EQ(dut.Update(0.037, out), LowImpedanceStatus::kOk);
  for (const JointSetpoint& s : out) {
    EXPECT_TRUE(s.has_position);
    EXPECT_NEAR(s.position_rad, 0.3, 1e-12);
    EXPECT_NEAR(s.velocity_rad_s, 1.2, 1e-12);
    EXPECT_NEAR(s.torque_Nm, 0.8, 1e-12);
    EXPECT_NEAR(ModuleTorqueReference(s, dut.module_gains(), 0.1, 1.0), 1.10, 1e-12);
  }
  // Without a position field the position loop contributes nothing.
  EXPECT_NEAR(ModuleTorqueReference({0.8, 1.2, false, 0.3}, {1.0, 0.5}, 0.1, 1.0), 0.9, 1e-12);
}

TEST(EmpiricalGaitPlayerTest, SmoothsVelocityAndTorqueOnlyAndInterpolates) {
  GaitRecording r = Constant(1, 8, 0, 0, 0);
  for (size_t k = 0; k < 8; ++k) {
    r.angle_rad[k] = k == 3 ? 5.0 : 0.1 * static_cast<double>(k);
    r.velocity_rad_s[k] = k == 3 ? 3.0 : 0.0;
    r.torque_Nm[k] = k == 3 ? 6.0 : 0.0;
  }
  EmpiricalPlaybackOptions o;
  o.smoothing = {3, SmoothingEnds::kCircular};
  const EmpiricalGaitPlayer dut(r, o);
  const GaitRecording& s = dut.smoothed();
  EXPECT_EQ(s.angle_rad, r.angle_rad) << "positions play as recorded";
  EXPECT_NEAR(s.velocity_rad_s[2], 1.0, 1e-12);
  EXPECT_NEAR(s.torque_Nm[4], 2.0, 1e-12);
  EXPECT_NEAR(s.torque_Nm[0], 0.0, 1e-12);
  std::vector<JointSetpoint> out(1);
  // t = 0.025 s is sample 2.5 at 100 Hz: halfway between samples 2 and 3.
  dut.Update(0.025, out);
  EXPECT_NEAR(out[0].position_rad, 0.5 * (0.2 + 5.0), 1e-9);
  EXPECT_NEAR(out[0].torque_Nm, 0.5 * (2.0 + 2.0), 1e-9);
  // Looping: t = duration + 0.025 is the same point; between the last and first sample it wraps.
  EXPECT_NEAR(dut.duration_s(), 0.08, 1e-12);
  dut.Update(0.08 + 0.025, out);
  EXPECT_NEAR(out[0].position_rad, 2.6, 1e-9);
  dut.Update(0.075, out);
  EXPECT_NEAR(out[0].position_rad, 0.5 * (0.7 + 0.0), 1e-9);
  // Not looping: the last sample is held and reported.
  o.loop = false;
  const EmpiricalGaitPlayer once(r, o);
  EXPECT_EQ(once.Update(0.2, out), LowImpedanceStatus::kFinished);
  EXPECT_NEAR(out[0].position_rad, 0.7, 1e-12);
  EXPECT_EQ(once.Update(-1, out), LowImpedanceStatus::kNonFinite);
  EXPECT_FALSE(out[0].has_position);
  std::vector<JointSetpoint> two(2);
  EXPECT_EQ(once.Update(0, two), LowImpedanceStatus::kWrongSize);
}

// Every bad option is named with its value.
void ExpectNamed(const std::function<void()>& make, const std::string& needle) {
  try {
    make();
    ADD_FAILURE() << "accepted: " << needle;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

// Constructs a Dut from default Options after `change`.
template <typename Dut, typename Options, typename Change>
std::function<void()> Constructs(Change change) {
  return [change] {
    Options o;
    change(o);
    const Dut dut(o);
  };
}

TEST(LowImpedanceOptionsTest, BadOptionsAreNamed) {
  const auto roll = [](auto change) { return Constructs<RollInShape, RollInShapeOptions>(change); };
  ExpectNamed(roll([](RollInShapeOptions& o) { o.joint_count = 1; }), "RollInShapeOptions::joint_count = 1");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.joint_count = 65; }), "joint_count = 65");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.nu_Nm_rad = 0; }), "nu_Nm_rad = 0");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.nu_Nm_rad = kNaN; }), "nu_Nm_rad = nan");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.taper.end_weight = 1.5; }), "taper.end_weight = 1.5");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.taper.joints = 0; }), "taper.joints = 0");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.max_torque_Nm = 0; }), "max_torque_Nm = 0");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.max_torque_Nm = 13; }), "(0, 12] N*m");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.module_gains.velocity_Nms_rad = -0.1; }),
              "module_gains.velocity_Nms_rad = -0.1");
  ExpectNamed(roll([](RollInShapeOptions& o) { o.module_gains.position_Nm_rad = kNaN; }),
              "module_gains.position_Nm_rad");

  const auto slide = [](auto change) { return Constructs<Sliding, SlidingOptions>(change); };
  ExpectNamed(slide([](SlidingOptions& o) { o.lambda = 0; }), "SlidingOptions::lambda = 0");
  ExpectNamed(slide([](SlidingOptions& o) { o.joint_count = 0; }), "SlidingOptions::joint_count = 0");
  ExpectNamed(slide([](SlidingOptions& o) { o.law = static_cast<SlidingLaw>(5); }), "law = 5");
  ExpectNamed(slide([](SlidingOptions& o) { o.unit = static_cast<BackboneUnit>(2); }), "unit = 2");
  ExpectNamed(slide([](SlidingOptions& o) { o.module_length_m = 0; }), "module_length_m = 0");
  ExpectNamed(slide([](SlidingOptions& o) { o.head_amplitude_Nm = 8; }), "head_amplitude_Nm = 8");
  ExpectNamed(slide([](SlidingOptions& o) { o.head_amplitude_Nm = -1; }), "head_amplitude_Nm = -1");
  ExpectNamed(slide([](SlidingOptions& o) {
                o.head_frequency_rad_s = std::numeric_limits<double>::infinity();
              }),
              "head_frequency_rad_s = inf");
  ExpectNamed(slide([](SlidingOptions& o) { o.taper.end_weight = -0.1; }), "taper.end_weight = -0.1");

  const auto rec = [](auto change) { return Constructs<GaitRecorder, GaitRecorderOptions>(change); };
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.joint_count = 0; }), "GaitRecorderOptions::joint_count = 0");
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.sample_rate_Hz = 0; }), "sample_rate_Hz = 0");
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.cycle_period_s = 1.234; }),
              "cycle_period_s = 1.234 is outside the valid range > 0 s with cycle_period_s x sample_rate_Hz a whole");
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.cycle_period_s = -2; }), "cycle_period_s = -2");
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.cycles = 0; }), "cycles = 0");
  ExpectNamed(rec([](GaitRecorderOptions& o) { o.settle_s = -1; }), "settle_s = -1");

  const GaitRecording good = Constant(2, 10, 0, 0, 0);
  ExpectNamed([&] { EmpiricalGaitPlayer(good, EmpiricalPlaybackOptions{.smoothing = {2}}); },
              "EmpiricalPlaybackOptions::smoothing::span_samples = 2");
  ExpectNamed([&] {
    EmpiricalGaitPlayer(good, EmpiricalPlaybackOptions{.smoothing = {11, SmoothingEnds::kCircular}});
  }, "span_samples = 11 exceeds the 10 samples");
  EmpiricalPlaybackOptions negative;
  negative.module_gains.position_Nm_rad = -1;
  ExpectNamed([&] { EmpiricalGaitPlayer(good, negative); }, "module_gains.position_Nm_rad = -1");
  GaitRecording ragged = good;
  ragged.torque_Nm.pop_back();
  ExpectNamed([&] { EmpiricalGaitPlayer(ragged, {}); }, "series sizes (20, 20, 19)");
  GaitRecording nan = good;
  nan.velocity_rad_s[3] = kNaN;
  ExpectNamed([&] { EmpiricalGaitPlayer(nan, {}); }, "non-finite");
  ExpectNamed([&] { EmpiricalGaitPlayer(GaitRecording{}, {}); }, "joint_count = 0");
}

TEST(LowImpedanceRealTimeTest, UpdatesDoNotAllocate) {
  for (int n : {16, 32, 64}) {
    RollInShapeOptions ro;
    ro.joint_count = n;
    const RollInShape roll(ro);
    SlidingOptions so;
    so.joint_count = n;
    const Sliding slide(so);
    GaitRecorderOptions go;
    go.joint_count = n;
    go.cycle_period_s = 0.5;
    GaitRecorder recorder(go);
    const size_t count = static_cast<size_t>(n);
    std::vector<double> angles(count), rates(count, 0.1), torques(count, 0.2);
    for (size_t i = 0; i < angles.size(); ++i) angles[i] = 0.5 * std::sin(0.7 * static_cast<double>(i));
    std::vector<JointSetpoint> out(count);
    std::vector<double> bad = angles;
    bad[1] = kNaN;
    long allocations = 0;
    {
      testing::LimitMalloc guard;
      for (int k = 0; k < 60; ++k) {
        roll.Update(angles, out);
        roll.Update(bad, out);
        slide.Update(0.01 * k, angles, out);
        slide.Update(kNaN, angles, out);
        recorder.Record(angles, rates, torques);
      }
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0) << n << " joints";
    ASSERT_TRUE(recorder.complete());
    const EmpiricalGaitPlayer player(recorder.recording(), {});
    {
      testing::LimitMalloc guard;
      for (int k = 0; k < 200; ++k) player.Update(0.007 * k, out);
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0) << n << " joints, playback";
  }
}

}  // namespace
}  // namespace snake::gaits
