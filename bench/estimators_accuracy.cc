// snake-estimators-accuracy: the pose filter's accuracy benchmark in emulation. It reproduces
// the experiments of thesis Tables 4.1-4.6 and Fig. 4.9 (../shared/spec/thesis_estimation.md
// sections 5 and 7.6, "the spec") on vcan_sim and judges them against the spec's acceptance
// bands EST-1 ... EST-10. It is a plain program, not a unit test: the full run (3 trials of
// 45 s, about 35 filter configurations each) takes about a minute in the release build.
//
// 1. Data (the ground truth is vcan_sim's physics and sensors, independent of the filter's
//    models). A 16-module chain in a PrescribedWorld runs at its 1 kHz tick. Its joints follow
//    position commands at 100 Hz from the estimators' gait function. One trial runs the
//    thesis's motions (Fig. 4.4) in sequence, each for a fifth of the duration: slithering
//    forward, sidewinding right, sidewinding left, turning in place CW, turning in place CCW.
//    The world moves the chain as spec 7.6 prescribes: yaw-rate segments of +-0.3 rad/s, roll
//    and pitch oscillations of +-10 deg at 0.2 Hz, and a small translation. The readings and the
//    truth are sampled at 20 Hz (--rate), with the commanded joint rates for Predict. The
//    baseline 5 % dropout is then applied to the recorded readings: an independent, seeded
//    Bernoulli draw per sample, module and sensor group (encoder, accelerometer, gyro). Every
//    filter configuration runs on the same recorded trials. Each seed is one trial with its
//    own sensor noise and gyro bias walk.
// 2. Metric (spec 5.1, reading A17): the head module's orientation, estimated
//    (PoseFilter::HeadOrientation) against the truth, as ZYX roll, pitch and yaw. Errors are
//    wrapped to (-180, 180]. Yaw is aligned to the truth at t = 0: its initial offset is
//    subtracted. The metric is the mean absolute error over time, after the first
//    kConvergence_s (2 s, the filter's convergence), averaged over the trials.
//
// Readings taken here (the spec leaves them open):
//   * The Euler angles are those of the head module's "vehicle" frame: x forward (toward the
//     head, the module's -z), z up for a level straight chain (the module's -x), y = -y. The
//     module frame itself has its backbone on z and its x down, so its own ZYX angles sit in
//     gimbal lock for a level robot. The same fixed rotation is applied to estimate and truth.
//   * Lateral and dorsal: in the SEA Snake geometry the even joints (0-based) are dorsal for a
//     level chain (estimators/README.md), so the gait function runs with head_joint_lateral =
//     false: "lateral" waves are then horizontal.
//   * Turning in place (the thesis gives no parameters): the lateral serpenoid plus a dorsal
//     wave of a third of its amplitude at the same frequencies, a quarter period ahead or behind:
//     delta = +pi/2 (CW) or -pi/2 (CCW) picks the direction. Sidewinding uses delta = +pi/4
//     (right) and -pi/4 (left). The world here is kinematic (no ground contact), so the motion
//     through the world is the prescribed one, and direction is only a label of the shape.
//     A first choice for turning, a dorsal wave at twice the lateral spatial and temporal
//     frequency, was dropped before any filter result was looked at, for a property of the
//     shape alone: its true virtual chassis passes through the A.4 ambiguity (S2 ~ S3, down to
//     S2/S3 = 1.1) twice a cycle and whips about its long axis at up to 100 rad/s. The chosen
//     gait keeps S2/S3 >= 8 and the true chassis rate under 0.4 rad/s.
//   * Gait changes cross-fade the joint targets over min(1 s, a quarter of a motion). The
//     chain ramps into the first gait during kWarmup_s before the trial's t = 0.
//   * Table 4.5: the accelerometer and gyro readings of modules 3, 6, 7, 12 (1-based) are
//     negated in the recorded data. Unlike vcan_sim's imu_sign_flip fault, the gyro bias is
//     negated too, which changes nothing a filter can tell apart.
//   * Fig. 4.9: "n IMUs" are those of modules 1 ... n (1-based, from the head). The IMUs of the
//     other modules are marked missing, and every encoder is kept (the spec's reading). The yaw
//     drift rate is the least-squares slope through the origin of |yaw error| against the time
//     since the end of the convergence window, with yaw aligned again there. The first steps
//     leave a yaw offset that nothing observes afterwards; it is not drift.
//   * Every table also shows that re-aligned yaw error ("aligned at 2 s") beside the spec's
//     (aligned at t = 0), to tell the start-up transient from dead reckoning.
//   * The baseline is the SSUKF (or --baseline's filter) with the filter's defaults: noise adjustment and
//     outlier detection on, SVD virtual chassis. Every row uses it unless stated.
// Each band's concrete check is coded beside its table in RunBenchmark() and printed in the
// report's "Acceptance bands" table.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <numbers>
#include <numeric>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <tuple>
#include <utility>
#include <vector>

#include "snake/common/random.h"
#include "snake/estimators/body_frames.h"
#include "snake/estimators/gait_function.h"
#include "snake/estimators/pose_filter.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/world.h"

namespace {

namespace est = snake::estimators;
namespace sim = snake::vcan_sim;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180;
constexpr const char* kProgram = "snake-estimators-accuracy";

constexpr double kWarmup_s = 2;       // the chain ramps into the first gait before t = 0
constexpr double kConvergence_s = 2;  // left out of every mean error
constexpr double kCommandRate_Hz = 100;
constexpr double kBaselineDropout = 0.05;   // spec 4.9 / 7.6: ~5 % of the data missing
constexpr double kEncoderNoise_rad = 0.01;  // spec 7.6 sigma_phi (vcan_sim's reported-angle noise)
constexpr int kModules = 16;
// Modules 3, 6, 7 and 12 (1-based) of Tables 4.4 and 4.5; module 7 is Fig. 4.7's joint.
constexpr std::array<int, 4> kFaultModules{2, 5, 6, 11};
constexpr int kTrackedJoint = 6;
// Joint j turns modules j+1 ... m-1 (kinematics.h), so the last joint moves no module with an
// IMU: without its encoder nothing observes it. EST-9's joint statistics cover the others.
constexpr int kImuObservedJoints = kModules - 1;

// ------------------------------------------------------------------------------------------
// Options and command line.

using Thesis3 = std::array<double, 3>;

// The three filters of Tables 4.1 and 4.2: the report's label, the kind (its configuration id
// is PoseFilterKindName) and the thesis's roll / pitch / yaw MAE, with state-based noise
// adjustment (Table 4.1) and without (Table 4.2).
struct FilterRow {
  const char* label;
  est::PoseFilterKind kind;
  Thesis3 thesis, thesis_no_adjustment;
  std::string Id() const { return std::string(est::PoseFilterKindName(kind)); }  // its configuration's id
};
constexpr std::array<FilterRow, 3> kFilters{
    {{"EKF", est::PoseFilterKind::kEkf, {3.3, 3.9, 13.4}, {2.9, 3.4, 36.3}},
     {"UKF", est::PoseFilterKind::kUkf, {3.2, 3.8, 11.3}, {2.9, 3.4, 34.7}},
     {"SSUKF", est::PoseFilterKind::kSsukf, {3.2, 3.8, 10.9}, {3.1, 3.3, 24.3}}}};

const FilterRow& FilterRowOf(est::PoseFilterKind kind) {
  for (const FilterRow& f : kFilters) {
    if (f.kind == kind) return f;
  }
  throw std::logic_error("no Table 4.1 row for this filter kind");
}

// PoseFilterOptions set on top of the profile in every configuration (the trade-offs of
// estimators/README.md, "Known weaknesses", are rows of these).
struct FilterOverrides {
  std::optional<double> ssukf_alpha, ukf_alpha, ukf_beta, shape_step_s, joint_sigma_floor_deg;
  std::optional<int> ekf_iterations, sigma_iterations;
  std::optional<bool> rigid_rotation_terms;
  bool Any() const {
    return ssukf_alpha || ukf_alpha || ukf_beta || shape_step_s || joint_sigma_floor_deg || ekf_iterations || sigma_iterations ||
           rigid_rotation_terms;
  }
};

struct BenchOptions {
  std::filesystem::path out_dir = "accuracy";
  int seeds = 3;
  double duration_s = 45;
  double rate_Hz = 20;
  bool quick = false;
  bool refined = false;  // --profile refined: est::RefinedPoseFilter on every configuration
  // --baseline: the filter of every row but Tables 4.1 and 4.2 (the spec's baseline is the SSUKF).
  est::PoseFilterKind baseline = est::PoseFilterKind::kSsukf;
  FilterOverrides overrides;
  std::vector<std::string> only;  // --only: these configurations, no tables or bands
};

// %.6g, "nan" for a non-finite value.
std::string G(double v) {
  if (!std::isfinite(v)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// "name = value" of each override that is set, as the report and the errors name them.
std::vector<std::string> OverrideSettings(const FilterOverrides& x) {
  std::vector<std::string> set;
  if (x.ssukf_alpha) set.push_back("ssukf_alpha = " + G(*x.ssukf_alpha));
  if (x.ukf_alpha) set.push_back("ukf_alpha = " + G(*x.ukf_alpha));
  if (x.ukf_beta) set.push_back("ukf_beta = " + G(*x.ukf_beta));
  if (x.ekf_iterations) set.push_back("ekf_iterations = " + std::to_string(*x.ekf_iterations));
  if (x.sigma_iterations) set.push_back("sigma_iterations = " + std::to_string(*x.sigma_iterations));
  if (x.shape_step_s) set.push_back("shape_step_s = " + G(*x.shape_step_s) + (*x.shape_step_s > 0 ? " s" : " (the filter's dt)"));
  if (x.rigid_rotation_terms) set.push_back(std::string("rigid_rotation_terms = ") + (*x.rigid_rotation_terms ? "true" : "false"));
  if (x.joint_sigma_floor_deg) set.push_back("unmeasured_joint_sigma_floor = " + G(*x.joint_sigma_floor_deg) + " deg");
  return set;
}

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

constexpr std::string_view kUsage =
    "usage: snake-estimators-accuracy [--out DIR] [--seeds N] [--duration S] [--rate HZ] [--profile P] [--quick]\n"
    "       [--baseline KIND] [--ssukf-alpha A] [--ukf-alpha A] [--ukf-beta B]\n"
    "       [--ekf-iterations N] [--sigma-iterations N]\n"
    "       [--shape-step S] [--joint-sigma-floor DEG] [--rigid-rotation-terms] [--only ID[,ID...]]\n"
    "  Reproduces thesis Tables 4.1-4.6 and Fig. 4.9 with the pose filters on vcan_sim and\n"
    "  judges them against the acceptance bands EST-1..EST-10 (thesis_estimation.md 7.6).\n"
    "  --out DIR      output directory (default ./accuracy): accuracy_tables.md, accuracy.csv,\n"
    "                 fig_4_5_4_6.svg\n"
    "  --seeds N      number of trials, seeds 1..N (default 3; 1..100)\n"
    "  --duration S   length of one trial in seconds (default 45; 5..3600)\n"
    "  --rate HZ      filter rate, 1000/k Hz for an integer k (default 20)\n"
    "  --profile P    thesis (default): the spec's readings of the thesis's filter; refined:\n"
    "                 snaked's refinements (RefinedPoseFilter: command sigma, central gyro\n"
    "                 difference, 10 ms shape step, sensor quarantine with its start-up check,\n"
    "                 joint angles wrapped and limited) on every configuration\n"
    "  --baseline K   ssukf (default, the spec's baseline), ukf or ekf: the filter of every row\n"
    "                 except Tables 4.1 and 4.2, which compare the three\n"
    "  --ssukf-alpha A, --ukf-alpha A, --ukf-beta B, --ekf-iterations N, --sigma-iterations N, --shape-step S (0 = the\n"
    "                 filter's dt), --joint-sigma-floor DEG, --rigid-rotation-terms (A6's terms in\n"
    "                 the accelerometer model): PoseFilterOptions set on top of the\n"
    "                 profile in every configuration (the report names them)\n"
    "  --quick        smoke-test size: 1 seed, 10 s (explicit --seeds/--duration still apply)\n"
    "  --only IDS     run only these configurations (comma-separated ids, e.g. ssukf,flipped_od_on)\n"
    "                 and print their mean errors; no tables, bands or files (for development)\n";

double ParseDouble(std::string_view option, const char* text) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
    throw UsageError(std::string(option) + ": '" + text + "' is not a finite number");
  }
  return v;
}

// A finite number in [lo, hi], or (lo, hi] with lo_open; the message names the option, the
// value and the range, with unit (e.g. " s") after both numbers.
double ParseDoubleIn(std::string_view option, const char* text, double lo, double hi, bool lo_open = false,
                     const std::string& unit = "") {
  const double v = ParseDouble(option, text);
  if (!((lo_open ? v > lo : v >= lo) && v <= hi)) {
    throw UsageError(std::string(option) + ": " + text + unit + " is outside " +
                     (lo_open ? "(" + G(lo) + ", " + G(hi) + "]" : G(lo) + ".." + G(hi)) + unit);
  }
  return v;
}

int ParseInt(std::string_view option, const char* text, int lo, int hi) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || errno == ERANGE || v < lo || v > hi) {
    throw UsageError(std::string(option) + ": '" + text + "' is not an integer in " + std::to_string(lo) + ".." +
                     std::to_string(hi));
  }
  return static_cast<int>(v);
}

