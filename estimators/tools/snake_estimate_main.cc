// snake-estimate: runs a pose-and-shape filter configuration over a recorded sensor log
// (estimators/README.md, "Sensor log format"; snake-sim --sensor-log writes one) and writes the
// estimates as CSV, one row per time step.
//
//   snake-estimate LOG [--out FILE] [--filter ssukf|ukf|ekf|hierarchical] [--modules N]
//                  [--outliers on|off] [--noise-adjustment on|off] [--missing remove|inflate]
//                  [--body-frame virtual_chassis|shape_matching|head_fixed|head_orientation_com]
//                  [--lenient]
//
// Columns: t_s, status, the filter's body frame in the world as a quaternion (qw..qz: the
// --body-frame for ekf/ukf/ssukf, the head's base frame for hierarchical), the head module's
// ZYX roll/pitch/yaw, then per module the joint angle, its sigma (NA for hierarchical, which
// takes the encoders as they are) and the outlier flags (bit 0 accelerometer, bit 1 gyro).
//
// LOG is the CSV sensor log ('-': standard input) or snaked's telemetry log, an sqlite file
// (told by its header; telemetry_sensor_log.h). The log is read whole first: any bad CSV line
// stops the run (exit 2, every diagnostic as file:line:col) unless --lenient, which skips bad
// lines and says how many; a bad telemetry log stops it with the reason.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "snake/estimators/hierarchical_attitude.h"
#include "snake/estimators/pose_filter.h"
#include "snake/estimators/sensor_log.h"
#include "telemetry_sensor_log.h"