// Returns nullopt for --help.
std::optional<BenchOptions> ParseOptions(int argc, char** argv) {
  BenchOptions o;
  bool seeds_given = false, duration_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* {
      if (i + 1 >= argc || std::string_view(argv[i + 1]).starts_with("--")) throw UsageError(a + " needs a value");
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      return std::nullopt;
    } else if (a == "--out") {
      const std::string dir = value();
      if (dir.empty()) throw UsageError("--out: the directory name is empty");
      o.out_dir = dir;
    } else if (a == "--seeds") {
      o.seeds = ParseInt(a, value(), 1, 100);
      seeds_given = true;
    } else if (a == "--duration") {
      const char* text = value();
      o.duration_s = ParseDouble(a, text);
      if (o.duration_s < 5 || o.duration_s > 3600) {
        throw UsageError("--duration: " + std::string(text) + " s is outside 5..3600 s (five motions need time)");
      }
      duration_given = true;
    } else if (a == "--rate") {
      const char* text = value();
      o.rate_Hz = ParseDouble(a, text);
      const double ticks = 1000.0 / o.rate_Hz;
      if (!(o.rate_Hz > 0 && o.rate_Hz <= 1000) || std::abs(ticks - std::round(ticks)) > 1e-9) {
        throw UsageError("--rate: " + std::string(text) +
                         " Hz is not 1000/k Hz for an integer k (the emulator ticks at 1 kHz and the readings are "
                         "sampled on ticks; e.g. 20, 25, 50, 100)");
      }
    } else if (a == "--profile") {
      const std::string p = value();
      if (p != "thesis" && p != "refined") throw UsageError("--profile: '" + p + "' is not thesis or refined");
      o.refined = p == "refined";
    } else if (a == "--baseline") {
      const std::string k = value();
      const auto it = std::find_if(kFilters.begin(), kFilters.end(),
                                   [&](const FilterRow& f) { return f.Id() == k; });
      if (it == kFilters.end()) throw UsageError("--baseline: '" + k + "' is not ssukf, ukf or ekf");
      o.baseline = it->kind;
    } else if (a == "--ssukf-alpha") {
      o.overrides.ssukf_alpha = ParseDoubleIn(a, value(), 0, 1, true);
    } else if (a == "--ukf-alpha") {
      o.overrides.ukf_alpha = ParseDoubleIn(a, value(), 0, 1, true);
    } else if (a == "--ukf-beta") {
      o.overrides.ukf_beta = ParseDoubleIn(a, value(), 0, 10);
    } else if (a == "--ekf-iterations") {
      o.overrides.ekf_iterations = ParseInt(a, value(), 1, 10);
    } else if (a == "--sigma-iterations") {
      o.overrides.sigma_iterations = ParseInt(a, value(), 1, 10);
    } else if (a == "--shape-step") {
      o.overrides.shape_step_s = ParseDoubleIn(a, value(), 0, 1, false, " s");
    } else if (a == "--rigid-rotation-terms") {
      o.overrides.rigid_rotation_terms = true;
    } else if (a == "--joint-sigma-floor") {
      o.overrides.joint_sigma_floor_deg = ParseDoubleIn(a, value(), 0, 90, false, " deg");
    } else if (a == "--quick") {
      o.quick = true;
    } else if (a == "--only") {
      const std::string list = value();
      size_t begin = 0;
      while (begin <= list.size()) {
        const size_t end = std::min(list.find(',', begin), list.size());
        const std::string id = list.substr(begin, end - begin);
        if (id.empty()) throw UsageError("--only: an empty configuration id in '" + list + "'");
        o.only.push_back(id);
        begin = end + 1;
      }
    } else {
      throw UsageError("unknown option '" + a + "' (--help lists the options)");
    }
  }
  if (o.quick) {
    if (!seeds_given) o.seeds = 1;
    if (!duration_given) o.duration_s = 10;
  }
  if (o.duration_s * o.rate_Hz < 20) {
    throw UsageError("--rate: " + G(o.rate_Hz) + " Hz gives fewer than 20 samples in a " + G(o.duration_s) +
                     " s trial");
  }
  return o;
}

// ------------------------------------------------------------------------------------------
// Motions: the thesis's sequence (Fig. 4.4) as gaits and prescribed world motion.

struct MotionPhase {
  const char* name;
  est::SerpenoidEquation21 gait;
  double yaw_rate_first_rad_s;   // world yaw rate in the first half of the motion
  double yaw_rate_second_rad_s;  // ... and in the second half
  Eigen::Vector3d velocity_m_s;  // world frame
};

std::vector<MotionPhase> ThesisMotions() {
  constexpr double kAmplitude_rad = 0.6;          // spec 7.6
  constexpr double kOmega_rad_s = 2 * kPi * 0.5;  // spec 7.6: 0.5 Hz
  constexpr double kNu_rad_per_module = kPi / 4;
  constexpr double kYawRate_rad_s = 0.3;  // spec 7.6
  constexpr double kSpeed_m_s = 0.05;     // "a small translation"
  est::SerpenoidEquation21 slither;
  slither.amplitude_lat_rad = kAmplitude_rad;
  slither.omega_lat_rad_s = kOmega_rad_s;
  slither.nu_lat_rad_per_module = kNu_rad_per_module;
  slither.omega_dor_rad_s = kOmega_rad_s;
  slither.nu_dor_rad_per_module = kNu_rad_per_module;
  est::SerpenoidEquation21 side = slither;
  side.amplitude_dor_rad = kAmplitude_rad;
  side.delta_rad = kPi / 4;
  est::SerpenoidEquation21 side_left = side;
  side_left.delta_rad = -kPi / 4;
  est::SerpenoidEquation21 turn = slither;
  turn.amplitude_dor_rad = kAmplitude_rad / 3;
  turn.delta_rad = kPi / 2;
  est::SerpenoidEquation21 turn_ccw = turn;
  turn_ccw.delta_rad = -kPi / 2;
  return {
      {"slithering forward", slither, 0, kYawRate_rad_s, {kSpeed_m_s, 0, 0}},
      {"sidewinding right", side, -kYawRate_rad_s, 0, {0, -kSpeed_m_s, 0}},
      {"sidewinding left", side_left, 0, kYawRate_rad_s, {0, kSpeed_m_s, 0}},
      {"turning in place CW", turn, -kYawRate_rad_s, -kYawRate_rad_s, {0, 0, 0}},
      {"turning in place CCW", turn_ccw, kYawRate_rad_s, kYawRate_rad_s, {0, 0, 0}},
  };
}

double Smootherstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * x * (x * (6 * x - 15) + 10);
}

// Joint targets of the trial as a function of trial time (negative during the warm-up).
class GaitSchedule {
 public:
  GaitSchedule(int joints, double duration_s, std::vector<MotionPhase> phases = ThesisMotions())
      : gait_(GaitOptions(joints)),
        phases_(std::move(phases)),
        motion_s_(duration_s / static_cast<double>(phases_.size())),
        blend_s_(std::min(1.0, motion_s_ / 4)),
        scratch_(static_cast<size_t>(joints)) {}

  const std::vector<MotionPhase>& phases() const { return phases_; }
  double motion_s() const { return motion_s_; }

  void Targets(double t_s, std::span<double> out) {
    if (t_s < 0) {
      Shape(0, t_s, out);
      const double ramp = Smootherstep((t_s + kWarmup_s) / kWarmup_s);
      for (double& v : out) v *= ramp;
      return;
    }
    const int last = static_cast<int>(phases_.size()) - 1;
    const int k = std::min(last, static_cast<int>(std::floor(t_s / motion_s_)));
    Shape(k, t_s, out);
    const double since_s = t_s - k * motion_s_;
    if (k == 0 || since_s >= blend_s_) return;
    Shape(k - 1, t_s, scratch_);
    const double s = Smootherstep(since_s / blend_s_);
    for (size_t j = 0; j < out.size(); ++j) out[j] = (1 - s) * scratch_[j] + s * out[j];
  }

  // The commanded joint rates: central differences of the (smooth) targets.
  void Rates(double t_s, std::span<double> out) {
    constexpr double kStep_s = 1e-4;
    std::vector<double> plus(out.size());
    Targets(t_s + kStep_s, plus);
    Targets(t_s - kStep_s, out);
    for (size_t j = 0; j < out.size(); ++j) out[j] = (plus[j] - out[j]) / (2 * kStep_s);
  }

 private:
  static est::GaitFunctionOptions GaitOptions(int joints) {
    est::GaitFunctionOptions g;
    g.model = est::GaitModel::kSerpenoid;
    g.joint_count = joints;
    g.head_joint_lateral = false;  // even joints (0-based) are dorsal in this geometry
    return g;
  }
  void Shape(int k, double t_s, std::span<double> out) const {
    std::array<double, est::kSerpDelta_rad + 1> params{}, rates{};
    est::SerpenoidFromEquation21(phases_[static_cast<size_t>(k)].gait, t_s, params, rates);
    gait_.Evaluate(params, out);
  }

  est::GaitFunction gait_;
  std::vector<MotionPhase> phases_;
  double motion_s_, blend_s_;
  std::vector<double> scratch_;
};

sim::PrescribedMotion WorldMotion(const GaitSchedule& schedule) {
  sim::PrescribedMotion m;
  m.initial_yaw_rad = 0.5;  // any: the metric aligns yaw at t = 0
  m.roll_amplitude_rad = 10 * kDeg;
  m.roll_frequency_Hz = 0.2;
  m.pitch_amplitude_rad = 10 * kDeg;
  m.pitch_frequency_Hz = 0.2;
  sim::MotionSegment still;
  still.duration_s = kWarmup_s;
  m.segments.push_back(still);
  for (const MotionPhase& p : schedule.phases()) {
    for (double yaw_rate : {p.yaw_rate_first_rad_s, p.yaw_rate_second_rad_s}) {
      sim::MotionSegment s;
      s.duration_s = schedule.motion_s() / 2;
      s.yaw_rate_rad_s = yaw_rate;
      s.velocity_m_s = p.velocity_m_s;
      m.segments.push_back(s);
    }
  }
  return m;
}

// ------------------------------------------------------------------------------------------
// Trials: recorded readings, commands and truth.

struct TrialSample {
  double time_s = 0;                         // trial time, 0 at the first sample
  std::vector<est::ModuleReading> readings;  // with the baseline dropout's missing bits
  std::vector<double> joint_rate_cmd_rad_s;
  Eigen::Matrix3d head_truth = Eigen::Matrix3d::Identity();  // head module in the world
  std::vector<double> joint_truth_rad;
  std::vector<double> joint_rate_truth_rad_s;
};

struct Trial {
  uint64_t seed = 1;
  std::vector<TrialSample> samples;
  double dropout_fraction = 0;  // measured share of sensor groups missing
  // RMS of the true joint rates' deviation from the commanded ones, and of the commands: what
  // PoseNoiseOptions::command_rate_sigma_rad_s models.
  double rate_deviation_rms_rad_s = 0;
  double command_rate_rms_rad_s = 0;
  double generate_wall_s = 0;
};