namespace {

using namespace snake::estimators;

constexpr const char* kUsage =
    "usage: snake-estimate LOG [--out FILE] [--filter ssukf|ukf|ekf|hierarchical] [--modules N]\n"
    "                      [--outliers on|off] [--noise-adjustment on|off] [--missing remove|inflate]\n"
    "                      [--body-frame virtual_chassis|shape_matching|head_fixed|head_orientation_com]\n"
    "                      [--profile thesis|refined] [--ekf-iterations N] [--sigma-iterations N]\n"
    "                      [--ssukf-alpha A] [--outlier-threshold XI] [--outlier-passes N]\n"
    "                      [--quarantine on|off] [--divergence-nis-per-row X] [--divergence-after-s S]\n"
    "                      [--lenient]\n"
    "  LOG: the CSV sensor log ('-' for standard input) or snaked's telemetry log (sqlite);\n"
    "       estimates go to --out (default stdout)\n";

std::string FormatBound(double x);

struct Options {
  std::string log, out;
  PoseFilterKind kind = PoseFilterKind::kSsukf;
  bool hierarchical = false;  // HierarchicalAttitude instead of a pose filter
  int modules = 0;  // 0: from the log
  bool outliers = true;
  bool noise_adjustment = true;
  MissingDataMode missing = MissingDataMode::kRemove;
  BodyFrameKind body_frame = BodyFrameKind::kVirtualChassis;
  bool refined = false;  // --profile refined: RefinedPoseFilter (pose filters only)
  bool lenient = false;
  // Unset: the profile's. Applied on top of it, so any PoseFilterOptions the flags name can be
  // replayed (the NEES tests' consistent configurations among them).
  std::optional<int> ekf_iterations, sigma_iterations, outlier_passes;
  std::optional<double> ssukf_alpha, outlier_threshold, divergence_nis_per_row, divergence_after_s;
  std::optional<bool> quarantine;
};

// A whole-string number within [lo, hi] (lo_open: (lo, hi]), or an error naming the flag.
double Number(const std::string& flag, const std::string& v, double lo, double hi, bool lo_open = false) {
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  const bool in = std::isfinite(x) && (lo_open ? x > lo : x >= lo) && x <= hi;
  if (v.empty() || *end != '\0' || !in) {
    throw std::invalid_argument(flag + ": '" + v + "' is not a number in " + (lo_open ? "(" : "[") +
                                FormatBound(lo) + ", " + FormatBound(hi) + "]");
  }
  return x;
}
int Count(const std::string& flag, const std::string& v, int lo, int hi) {
  const double x = Number(flag, v, lo, hi);
  if (x != std::floor(x)) throw std::invalid_argument(flag + ": '" + v + "' is not a whole number");
  return static_cast<int>(x);
}

std::string FormatBound(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", x);
  return b;
}

bool OnOff(const std::string& flag, const std::string& v) {
  if (v == "on") return true;
  if (v == "off") return false;
  throw std::invalid_argument(flag + ": '" + v + "' is not on or off");
}

Options Parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      std::exit(0);
    }
    if (a == "--lenient") {
      o.lenient = true;
      continue;
    }
    if (a.rfind("--", 0) != 0) {
      if (!o.log.empty()) throw std::invalid_argument("two logs given: '" + o.log + "' and '" + a + "'");
      o.log = a;
      continue;
    }
    if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
    const std::string v = argv[++i];
    if (a == "--out") {
      o.out = v;
    } else if (a == "--filter") {
      if (v == "ssukf") o.kind = PoseFilterKind::kSsukf;
      else if (v == "ukf") o.kind = PoseFilterKind::kUkf;
      else if (v == "ekf") o.kind = PoseFilterKind::kEkf;
      else if (v == "hierarchical") o.hierarchical = true;
      else throw std::invalid_argument("--filter: '" + v + "' is not one of ssukf, ukf, ekf, hierarchical");
    } else if (a == "--modules") {
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || n < 3 || n > kSensorLogMaxModules) {
        throw std::invalid_argument("--modules: '" + v + "' is not a module count 3.." +
                                    std::to_string(kSensorLogMaxModules));
      }
      o.modules = static_cast<int>(n);
    } else if (a == "--outliers") {
      o.outliers = OnOff(a, v);
    } else if (a == "--noise-adjustment") {
      o.noise_adjustment = OnOff(a, v);
    } else if (a == "--missing") {
      if (v == "remove") o.missing = MissingDataMode::kRemove;
      else if (v == "inflate") o.missing = MissingDataMode::kInflateZeroInnovation;
      else throw std::invalid_argument("--missing: '" + v + "' is not remove or inflate");
    } else if (a == "--body-frame") {
      const auto kind = BodyFrameKindFromName(v);
      if (!kind) {
        throw std::invalid_argument("--body-frame: '" + v +
                                    "' is not one of virtual_chassis, shape_matching, head_fixed, head_orientation_com");
      }
      o.body_frame = *kind;
    } else if (a == "--profile") {
      if (v != "thesis" && v != "refined") throw std::invalid_argument("--profile: '" + v + "' is not thesis or refined");
      o.refined = v == "refined";
    } else if (a == "--ekf-iterations") {
      o.ekf_iterations = Count(a, v, 1, 100);
    } else if (a == "--sigma-iterations") {
      o.sigma_iterations = Count(a, v, 1, 100);
    } else if (a == "--outlier-passes") {
      o.outlier_passes = Count(a, v, 1, 2 * kMaxModules);
    } else if (a == "--ssukf-alpha") {
      o.ssukf_alpha = Number(a, v, 0, 1, true);
    } else if (a == "--outlier-threshold") {
      o.outlier_threshold = Number(a, v, 0, 1000, true);
    } else if (a == "--divergence-nis-per-row") {
      o.divergence_nis_per_row = Number(a, v, 0, 1000);
    } else if (a == "--divergence-after-s") {
      o.divergence_after_s = Number(a, v, 0, 3600);
    } else if (a == "--quarantine") {
      o.quarantine = OnOff(a, v);
    } else {
      throw std::invalid_argument("unknown option " + a);
    }
  }
  if (o.log.empty()) throw std::invalid_argument("no sensor log given");
  if (o.hierarchical && (o.ekf_iterations || o.sigma_iterations || o.outlier_passes || o.ssukf_alpha ||
                         o.outlier_threshold || o.divergence_nis_per_row || o.divergence_after_s || o.quarantine)) {
    throw std::invalid_argument("the pose filter's options (iterations, alpha, outliers, quarantine, divergence) do "
                                "not apply to --filter hierarchical");
  }
  if (o.refined && o.hierarchical) {
    throw std::invalid_argument("--profile refined: the profile is the pose filters'; --filter hierarchical has none");
  }
  return o;
}