uint64_t MixSeed(uint64_t seed, uint64_t tag) { return seed * 0x9e3779b97f4a7c15ull ^ (tag + 0x632be59bd9b4e019ull); }

// FNV-1a of a configuration's name: its own dropout stream, the same on every platform
// (std::hash is not).
uint64_t NameTag(std::string_view name) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (char c : name) h = (h ^ static_cast<uint8_t>(c)) * 0x100000001b3ull;
  return h;
}

Trial GenerateTrial(const BenchOptions& o, uint64_t seed) {
  const auto start = std::chrono::steady_clock::now();
  GaitSchedule schedule(kModules, o.duration_s);
  sim::ChainConfig c;
  c.num_modules = kModules;
  c.seed = seed;
  c.module.sensors.reported_position_noise_rad = kEncoderNoise_rad;  // spec 7.6; IMU defaults are 7.6's
  sim::Chain chain(c, std::make_unique<sim::PrescribedWorld>(WorldMotion(schedule)));

  const double tick_s = c.tick_s;
  const long warm_ticks = std::lround(kWarmup_s / tick_s);
  const long trial_ticks = std::lround(o.duration_s / tick_s);
  const long sample_every = std::lround(1 / (o.rate_Hz * tick_s));
  const long command_every = std::lround(1 / (kCommandRate_Hz * tick_s));
  std::vector<double> targets(kModules);
  Trial trial;
  trial.seed = seed;
  for (long k = 0; k <= warm_ticks + trial_ticks; ++k) {
    const double t_s = static_cast<double>(k - warm_ticks) * tick_s;  // this tick's start, trial time
    if (k % command_every == 0) {
      schedule.Targets(t_s, targets);
      for (int i = 0; i < kModules; ++i) {
        sim::CommandUpdate u;
        u.has_position = true;
        u.position_rad = targets[static_cast<size_t>(i)];
        chain.module(i).SubmitCommand(u);
      }
    }
    chain.Step();  // truth and readings are those of the tick's start
    if (k < warm_ticks || (k - warm_ticks) % sample_every != 0) continue;
    TrialSample s;
    s.time_s = t_s;
    s.readings.resize(kModules);
    s.joint_truth_rad.resize(kModules);
    s.joint_rate_truth_rad_s.resize(kModules);
    s.joint_rate_cmd_rad_s.resize(kModules);
    for (int i = 0; i < kModules; ++i) {
      const sim::ImuReading& imu = chain.module(i).imu_reading();
      est::ModuleReading& r = s.readings[static_cast<size_t>(i)];
      r.joint_rad = chain.module(i).reported_position_rad();
      r.accel_m_s2 = {imu.accel_m_s2[0], imu.accel_m_s2[1], imu.accel_m_s2[2]};
      r.gyro_rad_s = {imu.gyro_rad_s[0], imu.gyro_rad_s[1], imu.gyro_rad_s[2]};
      s.joint_truth_rad[static_cast<size_t>(i)] = chain.truth().modules[static_cast<size_t>(i)].joint_angle_rad;
      s.joint_rate_truth_rad_s[static_cast<size_t>(i)] = chain.truth().modules[static_cast<size_t>(i)].joint_rate_rad_s;
    }
    s.head_truth = chain.truth().modules[0].world_pose.linear();
    schedule.Rates(t_s, s.joint_rate_cmd_rad_s);
    trial.samples.push_back(std::move(s));
  }
  // The baseline dropout, on the recorded data so every configuration sees the same gaps.
  snake::Rng rng(MixSeed(seed, 1));
  long missing = 0, groups = 0;
  for (TrialSample& s : trial.samples) {
    for (est::ModuleReading& r : s.readings) {
      for (uint8_t bit : {est::kMissingEncoder, est::kMissingAccel, est::kMissingGyro}) {
        ++groups;
        if (rng.Bernoulli(kBaselineDropout)) {
          r.missing = static_cast<uint8_t>(r.missing | bit);
          ++missing;
        }
      }
    }
  }
  trial.dropout_fraction = static_cast<double>(missing) / static_cast<double>(groups);
  double dev2 = 0, cmd2 = 0;
  for (const TrialSample& s : trial.samples) {
    for (size_t i = 0; i < s.joint_rate_cmd_rad_s.size(); ++i) {
      const double d = s.joint_rate_truth_rad_s[i] - s.joint_rate_cmd_rad_s[i];
      dev2 += d * d;
      cmd2 += s.joint_rate_cmd_rad_s[i] * s.joint_rate_cmd_rad_s[i];
    }
  }
  const double count = static_cast<double>(trial.samples.size() * kModules);
  trial.rate_deviation_rms_rad_s = std::sqrt(dev2 / count);
  trial.command_rate_rms_rad_s = std::sqrt(cmd2 / count);
  trial.generate_wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return trial;
}

// ------------------------------------------------------------------------------------------
// Filter configurations.


struct Variant {
  std::string id;
  est::PoseFilterKind kind = est::PoseFilterKind::kSsukf;
  bool noise_adjustment = true;
  bool outlier_detection = true;
  std::optional<est::BodyFrameKind> body_frame;
  double extra_missing = 0;           // Table 4.3: Bernoulli per sample, module and sensor group
  bool remove_fault_modules = false;  // Table 4.4
  bool flip_fault_imus = false;       // Table 4.5
  int imu_count = kModules;           // Fig. 4.9: IMUs of modules >= imu_count missing
  bool no_encoders = false;           // EST-9
  std::optional<double> command_blend;  // lambda of (4.12); unset: the model's default (0.25)
  std::optional<double> command_rate_sigma;  // rad/s; unset: the profile's
  bool refined = false;                       // the profile: est::RefinedPoseFilter first
  bool track_joint_sigma = false;     // read P every step (Table 4.4's 3 sigma)
  FilterOverrides overrides;          // last, on every configuration
};

est::PoseFilterOptions FilterOptions(const Variant& v) {
  est::PoseFilterOptions o = v.refined ? est::RefinedPoseFilter({}) : est::PoseFilterOptions{};
  o.kind = v.kind;
  o.model.kinematics.module_count = kModules;
  o.model.chassis.module_count = kModules;
  o.noise.state_based_adjustment = v.noise_adjustment;
  o.outlier_detection = v.outlier_detection;
  if (v.body_frame) o.model.body_frame = *v.body_frame;
  if (v.command_blend) o.model.command_blend = *v.command_blend;
  if (v.command_rate_sigma) o.noise.command_rate_sigma_rad_s = *v.command_rate_sigma;
  const FilterOverrides& x = v.overrides;
  if (x.ssukf_alpha) o.ssukf_alpha = *x.ssukf_alpha;
  if (x.ukf_alpha) o.ukf_alpha = *x.ukf_alpha;
  if (x.ukf_beta) o.ukf_beta = *x.ukf_beta;
  if (x.ekf_iterations) o.ekf_iterations = *x.ekf_iterations;
  if (x.sigma_iterations) o.sigma_iterations = *x.sigma_iterations;
  if (x.shape_step_s) o.model.shape_step_s = *x.shape_step_s;
  if (x.rigid_rotation_terms) o.model.rigid_rotation_terms = *x.rigid_rotation_terms;
  if (x.joint_sigma_floor_deg) o.unmeasured_joint_sigma_floor_rad = *x.joint_sigma_floor_deg * std::numbers::pi / 180;
  return o;
}

void ApplyVariant(const Variant& v, const TrialSample& s, snake::Rng* rng, std::vector<est::ModuleReading>* out) {
  *out = s.readings;
  for (size_t i = 0; i < out->size(); ++i) {
    est::ModuleReading& r = (*out)[i];
    if (v.extra_missing > 0) {
      for (uint8_t bit : {est::kMissingEncoder, est::kMissingAccel, est::kMissingGyro}) {
        if (rng->Bernoulli(v.extra_missing)) r.missing = static_cast<uint8_t>(r.missing | bit);
      }
    }
    const bool fault =
        std::find(kFaultModules.begin(), kFaultModules.end(), static_cast<int>(i)) != kFaultModules.end();
    if (v.remove_fault_modules && fault) r.missing = est::kMissingAll;
    if (v.flip_fault_imus && fault) {
      r.accel_m_s2 = -r.accel_m_s2;
      r.gyro_rad_s = -r.gyro_rad_s;
    }
    if (static_cast<int>(i) >= v.imu_count) r.missing = static_cast<uint8_t>(r.missing | est::kMissingImu);
    if (v.no_encoders) r.missing = static_cast<uint8_t>(r.missing | est::kMissingEncoder);
  }
}

// ------------------------------------------------------------------------------------------
// One filter run over one trial.

// The head's vehicle frame in its module frame: x = -z (forward), y = -y, z = -x (up).
Eigen::Matrix3d HeadVehicleAxes() {
  Eigen::Matrix3d d;
  d << 0, 0, -1,  //
      0, -1, 0,   //
      -1, 0, 0;
  return d;
}

double Wrap(double a) {
  double w = std::remainder(a, 2 * kPi);  // [-pi, pi]
  if (w <= -kPi) w += 2 * kPi;            // (-pi, pi]
  return w;
}

struct Series {  // degrees, for the figure
  std::vector<double> t_s;
  std::array<std::vector<double>, 3> estimate_deg, truth_deg, error_deg;
};

struct RunResult {
  std::array<double, 3> mae_deg{};  // roll, pitch, yaw after convergence
  // Yaw aligned again at the end of the convergence window: the dead-reckoning part of the
  // error without the start-up transient (yaw is never observed, so that transient stays).
  double yaw_mae_late_aligned_deg = 0;
  double yaw_drift_deg_s = 0;
  std::vector<double> joint_mae_deg, joint_max_error_deg;  // per joint, after convergence
  std::vector<long> joint_inside_3sigma;                   // per joint (track_joint_sigma)
  long joint_samples = 0;                                  // samples after convergence
  double joints_mae_deg = 0;  // joints 0 ... kImuObservedJoints-1 (also below), after convergence
  // The same with each error wrapped to (-180, 180] deg: h is 2 pi-periodic in every joint
  // angle, so an estimate a whole turn off predicts the same readings.
  double joints_mae_wrapped_deg = 0;
  double joints_mae_middle_third_deg = 0, joints_mae_last_third_deg = 0;  // wrapped
  double joint_max_raw_error_deg = 0;                                     // largest unwrapped error of any joint
  double joints_truth_mean_abs_deg = 0;                                   // the error of a blind estimate (theta = 0)
  double mean_step_s = 0;
  long resets = 0, rejected = 0;
  bool finite = true;
  double max_quaternion_norm_error = 0;
  double outliers_per_step = 0;
  Series series;
};