int Run(const Options& o) {
  // 1. The whole log, checked.
  std::vector<SensorStep> steps;
  SensorLogParser parser([&](const SensorStep& s) { steps.push_back(s); });
  if (o.log != "-" && snake::estimators::tools::IsSqliteFile(o.log)) {
    steps = snake::estimators::tools::ReadTelemetrySensorLog(o.log);
  } else {
    std::ifstream file;
    std::istream* in = &std::cin;
    if (o.log != "-") {
      file.open(o.log, std::ios::binary);
      if (!file) throw std::runtime_error("cannot read the sensor log '" + o.log + "'");
      in = &file;
    }
    char buffer[65536];
    while (*in) {
      in->read(buffer, sizeof buffer);
      parser.Feed(std::span<const char>(buffer, static_cast<size_t>(in->gcount())));
    }
    parser.Finish();
  }
  for (const SensorLogDiagnostic& d : parser.diagnostics()) std::fprintf(stderr, "%s\n", d.Format(o.log).c_str());
  if (parser.bad_lines() > parser.diagnostics().size()) {
    std::fprintf(stderr, "... %llu bad lines in all\n", static_cast<unsigned long long>(parser.bad_lines()));
  }
  if (parser.bad_lines() > 0 && !o.lenient) {
    std::fprintf(stderr, "snake-estimate: %s has %llu bad line(s); nothing estimated (--lenient skips them)\n",
                 o.log.c_str(), static_cast<unsigned long long>(parser.bad_lines()));
    return 2;
  }
  if (steps.empty()) throw std::runtime_error("the sensor log '" + o.log + "' has no time step");
  int m = o.modules;
  int seen = 0;
  for (const SensorStep& s : steps) seen = std::max(seen, s.module_count);
  if (m == 0) m = seen;
  if (seen > m) {
    throw std::runtime_error("the sensor log has module " + std::to_string(seen - 1) + " but --modules is " +
                             std::to_string(m));
  }
  if (m < 3) throw std::runtime_error("the sensor log has " + std::to_string(m) + " modules; the filter needs 3 or more");

  // 2. The filter.
  PoseFilterOptions fo = o.refined ? RefinedPoseFilter({}) : PoseFilterOptions{};
  fo.kind = o.kind;
  fo.model.kinematics.module_count = m;
  fo.model.chassis.module_count = m;
  fo.outlier_detection = o.outliers;
  fo.noise.state_based_adjustment = o.noise_adjustment;
  fo.missing_data = o.missing;
  fo.model.body_frame = o.body_frame;
  if (o.ekf_iterations) fo.ekf_iterations = *o.ekf_iterations;
  if (o.sigma_iterations) fo.sigma_iterations = *o.sigma_iterations;
  if (o.outlier_passes) fo.outlier_passes = *o.outlier_passes;
  if (o.ssukf_alpha) fo.ssukf_alpha = *o.ssukf_alpha;
  if (o.outlier_threshold) fo.outlier.threshold = *o.outlier_threshold;
  if (o.divergence_nis_per_row) fo.divergence_nis_per_row = *o.divergence_nis_per_row;
  if (o.divergence_after_s) fo.divergence_after_s = *o.divergence_after_s;
  if (o.quarantine) fo.quarantine.enabled = *o.quarantine;
  PoseFilter filter(fo);
  HierarchicalAttitudeOptions ho;
  ho.kinematics.module_count = m;
  HierarchicalAttitude attitude(ho);

  std::FILE* out = stdout;
  if (!o.out.empty()) {
    out = std::fopen(o.out.c_str(), "w");
    if (out == nullptr) throw std::runtime_error("cannot write '" + o.out + "'");
  }
  std::fprintf(out, "t_s,status,qw,qx,qy,qz,head_roll_rad,head_pitch_rad,head_yaw_rad");
  for (int j = 0; j < m; ++j) std::fprintf(out, ",joint%d_rad,joint%d_sigma_rad,outlier%d", j, j, j);
  std::fprintf(out, "\n");

  std::vector<ModuleReading> readings(static_cast<size_t>(m));
  std::vector<double> rates(static_cast<size_t>(m));
  const SensorStep* previous = nullptr;
  long rows = 0;
  for (const SensorStep& s : steps) {
    for (int i = 0; i < m; ++i) {
      const size_t u = static_cast<size_t>(i);
      const uint64_t bit = uint64_t{1} << i;
      ModuleReading& r = readings[u];
      r.missing = 0;
      if (s.has_joint & bit) r.joint_rad = s.joint_rad[u]; else r.missing |= kMissingEncoder;
      if (s.has_accel & bit) r.accel_m_s2 = {s.accel_m_s2[u][0], s.accel_m_s2[u][1], s.accel_m_s2[u][2]}; else r.missing |= kMissingAccel;
      if (s.has_gyro & bit) r.gyro_rad_s = {s.gyro_rad_s[u][0], s.gyro_rad_s[u][1], s.gyro_rad_s[u][2]}; else r.missing |= kMissingGyro;
    }
    // Joint-rate commands (4.12) from consecutive joint commands, when every module has both.
    const uint64_t all = m == 64 ? ~uint64_t{0} : (uint64_t{1} << m) - 1;
    bool commands = previous != nullptr && (s.has_command & all) == all && (previous->has_command & all) == all &&
                    s.t_s > previous->t_s;
    if (commands) {
      for (size_t u = 0; u < static_cast<size_t>(m); ++u) {
        rates[u] = (s.joint_command_rad[u] - previous->joint_command_rad[u]) / (s.t_s - previous->t_s);
      }
    }
    if (o.hierarchical) {
      const AttitudeStatus st = attitude.initialized() ? attitude.Update(s.t_s, readings) : attitude.Initialize(s.t_s, readings);
      previous = &s;
      std::fprintf(out, "%.6f,%s", s.t_s, std::string(AttitudeStatusName(st)).c_str());
      if (!attitude.initialized()) {
        for (int k = 0; k < 7 + 3 * m; ++k) std::fprintf(out, ",NA");
        std::fprintf(out, "\n");
        continue;
      }
      const Eigen::Quaterniond q(attitude.body_in_world());
      const Eigen::Vector3d rpy = RollPitchYaw(attitude.HeadOrientation());
      std::fprintf(out, ",%.7f,%.7f,%.7f,%.7f,%.6f,%.6f,%.6f", q.w(), q.x(), q.y(), q.z(), rpy.x(), rpy.y(), rpy.z());
      for (int j = 0; j < m; ++j) {
        const bool has = (s.has_joint >> j) & 1u;
        if (has) std::fprintf(out, ",%.6f,NA,0", s.joint_rad[static_cast<size_t>(j)]); else std::fprintf(out, ",NA,NA,0");
      }
      std::fprintf(out, "\n");
      ++rows;
      continue;
    }
    const PoseFilterStatus st = filter.initialized()
                                    ? filter.Step(s.t_s, readings, commands ? std::span<const double>(rates) : std::span<const double>())
                                    : filter.Initialize(s.t_s, readings);
    previous = &s;
    if (!filter.initialized()) {
      std::fprintf(out, "%.6f,%s", s.t_s, std::string(PoseFilterStatusName(st)).c_str());
      for (int k = 0; k < 7 + 3 * m; ++k) std::fprintf(out, ",NA");
      std::fprintf(out, "\n");
      continue;
    }
    const Eigen::VectorXd& x = filter.state();
    const Eigen::MatrixXd& p = filter.covariance();
    const Eigen::Vector3d rpy = RollPitchYaw(filter.HeadOrientation());
    std::fprintf(out, "%.6f,%s,%.7f,%.7f,%.7f,%.7f,%.6f,%.6f,%.6f", s.t_s, std::string(PoseFilterStatusName(st)).c_str(),
                 x(kQuaternionState), x(kQuaternionState + 1), x(kQuaternionState + 2), x(kQuaternionState + 3), rpy.x(),
                 rpy.y(), rpy.z());
    for (int j = 0; j < m; ++j) {
      std::fprintf(out, ",%.6f,%.6f,%d", x(kJointState + j), std::sqrt(std::max(0.0, p(kJointState + j, kJointState + j))),
                   filter.outlier_flags(j));
    }
    std::fprintf(out, "\n");
    ++rows;
  }
  if (out != stdout) std::fclose(out);
  std::fprintf(stderr, "snake-estimate: %s over %d modules: %zu steps, %ld estimated",
               o.hierarchical ? "hierarchical" : std::string(PoseFilterKindName(o.kind)).c_str(), m, steps.size(), rows);
  if (o.hierarchical) {
    for (int k = 1; k < kAttitudeStatusCount; ++k) {
      const auto status = static_cast<AttitudeStatus>(k);
      if (attitude.count(status) > 0) {
        std::fprintf(stderr, ", %s %ld", std::string(AttitudeStatusName(status)).c_str(), attitude.count(status));
      }
    }
    if (parser.bad_lines() > 0) std::fprintf(stderr, "; %llu bad log lines skipped", static_cast<unsigned long long>(parser.bad_lines()));
    std::fprintf(stderr, "\n");
    return 0;
  }
  for (int k = 1; k < kPoseFilterStatusCount; ++k) {
    const auto status = static_cast<PoseFilterStatus>(k);
    if (filter.count(status) > 0) {
      std::fprintf(stderr, ", %s %ld", std::string(PoseFilterStatusName(status)).c_str(), filter.count(status));
    }
  }
  std::fprintf(stderr, "; %ld outliers flagged, %ld covariance repairs", filter.outliers_flagged(), filter.covariance_repairs());
  if (parser.bad_lines() > 0) std::fprintf(stderr, "; %llu bad log lines skipped", static_cast<unsigned long long>(parser.bad_lines()));
  std::fprintf(stderr, "\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Run(Parse(argc, argv));
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "snake-estimate: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snake-estimate: %s\n", e.what());
    return 1;
  }
}