RunResult RunFilter(const Trial& trial, const Variant& v, bool keep_series) {
  est::PoseFilter filter(FilterOptions(v));
  snake::Rng rng(MixSeed(trial.seed, NameTag(v.id)));
  std::vector<est::ModuleReading> readings;
  const Eigen::Matrix3d axes = HeadVehicleAxes();
  const double end_s = trial.samples.back().time_s;
  RunResult r;
  r.joint_mae_deg.assign(kModules, 0);
  r.joint_max_error_deg.assign(kModules, 0);
  r.joint_inside_3sigma.assign(kModules, 0);
  std::array<double, 3> sum_abs{};
  long counted = 0, middle_n = 0, last_n = 0, steps = 0;
  double sum_middle = 0, sum_last = 0, sum_truth = 0, sum_step_s = 0, drift_num = 0, drift_den = 0;
  double yaw_offset = 0, late_offset = 0, late_start_s = 0, sum_late_yaw = 0, sum_joints_raw = 0, sum_joints = 0;
  std::array<double, 3> unwrap_true{}, prev_true{};
  for (size_t k = 0; k < trial.samples.size(); ++k) {
    const TrialSample& s = trial.samples[k];
    ApplyVariant(v, s, &rng, &readings);
    est::PoseFilterStatus status;
    if (k == 0) {
      status = filter.Initialize(s.time_s, readings);
    } else {
      const auto t0 = std::chrono::steady_clock::now();
      status = filter.Step(s.time_s, readings, s.joint_rate_cmd_rad_s);
      sum_step_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ++steps;
    }
    if (status != est::PoseFilterStatus::kOk && status != est::PoseFilterStatus::kPredictOnly) ++r.rejected;
    const Eigen::VectorXd& x = filter.state();
    if (!x.allFinite()) {
      r.finite = false;
      continue;
    }
    r.max_quaternion_norm_error =
        std::max(r.max_quaternion_norm_error, std::abs(x.segment<4>(est::kQuaternionState).norm() - 1));
    const Eigen::Vector3d e = est::RollPitchYaw(filter.HeadOrientation() * axes);
    const Eigen::Vector3d t = est::RollPitchYaw(s.head_truth * axes);
    if (k == 0) yaw_offset = Wrap(e(2) - t(2));
    const Eigen::Vector3d est_aligned(e(0), e(1), Wrap(e(2) - yaw_offset));
    Eigen::Vector3d err;
    for (int a = 0; a < 3; ++a) err(a) = Wrap(est_aligned(a) - t(a));
    if (keep_series) {
      r.series.t_s.push_back(s.time_s);
      for (size_t a = 0; a < 3; ++a) {
        const int ai = static_cast<int>(a);
        // The truth unwrapped (Fig. 4.5 plots yaw over several turns) and the estimate as the
        // truth plus the wrapped error, so the two curves cannot part by whole turns.
        unwrap_true[a] = k == 0 ? t(ai) : unwrap_true[a] + Wrap(t(ai) - prev_true[a]);
        prev_true[a] = t(ai);
        r.series.truth_deg[a].push_back(unwrap_true[a] / kDeg);
        r.series.estimate_deg[a].push_back((unwrap_true[a] + err(ai)) / kDeg);
        r.series.error_deg[a].push_back(std::abs(err(ai)) / kDeg);
      }
    }
    if (s.time_s < kConvergence_s) continue;
    if (counted == 0) {
      late_offset = err(2);
      late_start_s = s.time_s;
    }
    const double late_yaw_deg = std::abs(Wrap(err(2) - late_offset)) / kDeg;
    sum_late_yaw += late_yaw_deg;
    drift_num += (s.time_s - late_start_s) * late_yaw_deg;
    drift_den += (s.time_s - late_start_s) * (s.time_s - late_start_s);
    ++counted;
    for (size_t a = 0; a < 3; ++a) sum_abs[a] += std::abs(err(static_cast<int>(a))) / kDeg;
    const Eigen::MatrixXd* p = v.track_joint_sigma ? &filter.covariance() : nullptr;
    double joints_sum = 0;
    for (int j = 0; j < kModules; ++j) {
      const size_t ju = static_cast<size_t>(j);
      const double ej = std::abs(x(est::kJointState + j) - s.joint_truth_rad[ju]);
      const double ej_wrapped = std::abs(Wrap(x(est::kJointState + j) - s.joint_truth_rad[ju]));
      r.joint_mae_deg[ju] += ej / kDeg;
      r.joint_max_error_deg[ju] = std::max(r.joint_max_error_deg[ju], ej / kDeg);
      if (p != nullptr && ej <= 3 * std::sqrt((*p)(est::kJointState + j, est::kJointState + j))) {
        ++r.joint_inside_3sigma[ju];
      }
      if (j >= kImuObservedJoints) continue;
      sum_joints_raw += ej / kDeg;
      joints_sum += ej_wrapped / kDeg;
      r.joint_max_raw_error_deg = std::max(r.joint_max_raw_error_deg, ej / kDeg);
      sum_truth += std::abs(s.joint_truth_rad[ju]) / kDeg;
    }
    sum_joints += joints_sum;
    if (s.time_s >= end_s / 3 && s.time_s < 2 * end_s / 3) {
      sum_middle += joints_sum;
      ++middle_n;
    } else if (s.time_s >= 2 * end_s / 3) {
      sum_last += joints_sum;
      ++last_n;
    }
  }
  const double n = static_cast<double>(std::max(counted, 1L));
  for (size_t a = 0; a < 3; ++a) r.mae_deg[a] = sum_abs[a] / n;
  r.yaw_mae_late_aligned_deg = sum_late_yaw / n;
  for (double& j : r.joint_mae_deg) j /= n;
  r.joint_samples = counted;
  r.joints_mae_deg = sum_joints_raw / (kImuObservedJoints * n);
  r.joints_mae_wrapped_deg = sum_joints / (kImuObservedJoints * n);
  r.joints_mae_middle_third_deg = sum_middle / (kImuObservedJoints * static_cast<double>(std::max(middle_n, 1L)));
  r.joints_mae_last_third_deg = sum_last / (kImuObservedJoints * static_cast<double>(std::max(last_n, 1L)));
  r.joints_truth_mean_abs_deg = sum_truth / (kImuObservedJoints * n);
  r.yaw_drift_deg_s = drift_den > 0 ? drift_num / drift_den : 0;
  r.mean_step_s = sum_step_s / static_cast<double>(std::max(steps, 1L));
  for (auto st : {est::PoseFilterStatus::kResetNonFiniteState, est::PoseFilterStatus::kResetFactorisation,
                  est::PoseFilterStatus::kResetModelFailure}) {
    r.resets += filter.count(st);
  }
  r.outliers_per_step = static_cast<double>(filter.outliers_flagged()) / static_cast<double>(std::max(steps, 1L));
  if (counted == 0) r.finite = false;
  for (double m : r.mae_deg) r.finite = r.finite && std::isfinite(m);
  return r;
}

// ------------------------------------------------------------------------------------------
// Aggregates over trials.

struct Aggregate {
  std::vector<RunResult> runs;

  template <typename F>
  double Mean(F f) const {
    double s = 0;
    for (const RunResult& r : runs) s += f(r);
    return runs.empty() ? std::nan("") : s / static_cast<double>(runs.size());
  }
  double Mae(int axis) const {
    return Mean([axis](const RunResult& r) { return r.mae_deg[static_cast<size_t>(axis)]; });
  }
  long Resets() const {
    long n = 0;
    for (const RunResult& r : runs) n += r.resets;
    return n;
  }
  bool Finite() const {
    return std::all_of(runs.begin(), runs.end(), [](const RunResult& r) { return r.finite; });
  }
  double MaxQuaternionError() const {
    double m = 0;
    for (const RunResult& r : runs) m = std::max(m, r.max_quaternion_norm_error);
    return m;
  }
};

// 2 x the standard error of the mean of the per-trial differences a - b of one axis (0 with one
// trial).
double TwoStandardErrors(const Aggregate& a, const Aggregate& b, int axis) {
  const size_t n = std::min(a.runs.size(), b.runs.size());
  if (n < 2) return 0;
  const size_t ax = static_cast<size_t>(axis);
  double mean = 0;
  for (size_t i = 0; i < n; ++i) mean += a.runs[i].mae_deg[ax] - b.runs[i].mae_deg[ax];
  mean /= static_cast<double>(n);
  double var = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = a.runs[i].mae_deg[ax] - b.runs[i].mae_deg[ax] - mean;
    var += d * d;
  }
  var /= static_cast<double>(n - 1);
  return 2 * std::sqrt(var / static_cast<double>(n));
}

// Least-squares slope of y against x.
double Slope(const std::vector<double>& x, const std::vector<double>& y) {
  const double n = static_cast<double>(x.size());
  double mx = 0, my = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    mx += x[i];
    my += y[i];
  }
  mx /= n;
  my /= n;
  double sxy = 0, sxx = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
  }
  return sxx > 0 ? sxy / sxx : std::nan("");
}

// Fig. 4.9's drift slopes over n = 1..8 and 8..16 (log-log) from the per-n mean drift over the
// seeds in `seeds` (indices into each Aggregate's runs, repeats allowed).
struct DriftSlopes {
  double lo = 0, hi = 0;
  bool positive = true;  // every mean drift rate > 0 (the logarithm needs it)
  bool Falls() const { return positive && lo >= -0.75 && lo <= -0.25; }
  bool Flattens() const { return positive && hi >= -0.25 && hi <= 0.25; }
};

DriftSlopes SlopesOver(std::span<const Aggregate* const> by_n, std::span<const size_t> seeds) {
  std::vector<double> log_n, log_drift, log_n_hi, log_drift_hi;
  DriftSlopes d;
  for (size_t k = 0; k < by_n.size(); ++k) {
    const double n = static_cast<double>(k + 1);
    double drift = 0;
    for (size_t s : seeds) drift += by_n[k]->runs[s].yaw_drift_deg_s;
    drift /= static_cast<double>(seeds.size());
    d.positive = d.positive && drift > 0;
    const double ld = std::log(std::max(drift, 1e-12));
    if (n <= 8) {
      log_n.push_back(std::log(n));
      log_drift.push_back(ld);
    }
    if (n >= 8) {
      log_n_hi.push_back(std::log(n));
      log_drift_hi.push_back(ld);
    }
  }
  d.lo = Slope(log_n, log_drift);
  d.hi = Slope(log_n_hi, log_drift_hi);
  return d;
}

// How much EST-8's slopes owe to the seeds drawn: the seeds resampled with replacement (the
// same draw for every n, as the trials are shared), kResamples times from a fixed local seed.
// Reported beside the verdict, which stays that of the seeds run; with 3 seeds only 10 distinct
// resamples exist, so this is a coarse measure there.
struct SlopeSpread {
  double lo_se = 0, hi_se = 0;  // standard deviation of the resampled slopes
  double falls = 0, flattens = 0, both = 0;  // fraction of resamples in which the band's part holds
  int unsloped = 0;  // draws with a mean drift of 0 at some n: outside the band, not in the spread
};

SlopeSpread BootstrapSlopes(std::span<const Aggregate* const> by_n) {
  constexpr int kResamples = 2000;
  const size_t seeds = by_n.front()->runs.size();
  for (const Aggregate* a : by_n) {
    if (a->runs.size() != seeds) throw std::logic_error("Fig. 4.9: the configurations ran different seeds");
  }
  snake::Rng rng(0x4f19);
  std::vector<size_t> draw(seeds);
  std::vector<double> lo, hi;
  int falls = 0, flattens = 0, both = 0, out_unsloped = 0;
  for (int b = 0; b < kResamples; ++b) {
    for (size_t& i : draw) i = static_cast<size_t>(rng.Below(seeds));
    const DriftSlopes d = SlopesOver(by_n, draw);
    // A draw with a mean drift of 0 at some n has no log-log slope (the floor's would swamp the
    // spread); it counts as outside the band and is left out of the spread.
    if (d.positive) {
      lo.push_back(d.lo);
      hi.push_back(d.hi);
    } else {
      ++out_unsloped;
    }
    falls += d.Falls() ? 1 : 0;
    flattens += d.Flattens() ? 1 : 0;
    both += d.Falls() && d.Flattens() ? 1 : 0;
  }
  const double n = kResamples;
  // Two passes, shifted by the first draw: one seed's draws are all equal, and their spread must
  // come out as exactly 0.
  const auto sd = [](const std::vector<double>& v) {
    if (v.empty()) return std::nan("");
    const double k = static_cast<double>(v.size());
    double mean = 0, ss = 0;
    for (double x : v) mean += (x - v.front()) / k;
    for (double x : v) ss += (x - v.front() - mean) * (x - v.front() - mean);
    return std::sqrt(ss / k);
  };
  SlopeSpread out;
  out.lo_se = sd(lo);
  out.hi_se = sd(hi);
  out.unsloped = out_unsloped;
  out.falls = falls / n;
  out.flattens = flattens / n;
  out.both = both / n;
  return out;
}

// ------------------------------------------------------------------------------------------
// Report: markdown, CSV, bands.

std::string F(double v, int precision = 2) {
  if (!std::isfinite(v)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, v);
  return buf;
}

struct Band {
  Band(std::string band_id, std::string check) : id(std::move(band_id)), criterion(std::move(check)) {}
  std::string id;
  std::string criterion;
  bool met = false;
  std::string reason;
  std::string Verdict() const {
    return std::string(met ? "MET" : "NOT MET") + " (" + reason + ")";
  }
};

using Row = std::vector<std::string>;

// A cell's "|" would end the cell.
std::string EscapeCell(const std::string& cell) {
  std::string out;
  for (char c : cell) {
    if (c == '|') out += '\\';
    out += c;
  }
  return out;
}

std::string MarkdownTable(const Row& header, std::vector<Row> rows) {
  for (Row& r : rows) {
    for (std::string& cell : r) cell = EscapeCell(cell);
  }
  std::vector<size_t> width(header.size(), 3);
  for (size_t c = 0; c < header.size(); ++c) width[c] = std::max(width[c], EscapeCell(header[c]).size());
  for (const Row& r : rows) {
    for (size_t c = 0; c < r.size() && c < width.size(); ++c) width[c] = std::max(width[c], r[c].size());
  }
  auto line = [&](const Row& r) {
    std::string s = "|";
    for (size_t c = 0; c < header.size(); ++c) {
      const std::string cell = c < r.size() ? r[c] : "";
      s += " " + cell + std::string(width[c] - cell.size(), ' ') + " |";
    }
    return s + "\n";
  };
  Row escaped_header = header;
  for (std::string& cell : escaped_header) cell = EscapeCell(cell);
  std::string out = line(escaped_header);
  out += "|";
  for (size_t w : width) out += std::string(w + 2, '-') + "|";
  out += "\n";
  for (const Row& r : rows) out += line(r);
  return out;
}

double LateYaw(const Aggregate& a) {
  return a.Mean([](const RunResult& r) { return r.yaw_mae_late_aligned_deg; });
}

class Csv {
 public:
  Csv() : text_("table,condition,metric,value,unit,thesis,status\n") {}
  void Add(const std::string& table, const std::string& condition, const std::string& metric, double value,
           const std::string& unit, std::optional<double> thesis = std::nullopt, const std::string& status = "ok") {
    text_ += table + "," + condition + "," + metric + "," + (status == "ok" ? G(value) : std::string("NA")) + "," +
             unit + "," + (thesis ? G(*thesis) : std::string()) + "," + status + "\n";
  }
  void AddMae(const std::string& table, const std::string& condition, const Aggregate& a,
              std::optional<std::array<double, 3>> thesis) {
    static constexpr std::array<const char*, 3> kAxis{"roll_mae", "pitch_mae", "yaw_mae"};
    for (int ax = 0; ax < 3; ++ax) {
      const size_t u = static_cast<size_t>(ax);
      Add(table, condition, kAxis[u], a.Mae(ax), "deg", thesis ? std::optional<double>((*thesis)[u]) : std::nullopt);
    }
    Add(table, condition, "yaw_mae_aligned_after_convergence", LateYaw(a), "deg");
  }
  const std::string& text() const { return text_; }

 private:
  std::string text_;
};

std::string ThesisCell(const std::optional<Thesis3>& t) {
  if (!t) return "-";
  return F((*t)[0], 1) + " / " + F((*t)[1], 1) + " / " + F((*t)[2], 1);
}

Row MaeRow(const std::string& name, const Aggregate& a, const std::optional<Thesis3>& thesis, const std::string& band) {
  return {name, F(a.Mae(0)), F(a.Mae(1)), F(a.Mae(2)), F(LateYaw(a)), ThesisCell(thesis), band};
}

const Row kMaeHeader{"Condition", "Roll", "Pitch", "Yaw", "Yaw (aligned at 2 s)", "Thesis roll / pitch / yaw", "Band"};

// ------------------------------------------------------------------------------------------
// SVG figure (Fig. 4.5 / 4.6 style), written directly.

struct PlotLine {
  const std::vector<double>* y;
  std::string color;
  std::string dash;  // stroke-dasharray, "" = solid
  std::string label;
};

struct Panel {
  std::string title;
  std::string y_label;
  std::vector<PlotLine> lines;
};

std::vector<double> NiceTicks(double lo, double hi, int target) {
  const double span = hi - lo;
  const double raw = span / std::max(target, 1);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  std::vector<double> ticks;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step)
    ticks.push_back(std::abs(v) < 1e-12 ? 0 : v);
  return ticks;
}

std::string Tick(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

std::string Svg(const std::vector<double>& t_s, const std::vector<Panel>& panels, const std::string& title) {
  constexpr double kWidth = 980, kLeft = 70, kRight = 190, kTop = 50, kPanelH = 200, kGap = 60;
  const double plot_w = kWidth - kLeft - kRight;
  const double height = kTop + static_cast<double>(panels.size()) * (kPanelH + kGap) + 10;
  std::string s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + F(kWidth, 0) + "\" height=\"" + F(height, 0) +
                  "\" viewBox=\"0 0 " + F(kWidth, 0) + " " + F(height, 0) +
                  "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  s += "<rect x=\"0\" y=\"0\" width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  s += "<text x=\"" + F(kWidth / 2, 0) + "\" y=\"24\" text-anchor=\"middle\" font-size=\"15\">" + title + "</text>\n";
  const double t0 = t_s.front(), t1 = t_s.back();
  const std::vector<double> xticks = NiceTicks(t0, t1, 9);
  for (size_t p = 0; p < panels.size(); ++p) {
    const Panel& panel = panels[p];
    const double top = kTop + static_cast<double>(p) * (kPanelH + kGap);
    double lo = 1e300, hi = -1e300;
    for (const PlotLine& l : panel.lines) {
      for (double v : *l.y) {
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
    }
    if (!(hi > lo)) {
      lo -= 1;
      hi += 1;
    }
    const double pad = 0.05 * (hi - lo);
    lo -= pad;
    hi += pad;
    auto px = [&](double t) { return kLeft + (t - t0) / (t1 - t0) * plot_w; };
    auto py = [&](double v) { return top + kPanelH - (v - lo) / (hi - lo) * kPanelH; };
    s += "<g>\n<text x=\"" + F(kLeft, 0) + "\" y=\"" + F(top - 8, 1) + "\" font-size=\"13\">" + panel.title +
         "</text>\n";
    for (double v : NiceTicks(lo, hi, 5)) {
      s += "<line x1=\"" + F(kLeft, 1) + "\" y1=\"" + F(py(v), 1) + "\" x2=\"" + F(kLeft + plot_w, 1) + "\" y2=\"" +
           F(py(v), 1) + "\" stroke=\"#dddddd\"/>\n";
      s += "<text x=\"" + F(kLeft - 6, 1) + "\" y=\"" + F(py(v) + 4, 1) + "\" text-anchor=\"end\">" + Tick(v) +
           "</text>\n";
    }
    for (double t : xticks) {
      s += "<line x1=\"" + F(px(t), 1) + "\" y1=\"" + F(top + kPanelH, 1) + "\" x2=\"" + F(px(t), 1) + "\" y2=\"" +
           F(top + kPanelH + 5, 1) + "\" stroke=\"black\"/>\n";
      s += "<text x=\"" + F(px(t), 1) + "\" y=\"" + F(top + kPanelH + 18, 1) + "\" text-anchor=\"middle\">" + Tick(t) +
           "</text>\n";
    }
    s += "<rect x=\"" + F(kLeft, 1) + "\" y=\"" + F(top, 1) + "\" width=\"" + F(plot_w, 1) + "\" height=\"" +
         F(kPanelH, 1) + "\" fill=\"none\" stroke=\"black\"/>\n";
    s += "<text transform=\"translate(" + F(kLeft - 48, 1) + "," + F(top + kPanelH / 2, 1) +
         ") rotate(-90)\" text-anchor=\"middle\">" + panel.y_label + "</text>\n";
    s += "<text x=\"" + F(kLeft + plot_w / 2, 1) + "\" y=\"" + F(top + kPanelH + 34, 1) +
         "\" text-anchor=\"middle\">time (s)</text>\n";
    for (size_t li = 0; li < panel.lines.size(); ++li) {
      const PlotLine& l = panel.lines[li];
      std::string pts;
      for (size_t i = 0; i < t_s.size() && i < l.y->size(); ++i)
        pts += F(px(t_s[i]), 1) + "," + F(py((*l.y)[i]), 1) + " ";
      s += "<polyline fill=\"none\" stroke=\"" + l.color + "\" stroke-width=\"1.4\"" +
           (l.dash.empty() ? std::string() : " stroke-dasharray=\"" + l.dash + "\"") + " points=\"" + pts + "\"/>\n";
      const double ly = top + 16 + 18 * static_cast<double>(li);
      const double lx = kLeft + plot_w + 14;
      s += "<line x1=\"" + F(lx, 1) + "\" y1=\"" + F(ly - 4, 1) + "\" x2=\"" + F(lx + 28, 1) + "\" y2=\"" +
           F(ly - 4, 1) + "\" stroke=\"" + l.color + "\" stroke-width=\"2\"" +
           (l.dash.empty() ? std::string() : " stroke-dasharray=\"" + l.dash + "\"") + "/>\n";
      s += "<text x=\"" + F(lx + 34, 1) + "\" y=\"" + F(ly, 1) + "\">" + l.label + "</text>\n";
    }
    s += "</g>\n";
  }
  s += "</svg>\n";
  return s;
}

void WriteFile(const std::filesystem::path& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw std::runtime_error("cannot open " + path.string() + " for writing");
  f << text;
  f.close();
  if (!f) throw std::runtime_error("cannot write " + path.string());
}

// ------------------------------------------------------------------------------------------
// The benchmark.

// The profile's own command sigma, and the other values its blend table shows.
double ProfileCommandSigma(bool refined) {
  return (refined ? est::RefinedPoseFilter({}) : est::PoseFilterOptions{}).noise.command_rate_sigma_rad_s;
}
std::vector<double> CommandSigmaRows(bool refined) {
  std::vector<double> rows;
  for (double sigma : {0.0, 0.25, 0.5, 1.0}) {
    if (sigma != ProfileCommandSigma(refined)) rows.push_back(sigma);
  }
  return rows;
}

std::vector<Variant> Variants(bool refined, est::PoseFilterKind baseline, const FilterOverrides& overrides) {
  std::vector<Variant> v;
  for (const FilterRow& f : kFilters) {
    Variant a;
    a.id = f.Id();
    a.kind = f.kind;
    v.push_back(a);
    Variant b = a;
    b.id = a.id + "_no_adjustment";
    b.noise_adjustment = false;
    v.push_back(b);
  }
  const size_t comparison_rows = v.size();  // Tables 4.1 and 4.2 keep their own filters
  for (int pct : {25, 50, 75}) {
    Variant a;
    a.id = "missing_" + std::to_string(pct);
    a.extra_missing = pct / 100.0;
    v.push_back(a);
  }
  Variant removed;
  removed.id = "modules_removed";
  removed.remove_fault_modules = true;
  removed.track_joint_sigma = true;
  v.push_back(removed);
  for (bool od : {false, true}) {
    Variant a;
    a.id = od ? "flipped_od_on" : "flipped_od_off";
    a.flip_fault_imus = true;
    a.outlier_detection = od;
    v.push_back(a);
  }
  for (auto kind : {est::BodyFrameKind::kHeadFixed, est::BodyFrameKind::kHeadOrientationCom,
                    est::BodyFrameKind::kVirtualChassis, est::BodyFrameKind::kShapeMatching}) {
    Variant a;
    a.id = "frame_" + std::string(est::BodyFrameKindName(kind));
    a.body_frame = kind;
    v.push_back(a);
  }
  for (int n = 1; n < kModules; ++n) {  // n = 16 is the baseline
    Variant a;
    a.id = "imus_" + std::to_string(n);
    a.imu_count = n;
    v.push_back(a);
  }
  for (double lambda : {0.1, 0.0}) {
    Variant a;
    a.id = "blend_" + G(lambda);
    a.command_blend = lambda;
    v.push_back(a);
  }
  for (double sigma : CommandSigmaRows(refined)) {
    Variant a;
    a.id = "cmd_sigma_" + G(sigma);
    a.command_rate_sigma = sigma;
    v.push_back(a);
  }
  Variant blind;
  blind.id = "no_encoders";
  blind.no_encoders = true;
  v.push_back(blind);
  for (size_t i = comparison_rows; i < v.size(); ++i) v[i].kind = baseline;
  for (Variant& a : v) {  // last: every configuration
    a.refined = refined;
    a.overrides = overrides;
  }
  return v;
}

struct Results {
  std::map<std::string, Aggregate> by_id;
  const Aggregate& operator[](const std::string& id) const {
    auto it = by_id.find(id);
    if (it == by_id.end()) throw std::logic_error("no results for " + id);
    return it->second;
  }
};

std::string Join(const std::vector<std::string>& parts, const std::string& sep) {
  std::string s;
  for (size_t i = 0; i < parts.size(); ++i) s += (i ? sep : "") + parts[i];
  return s;
}

int RunBenchmark(const BenchOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<Variant> variants = Variants(o.refined, o.baseline, o.overrides);
  const std::string base_id(est::PoseFilterKindName(o.baseline));
  const std::string base_name = FilterRowOf(o.baseline).label;
  // Every configuration's filter is built once here, so options the filter refuses (e.g. a
  // --ukf-alpha whose centre weight is negative) stop the run before any trial or output.
  for (const Variant& v : variants) {
    try {
      const est::PoseFilter check(FilterOptions(v));
    } catch (const std::invalid_argument& e) {
      throw UsageError("configuration '" + v.id + "': " + e.what() + " (overrides: " +
                       Join(OverrideSettings(o.overrides), ", ") + ")");
    }
  }
  if (!o.only.empty()) {
    std::vector<Variant> chosen;
    for (const std::string& id : o.only) {
      auto it = std::find_if(variants.begin(), variants.end(), [&](const Variant& v) { return v.id == id; });
      if (it == variants.end()) {
        std::string known;
        for (const Variant& v : variants) known += (known.empty() ? "" : ", ") + v.id;
        throw UsageError("--only: no configuration '" + id + "' (known: " + known + ")");
      }
      chosen.push_back(*it);
    }
    variants = chosen;
  } else {
    std::error_code ec;
    std::filesystem::create_directories(o.out_dir, ec);
    if (ec) throw std::runtime_error("--out: cannot create " + o.out_dir.string() + ": " + ec.message());
  }
  std::vector<Trial> trials;
  Results res;
  for (int seed = 1; seed <= o.seeds; ++seed) {
    trials.push_back(GenerateTrial(o, static_cast<uint64_t>(seed)));
    const Trial& trial = trials.back();
    std::fprintf(stderr,
                 "%s: seed %d: %zu samples at %g Hz over %g s (emulated in %.1f s, %.1f %% sensor groups dropped)\n",
                 kProgram, seed, trial.samples.size(), o.rate_Hz, o.duration_s, trial.generate_wall_s,
                 100 * trial.dropout_fraction);
    for (const Variant& v : variants) {
      const auto t0 = std::chrono::steady_clock::now();
      res.by_id[v.id].runs.push_back(RunFilter(trial, v, seed == 1 && v.id == base_id));
      const RunResult& r = res.by_id[v.id].runs.back();
      std::fprintf(stderr, "  %-24s %-5s roll %6.2f pitch %6.2f yaw %7.2f deg, yaw drift %.3f deg/s  (%.1f s)\n", v.id.c_str(),
                   std::string(est::PoseFilterKindName(v.kind)).c_str(), r.mae_deg[0],
                   r.mae_deg[1], r.mae_deg[2], r.yaw_drift_deg_s,
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
  }
  if (!o.only.empty()) {
    std::printf("%-24s %8s %8s %8s %10s %9s %10s %10s  (mean over %d seed(s); deg, outliers per step, deg/s)\n",
                "configuration", "roll", "pitch", "yaw", "yaw@2s", "outliers", "joints", "yaw drift", o.seeds);
    for (const Variant& v : variants) {
      const Aggregate& a = res[v.id];
      std::printf("%-24s %8.2f %8.2f %8.2f %10.2f %9.2f %10.2f %10.3f\n", v.id.c_str(), a.Mae(0), a.Mae(1), a.Mae(2),
                  a.Mean([](const RunResult& r) { return r.yaw_mae_late_aligned_deg; }),
                  a.Mean([](const RunResult& r) { return r.outliers_per_step; }),
                  a.Mean([](const RunResult& r) { return r.joints_mae_wrapped_deg; }),
                  a.Mean([](const RunResult& r) { return r.yaw_drift_deg_s; }));
    }
    return 0;
  }
  res.by_id["imus_16"] = res[base_id];  // identical configuration and data
  // Trials free their samples here; only the aggregates are needed from now on.
  size_t sample_count = trials.front().samples.size();
  double dropout = 0, rate_dev = 0, rate_cmd = 0;
  for (const Trial& t : trials) {
    const double w = 1 / static_cast<double>(trials.size());
    dropout += w * t.dropout_fraction;
    rate_dev += w * t.rate_deviation_rms_rad_s;
    rate_cmd += w * t.command_rate_rms_rad_s;
  }
  trials.clear();

  std::string md;
  Csv csv;
  std::vector<Band> bands;
  const Aggregate& base = res[base_id];
  // The thesis's Table 4.1 row of the baseline's filter (its other tables are the SSUKF's).
  const Thesis3 base_thesis = FilterRowOf(o.baseline).thesis;
  const std::string base_thesis_text = ThesisCell(base_thesis) + " (the baseline" +
                                       (o.baseline == est::PoseFilterKind::kSsukf ? ")" : "'s Table 4.1 row)");

  md += std::string("# Pose filter accuracy in emulation (thesis Tables 4.1-4.6, Fig. 4.9)") +
        (o.refined ? ", refined profile" : "") + "\n\n";
  md += "Generated by `snake-estimators-accuracy`. " + std::to_string(o.seeds) + " trial(s) (seeds 1.." +
        std::to_string(o.seeds) + ") of " + F(o.duration_s, 0) + " s, filters at " + G(o.rate_Hz) + " Hz (" +
        std::to_string(sample_count) + " samples per trial), 16 modules. Each trial runs slithering forward, " +
        "sidewinding right, sidewinding left, turning in place CW and CCW, each for a fifth of the trial, " +
        "with the world's yaw-rate segments of +-0.3 rad/s, roll and pitch oscillations of +-10 deg at 0.2 Hz " +
        "and 0.05 m/s of translation (spec 7.6). Sensor noise is spec 7.6's (encoders 0.01 rad, gyro 0.02 rad/s " +
        "with a 1e-3 rad/s/sqrt(s) bias walk, accelerometer 0.3 m/s^2). " + F(100 * dropout, 1) +
        " % of the sensor groups are dropped at random (baseline 5 %). The series-elastic joints deviate " +
        F(rate_dev, 2) + " rad/s RMS from their commanded rates (commands " + F(rate_cmd, 2) +
        " rad/s RMS); the filters model it with command_rate_sigma_rad_s = " + F(ProfileCommandSigma(o.refined), 2) +
        " rad/s (0 = the thesis's exact commands).\n\n" +
        (o.refined ? "Profile: **refined** (`--profile refined`): every configuration is est::RefinedPoseFilter of "
                     "the one named: the command sigma above, the central gyro difference, nearby shapes 10 ms "
                     "apart, the sensor quarantine (gross outliers stay out until consistent again) with its "
                     "start-up check (IMUs whose gravity direction disagrees with the majority's by more than "
                     "45 deg are out from the first update), and joint angles kept in (-pi, pi] and within "
                     "+-1.67 rad; beyond the spec's readings. The bands are the same.\n\n"
                   : "Profile: **thesis** (the default): the spec's readings of the thesis's filter. "
                     "`--profile refined` runs snaked's refinements.\n\n");
  if (o.overrides.Any()) {
    md += "**Overrides** on top of the profile, in every configuration (they replace what the profile "
          "text above says of the same options): " + Join(OverrideSettings(o.overrides), ", ") + ".\n\n";
  }
  md += "Metric: the mean absolute error of the head module's ZYX roll, pitch and yaw in degrees (spec 5.1, A17), " +
        std::string("errors wrapped to (-180, 180], yaw aligned to the truth at t = 0, the first ") +
        F(kConvergence_s, 0) + " s left out as convergence, averaged over the trials. The Euler angles are those " +
        "of the head's vehicle frame (x forward, z up for a level chain). The baseline is the " + base_name + " with " +
        "state-based noise adjustment and outlier detection on" +
        (o.baseline == est::PoseFilterKind::kSsukf ? std::string(" (the spec's)")
                                                   : std::string(" (`--baseline`; the spec's is the SSUKF)")) +
        ". Bands: thesis_estimation.md 7.6.\n\n";

  // ---- Table 4.1 and EST-1, EST-2.
  {
    Band b1{"EST-1", base_name + " baseline roll and pitch MAE <= 5 deg, no divergence (no reset, |q| = 1, finite)"};
    const long resets = base.Resets();
    long rejected = 0;
    for (const RunResult& r : base.runs) rejected += r.rejected;
    b1.met = base.Mae(0) <= 5 && base.Mae(1) <= 5 && resets == 0 && base.Finite() && base.MaxQuaternionError() < 1e-6;
    b1.reason = "roll " + F(base.Mae(0)) + ", pitch " + F(base.Mae(1)) + " deg vs 5; " + std::to_string(resets) +
                " resets, " + std::to_string(rejected) + " rejected steps; max ||q|-1| " +
                G(base.MaxQuaternionError()) + (base.Finite() ? "" : "; NOT FINITE") + "; NEES not evaluated here";
    Band b2{"EST-2", "EKF, UKF and SSUKF roll/pitch MAE within 1 deg of each other"};
    std::array<double, 2> spread{};
    for (int ax = 0; ax < 2; ++ax) {
      double lo = 1e300, hi = -1e300;
      for (const FilterRow& f : kFilters) {
        lo = std::min(lo, res[f.Id()].Mae(ax));
        hi = std::max(hi, res[f.Id()].Mae(ax));
      }
      spread[static_cast<size_t>(ax)] = hi - lo;
    }
    b2.met = spread[0] <= 1 && spread[1] <= 1;
    b2.reason = "roll spread " + F(spread[0]) + ", pitch spread " + F(spread[1]) + " deg vs 1";
    std::vector<Row> table;
    for (const FilterRow& f : kFilters) {
      const Aggregate& a = res[f.Id()];
      std::string band = "EST-2 " + b2.Verdict();
      if (f.kind == o.baseline) band = "EST-1 " + b1.Verdict() + "; " + band;
      table.push_back(MaeRow(f.label, a, f.thesis, band));
      csv.AddMae("4.1", f.label, a, f.thesis);
    }
    md += "## Table 4.1: filter comparison (state-based noise adjustment on)\n\n" + MarkdownTable(kMaeHeader, table) +
          "\n";
    bands.push_back(b1);
    bands.push_back(b2);
  }

  // ---- Table 4.2 and EST-3.
  {
    Band b3{"EST-3", "adjustment off vs on: roll/pitch within +-1 deg, yaw with <= without (each filter)"};
    b3.met = true;
    std::vector<std::string> reasons;
    std::vector<Row> table;
    for (const FilterRow& f : kFilters) {
      const Aggregate& on = res[f.Id()];
      const Aggregate& off = res[f.Id() + "_no_adjustment"];
      const double dr = off.Mae(0) - on.Mae(0), dp = off.Mae(1) - on.Mae(1);
      const bool ok = std::abs(dr) <= 1 && std::abs(dp) <= 1 && on.Mae(2) <= off.Mae(2);
      b3.met = b3.met && ok;
      const std::string why = std::string(f.label) + ": off-on roll " + F(dr) + ", pitch " + F(dp) +
                              " deg; yaw on " + F(on.Mae(2)) + " vs off " + F(off.Mae(2));
      reasons.push_back(why);
      table.push_back(MaeRow(f.label, off, f.thesis_no_adjustment,
                             std::string("EST-3 ") + (ok ? "MET" : "NOT MET") + " (" + why + ")"));
      csv.AddMae("4.2", f.label, off, f.thesis_no_adjustment);
    }
    b3.reason = Join(reasons, "; ");
    md += "## Table 4.2: without state-based noise adjustment\n\n" + MarkdownTable(kMaeHeader, table) + "\n";
    bands.push_back(b3);
  }

  // ---- Table 4.3 and EST-4.
  {
    Band b4{"EST-4", "25 %: roll/pitch <= baseline + 1 deg; 50 %: <= 2x baseline; 75 %: <= 4x baseline, no divergence"};
    b4.met = true;
    std::vector<Row> table{MaeRow("Baseline", base, base_thesis, "reference")};
    csv.AddMae("4.3", "baseline", base, base_thesis);
    const std::array<std::tuple<int, Thesis3>, 3> rows{
        {{25, {3.6, 3.9, 9.4}}, {50, {5.6, 5.8, 26.5}}, {75, {9.0, 11.1, 57.5}}}};
    std::vector<std::string> reasons;
    for (const auto& [pct, thesis] : rows) {
      const Aggregate& a = res["missing_" + std::to_string(pct)];
      std::array<double, 2> limit{};
      for (int ax = 0; ax < 2; ++ax) {
        const double b = base.Mae(ax);
        limit[static_cast<size_t>(ax)] = pct == 25 ? b + 1 : (pct == 50 ? 2 * b : 4 * b);
      }
      const bool ok = a.Mae(0) <= limit[0] && a.Mae(1) <= limit[1] && a.Resets() == 0 && a.Finite();
      b4.met = b4.met && ok;
      const std::string why = std::to_string(pct) + " %: roll " + F(a.Mae(0)) + " vs " + F(limit[0]) + ", pitch " +
                              F(a.Mae(1)) + " vs " + F(limit[1]) + ", " + std::to_string(a.Resets()) + " resets";
      reasons.push_back(why);
      table.push_back(MaeRow(std::to_string(pct) + " % missing", a, thesis,
                             std::string("EST-4 ") + (ok ? "MET" : "NOT MET") + " (" + why + ")"));
      csv.AddMae("4.3", "missing_" + std::to_string(pct), a, thesis);
    }
    b4.reason = Join(reasons, "; ");
    md += "## Table 4.3: " + base_name + ", randomly missing data (extra, on top of the baseline 5 %)\n\n" +
          MarkdownTable(kMaeHeader, table) + "\n";
    bands.push_back(b4);
  }

  // ---- Table 4.4 and EST-5.
  {
    const Aggregate& a = res["modules_removed"];
    const size_t j = static_cast<size_t>(kTrackedJoint);
    const double joint_mae = a.Mean([j](const RunResult& r) { return r.joint_mae_deg[j]; });
    double joint_max = 0;
    long inside = 0, samples = 0;
    for (const RunResult& r : a.runs) {
      joint_max = std::max(joint_max, r.joint_max_error_deg[j]);
      inside += r.joint_inside_3sigma[j];
      samples += r.joint_samples;
    }
    const double inside_fraction = static_cast<double>(inside) / static_cast<double>(std::max(samples, 1L));
    Band b5{"EST-5",
            "modules 3, 6, 7, 12 removed: roll/pitch <= baseline + 1.5 deg; module 7 joint MAE <= 5 deg, "
            ">= 95 % inside +-3 sigma, max error <= 15 deg (after convergence)"};
    const bool att_ok = a.Mae(0) <= base.Mae(0) + 1.5 && a.Mae(1) <= base.Mae(1) + 1.5 && a.Finite();
    const bool joint_ok = joint_mae <= 5 && inside_fraction >= 0.95 && joint_max <= 15;
    b5.met = att_ok && joint_ok;
    const std::string att_why = "roll " + F(a.Mae(0)) + " vs " + F(base.Mae(0) + 1.5) + ", pitch " + F(a.Mae(1)) +
                                " vs " + F(base.Mae(1) + 1.5);
    const std::string joint_why = "module 7 joint MAE " + F(joint_mae) + " deg, " + F(100 * inside_fraction, 1) +
                                  " % inside 3 sigma, max " + F(joint_max) + " deg";
    b5.reason = att_why + "; " + joint_why;
    std::vector<Row> table{
        MaeRow("Baseline", base, base_thesis, "reference"),
        MaeRow("Missing 4 modules", a, Thesis3{4.0, 4.3, 59.1},
               std::string("EST-5 (attitude) ") + (att_ok ? "MET" : "NOT MET") + " (" + att_why + ")")};
    csv.AddMae("4.4", "baseline", base, base_thesis);
    csv.AddMae("4.4", "missing_4_modules", a, Thesis3{4.0, 4.3, 59.1});
    csv.Add("4.4", "missing_4_modules", "module7_joint_mae", joint_mae, "deg", 3.0);
    csv.Add("4.4", "missing_4_modules", "module7_joint_inside_3sigma", inside_fraction, "fraction");
    csv.Add("4.4", "missing_4_modules", "module7_joint_max_error", joint_max, "deg", 10.0);
    md += "## Table 4.4: " + base_name + ", modules 3, 6, 7 and 12 removed for the whole trial\n\n" +
          MarkdownTable(kMaeHeader, table) + "\n";
    md += MarkdownTable(
              {"Module 7 joint (Fig. 4.7/4.8)", "Measured", "Thesis", "Band"},
              {{"MAE after convergence (deg)", F(joint_mae), "3", joint_mae <= 5 ? "<= 5: MET" : "<= 5: NOT MET"},
               {"inside +-3 sigma", F(100 * inside_fraction, 1) + " %", "\"appropriately captured\"",
                inside_fraction >= 0.95 ? ">= 95 %: MET" : ">= 95 %: NOT MET"},
               {"max error after convergence (deg)", F(joint_max), "<= 10",
                joint_max <= 15 ? "<= 15: MET" : "<= 15: NOT MET"}}) +
          "\nEST-5 overall: " + b5.Verdict() + "\n\n";
    bands.push_back(b5);
  }

  // ---- Table 4.5 and EST-6.
  {
    const Aggregate& off = res["flipped_od_off"];
    const Aggregate& on = res["flipped_od_on"];
    Band b6{"EST-6",
            "sign-flipped IMUs: OD on roll/pitch within 0.5 deg of clean and yaw <= 1.3x clean; OD off "
            "finite with roll/pitch measurably larger (mean of roll and pitch >= clean + 0.5 deg)"};
    const bool on_ok = std::abs(on.Mae(0) - base.Mae(0)) <= 0.5 && std::abs(on.Mae(1) - base.Mae(1)) <= 0.5 &&
                       on.Mae(2) <= 1.3 * base.Mae(2);
    const double off_excess = (off.Mae(0) + off.Mae(1) - base.Mae(0) - base.Mae(1)) / 2;
    const bool off_ok = off.Finite() && off_excess >= 0.5;
    b6.met = on_ok && off_ok;
    const std::string on_why = "on-clean roll " + F(on.Mae(0) - base.Mae(0)) + ", pitch " + F(on.Mae(1) - base.Mae(1)) +
                               " deg; yaw " + F(on.Mae(2)) + " vs " + F(1.3 * base.Mae(2)) + "; " +
                               F(on.Mean([](const RunResult& r) { return r.outliers_per_step; }), 1) +
                               " sensors flagged per step";
    const std::string off_why = std::string(off.Finite() ? "finite" : "NOT FINITE") + ", " +
                                std::to_string(off.Resets()) + " resets, roll/pitch " + F(off_excess) +
                                " deg above clean";
    b6.reason = "OD on: " + on_why + "; OD off: " + off_why;
    std::vector<Row> table{MaeRow("Outlier detection OFF", off, Thesis3{6.7, 4.7, 30.7},
                                  std::string("EST-6 (off) ") + (off_ok ? "MET" : "NOT MET") + " (" + off_why + ")"),
                           MaeRow("Outlier detection ON", on, Thesis3{3.3, 3.8, 12.4},
                                  std::string("EST-6 (on) ") + (on_ok ? "MET" : "NOT MET") + " (" + on_why + ")"),
                           MaeRow("Baseline (clean data)", base, base_thesis, "reference")};
    csv.AddMae("4.5", "od_off", off, Thesis3{6.7, 4.7, 30.7});
    csv.AddMae("4.5", "od_on", on, Thesis3{3.3, 3.8, 12.4});
    csv.AddMae("4.5", "clean", base, base_thesis);
    csv.Add("4.5", "od_on", "outliers_per_step", on.Mean([](const RunResult& r) { return r.outliers_per_step; }),
            "sensors");
    md += "## Table 4.5: " + base_name + ", accelerometer and gyro of modules 3, 6, 7, 12 sign-flipped\n\n" +
          MarkdownTable(kMaeHeader, table) + "\n";
    bands.push_back(b6);
  }

  // ---- Table 4.6 and EST-7.
  {
    const std::array<std::tuple<const char*, est::BodyFrameKind, Thesis3>, 4> rows{
        {{"Head-Fixed Frame", est::BodyFrameKind::kHeadFixed, {5.4, 4.2, 17.4}},
         {"Head-Fixed Orientation / COM", est::BodyFrameKind::kHeadOrientationCom, {4.1, 4.1, 14.0}},
         {"Virtual Chassis", est::BodyFrameKind::kVirtualChassis, {3.2, 3.8, 10.0}},
         {"Alternate Virtual Chassis", est::BodyFrameKind::kShapeMatching, {3.1, 3.6, 10.8}}}};
    Band b7{"EST-7",
            "all four frames run; both virtual chassis have roll/pitch/yaw <= head-fixed + noise "
            "(noise = max(0.5 deg, 2 standard errors of the per-trial difference))"};
    std::vector<Row> table;
    {
      const Aggregate& head = res["frame_" + std::string(est::BodyFrameKindName(est::BodyFrameKind::kHeadFixed))];
      b7.met = true;
      std::vector<std::string> reasons;
      for (const auto& [name, kind, thesis] : rows) {
        const std::string id = std::string(est::BodyFrameKindName(kind));
        const Aggregate& a = res["frame_" + id];
        std::string band = kind == est::BodyFrameKind::kHeadFixed ? "reference" : "-";
        if (kind == est::BodyFrameKind::kVirtualChassis || kind == est::BodyFrameKind::kShapeMatching) {
          bool ok = a.Finite();
          std::string why;
          for (int ax = 0; ax < 3; ++ax) {
            const double tol = std::max(0.5, TwoStandardErrors(a, head, ax));
            ok = ok && a.Mae(ax) <= head.Mae(ax) + tol;
            why += std::string(ax ? ", " : "") + F(a.Mae(ax)) + " vs " + F(head.Mae(ax) + tol);
          }
          b7.met = b7.met && ok;
          reasons.push_back(std::string(name) + ": " + why);
          band = std::string("EST-7 ") + (ok ? "MET" : "NOT MET") + " (" + why + ")";
        }
        table.push_back(MaeRow(name, a, thesis, band));
        csv.AddMae("4.6", id, a, thesis);
      }
      b7.reason = Join(reasons, "; ");
    }
    md += "## Table 4.6: " + base_name + ", body frames\n\n" + MarkdownTable(kMaeHeader, table) + "\n";
    bands.push_back(b7);
  }

  // ---- Fig. 4.9 and EST-8.
  {
    std::vector<Row> table;
    std::array<double, 2> lo{1e300, 1e300}, hi{-1e300, -1e300};
    const double drift1 = res["imus_1"].Mean([](const RunResult& r) { return r.yaw_drift_deg_s; });
    std::vector<const Aggregate*> by_n;
    for (int n = 1; n <= kModules; ++n) {
      const Aggregate& a = res["imus_" + std::to_string(n)];
      by_n.push_back(&a);
      const double drift = a.Mean([](const RunResult& r) { return r.yaw_drift_deg_s; });
      for (int ax = 0; ax < 2; ++ax) {
        lo[static_cast<size_t>(ax)] = std::min(lo[static_cast<size_t>(ax)], a.Mae(ax));
        hi[static_cast<size_t>(ax)] = std::max(hi[static_cast<size_t>(ax)], a.Mae(ax));
      }
      table.push_back({std::to_string(n), F(a.Mae(0)), F(a.Mae(1)), F(a.Mae(2)), F(drift, 3), F(drift / drift1),
                       F(1 / std::sqrt(n)), n == kModules ? base_thesis_text : "-"});
      const std::string cond = "imus_" + std::to_string(n);
      csv.AddMae("4.9", cond, a, n == kModules ? std::optional<Thesis3>(base_thesis) : std::nullopt);
      csv.Add("4.9", cond, "yaw_drift", drift, "deg/s");
    }
    std::vector<size_t> all_seeds(by_n.front()->runs.size());
    std::iota(all_seeds.begin(), all_seeds.end(), size_t{0});
    const DriftSlopes slopes = SlopesOver(by_n, all_seeds);
    const SlopeSpread spread = BootstrapSlopes(by_n);
    Band b8{"EST-8",
            "IMUs 1..16: roll/pitch nearly flat (max - min over n <= 1.5 deg); yaw drift rate ~ 1/sqrt(n) "
            "up to 8 (log-log slope over n = 1..8 in [-0.75, -0.25]), then flat (slope over 8..16 in "
            "[-0.25, 0.25])"};
    const bool flat = hi[0] - lo[0] <= 1.5 && hi[1] - lo[1] <= 1.5;
    b8.met = flat && slopes.Falls() && slopes.Flattens();
    b8.reason = "roll range " + F(hi[0] - lo[0]) + ", pitch range " + F(hi[1] - lo[1]) + " deg; drift slope n=1..8 " +
                F(slopes.lo) + ", n=8..16 " + F(slopes.hi) + (slopes.positive ? "" : "; a drift rate is not positive") +
                "; seeds resampled: slope s.e. " + F(spread.lo_se) + " / " + F(spread.hi_se) +
                ", the drift part holds in " + F(100 * spread.both, 0) + " % of resamples";
    csv.Add("4.9", "all", "yaw_drift_loglog_slope_1_8", slopes.lo, "1");
    csv.Add("4.9", "all", "yaw_drift_loglog_slope_8_16", slopes.hi, "1");
    // NA when no draw had a slope (a zero mean drift in every one).
    csv.Add("4.9", "all", "yaw_drift_loglog_slope_1_8_bootstrap_se", spread.lo_se, "1", std::nullopt,
            std::isfinite(spread.lo_se) ? "ok" : "not_run");
    csv.Add("4.9", "all", "yaw_drift_loglog_slope_8_16_bootstrap_se", spread.hi_se, "1", std::nullopt,
            std::isfinite(spread.hi_se) ? "ok" : "not_run");
    csv.Add("4.9", "all", "yaw_drift_slopes_in_band_bootstrap_fraction", spread.both, "fraction");
    md += "## Fig. 4.9: " + base_name + ", number of IMUs used (modules 1..n from the head; all encoders kept)\n\n" +
          MarkdownTable({"IMUs n", "Roll", "Pitch", "Yaw", "Yaw drift (deg/s)", "drift / drift(1)", "1/sqrt(n)",
                         "Thesis roll / pitch / yaw"},
                        table) +
          "\nThe thesis's per-n values cannot be read from the text; its axes span roll 0-5, pitch 0-4 and yaw "
          "0-60 deg. EST-8: " +
          b8.Verdict() +
          "\n\nSeeds resampled (2000 draws with replacement from the " + std::to_string(all_seeds.size()) +
          (all_seeds.size() == 1 ? " seed" : " seeds") + ", the same draw for every n): slope n=1..8 s.e. " + F(spread.lo_se) + ", in [-0.75, -0.25] in " +
          F(100 * spread.falls, 0) + " % of draws; slope n=8..16 s.e. " + F(spread.hi_se) + ", in [-0.25, 0.25] in " +
          F(100 * spread.flattens, 0) + " %; both in " + F(100 * spread.both, 0) +
          " %" + (spread.unsloped > 0 ? " (" + std::to_string(spread.unsloped) + " draws with a zero mean drift left out of the spread)" : std::string()) +
          ". This says how much the drift part of the verdict owes to the seeds drawn (the roll/pitch part is not "
          "resampled); the verdict is that of the seeds run.\n\n";
    bands.push_back(b8);
  }

  // ---- EST-9: no encoders.
  {
    const Aggregate& a = res["no_encoders"];
    const double raw = a.Mean([](const RunResult& r) { return r.joints_mae_deg; });
    const double mae = a.Mean([](const RunResult& r) { return r.joints_mae_wrapped_deg; });
    const double mid = a.Mean([](const RunResult& r) { return r.joints_mae_middle_third_deg; });
    const double last = a.Mean([](const RunResult& r) { return r.joints_mae_last_third_deg; });
    const double blind = a.Mean([](const RunResult& r) { return r.joints_truth_mean_abs_deg; });
    double worst = 0;
    for (const RunResult& r : a.runs) worst = std::max(worst, r.joint_max_raw_error_deg);
    Band b9{"EST-9",
            "all encoders removed: joint angles observable and bounded (joints 0-14; joint 15 moves no IMU): "
            "wrapped MAE <= half "
            "the error of a blind estimate (mean |theta|), last third <= 1.5x middle third + 0.5 deg, no "
            "estimate ever a half turn or more off (raw error < 180 deg), finite"};
    b9.met = a.Finite() && mae <= 0.5 * blind && last <= 1.5 * mid + 0.5 && worst < 180;
    b9.reason = "wrapped joint MAE " + F(mae) + " deg vs blind " + F(blind) + " (half " + F(0.5 * blind) +
                "); middle third " + F(mid) + ", last third " + F(last) + "; raw MAE " + F(raw) +
                ", largest raw error " + F(worst, 0) + " deg";
    md += "## EST-9: all encoders removed (IMUs present), joint-angle errors after convergence (deg)\n\n" +
          MarkdownTable({"Condition", "Joint MAE (raw)", "Joint MAE (wrapped)", "Middle third", "Last third",
                         "Largest raw error", "Blind (mean |theta|)", "Roll / pitch / yaw", "Band"},
                        {{"no encoders", F(raw), F(mae), F(mid), F(last), F(worst, 0), F(blind),
                          F(a.Mae(0)) + " / " + F(a.Mae(1)) + " / " + F(a.Mae(2)), b9.Verdict()}}) +
          "\n\"Wrapped\" takes each error to (-180, 180]: the measurement model cannot tell an estimate a "
          "whole turn off, so the wrapped error is what the IMUs observe; the raw one is the state's.\n\n";
    {  // Per joint: which ones drift.
      std::vector<Row> rows;
      for (size_t j = 0; j < static_cast<size_t>(kModules); ++j) {
        double jmax = 0;
        for (const RunResult& r : a.runs) jmax = std::max(jmax, r.joint_max_error_deg[j]);
        rows.push_back({std::to_string(j), F(a.Mean([j](const RunResult& r) { return r.joint_mae_deg[j]; })),
                        F(jmax, 1)});
      }
      md += "Per joint (0-based; joint j turns modules j+1 ... 15, so joint 15 moves no IMU and, without its "
            "encoder, nothing observes it; it is left out of the band):\n\n" +
            MarkdownTable({"Joint", "MAE (raw)", "Largest raw error"}, rows) + "\n";
    }
    csv.Add("EST-9", "no_encoders", "joint_mae", raw, "deg");
    csv.Add("EST-9", "no_encoders", "joint_mae_wrapped", mae, "deg");
    csv.Add("EST-9", "no_encoders", "joint_mae_middle_third", mid, "deg");
    csv.Add("EST-9", "no_encoders", "joint_mae_last_third", last, "deg");
    csv.Add("EST-9", "no_encoders", "joint_max_raw_error", worst, "deg");
    csv.Add("EST-9", "no_encoders", "blind_joint_error", blind, "deg");
    csv.AddMae("EST-9", "no_encoders", a, std::nullopt);
    bands.push_back(b9);
  }

  // ---- Beyond the thesis: the command blend (4.12). lambda = 0.25 is the thesis's value and the
  // baseline's; the blend pulls theta_dot towards the commanded rate, while the emulator's
  // series-elastic joints lag their commands. command_rate_sigma_rad_s says how far.
  {
    const double sigma0 = ProfileCommandSigma(o.refined);
    std::vector<Row> table{MaeRow("lambda = 0.25 (thesis), command sigma " + G(sigma0) + " rad/s (baseline)", base,
                                  std::nullopt, "reference")};
    for (double lambda : {0.1, 0.0}) {
      const Aggregate& a = res["blend_" + G(lambda)];
      table.push_back(MaeRow("lambda = " + G(lambda), a, std::nullopt, "-"));
      csv.AddMae("blend", "lambda_" + G(lambda), a, std::nullopt);
    }
    for (double sigma : CommandSigmaRows(o.refined)) {
      const Aggregate& a = res["cmd_sigma_" + G(sigma)];
      table.push_back(MaeRow("command sigma " + G(sigma) + " rad/s" + (sigma == 0 ? " (thesis: commands exact)" : ""),
                             a, std::nullopt, "-"));
      csv.AddMae("blend", "command_sigma_" + G(sigma), a, std::nullopt);
    }
    md += "## Beyond the thesis: the command blend lambda of (4.12) and its command sigma, " + base_name + "\n\n" +
          MarkdownTable(kMaeHeader, table) +
          "\nNot a thesis table and not a band: the same trials with a weaker or no blend of the joint rates towards "
          "their commands, and with other values of the joints' deviation from their commands that the blend "
          "assumes (PoseNoiseOptions::command_rate_sigma_rad_s; 0 takes the commands as exact, as the thesis's F "
          "does).\n\n";
  }

  // ---- EST-10: wall time per step.
  {
    Band b10{"EST-10", "one SSUKF and one EKF step (m = 16) under 50 ms"};
    std::vector<Row> table;
    std::vector<std::string> reasons;
    b10.met = true;
    for (const FilterRow& f : kFilters) {
      const double step_s = res[f.Id()].Mean([](const RunResult& r) { return r.mean_step_s; });
      const bool judged = f.kind != est::PoseFilterKind::kUkf;  // the band names the SSUKF and the EKF
      if (judged) {
        b10.met = b10.met && step_s < 0.050;
        reasons.push_back(std::string(f.label) + " " + F(step_s * 1e3, 3) + " ms");
      }
      table.push_back({f.label, F(step_s * 1e3, 3),
                       judged ? (step_s < 0.050 ? "< 50 ms: MET" : "< 50 ms: NOT MET") : "reported only"});
      csv.Add("EST-10", f.label, "step_wall_time", step_s, "s");
    }
    b10.reason = Join(reasons, ", ") + " vs 50 ms";
    md += "## EST-10: mean wall time per filter step (Predict + Update, baseline data, this machine)\n\n" +
          MarkdownTable({"Filter", "ms per step", "Band"}, table) + "\n";
    bands.push_back(b10);
  }

  // ---- Summary of the bands.
  {
    std::vector<Row> table;
    for (const Band& b : bands) {
      table.push_back({b.id, b.criterion, b.met ? "MET" : "NOT MET", b.reason});
      csv.Add("bands", b.id, "met", b.met ? 1 : 0, "bool", std::nullopt, "ok");
    }
    md += "## Acceptance bands (thesis_estimation.md 7.6)\n\n" +
          MarkdownTable({"Band", "Check", "Result", "Measured"}, table) + "\n";
  }

  // ---- Figure.
  {
    const Series& s = base.runs.front().series;
    const std::array<const char*, 3> names{"Roll", "Pitch", "Yaw (unwrapped)"};
    std::vector<Panel> panels;
    for (size_t a = 0; a < 3; ++a) {
      panels.push_back(
          {std::string(names[a]) + ": estimated and true",
           "degrees",
           {{&s.truth_deg[a], "#000000", "", "true"}, {&s.estimate_deg[a], "#1f77b4", "6,3", "estimated"}}});
    }
    panels.push_back({"Absolute errors",
                      "degrees",
                      {{&s.error_deg[0], "#d62728", "", "roll"},
                       {&s.error_deg[1], "#2ca02c", "", "pitch"},
                       {&s.error_deg[2], "#9467bd", "", "yaw"}}});
    WriteFile(o.out_dir / "fig_4_5_4_6.svg",
              Svg(s.t_s, panels, "Head module attitude, " + base_name + " baseline, seed 1 (cf. thesis Fig. 4.5 and 4.6)"));
  }

  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  md += "Run time: " + F(wall_s, 1) + " s wall (" + std::to_string(o.seeds) + " trial(s), " +
        std::to_string(variants.size()) + " filter configurations each).\n";
  csv.Add("run", "all", "wall_time", wall_s, "s");
  WriteFile(o.out_dir / "accuracy_tables.md", md);
  WriteFile(o.out_dir / "accuracy.csv", csv.text());
  std::fputs(md.c_str(), stdout);
  std::fprintf(stderr, "%s: wrote %s, %s and %s\n", kProgram, (o.out_dir / "accuracy_tables.md").c_str(),
               (o.out_dir / "accuracy.csv").c_str(), (o.out_dir / "fig_4_5_4_6.svg").c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::optional<BenchOptions> o = ParseOptions(argc, argv);
    if (!o) {
      std::fputs(kUsage.data(), stdout);
      return 0;
    }
    return RunBenchmark(*o);
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s: %s\n", kProgram, e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", kProgram, e.what());
    return 1;
  }
}
