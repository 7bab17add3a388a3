#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <vector>

// The estimators' input log (estimators/README.md, "Sensor log format"): CSV, one row per module
// per time step, what a chain reports at each step:
//
//   # comments and blank lines are ignored
//   t_s,module,joint_rad,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,joint_command_rad
//   0.005,0,0.0123,-9.79,0.02,0.11,0.001,-0.002,0.000,0.0125
//   0.005,1,NA,...
//
// A missing value is an empty field or NA. A time step is the run of rows with the same t_s;
// steps must come in increasing time, each module at most once per step, modules 0..max-1. A
// module without a row in a step has everything missing. Any tool can write it (snake-sim
// --sensor-log does); snake-estimate reads it.
//
// The parser is pure: it takes bytes (in chunks of any size, down to one), does no I/O, and
// hands out complete steps and diagnostics ("<source>:<line>:<col>: <what>").
namespace snake::estimators {

inline constexpr int kSensorLogMaxModules = 64;
inline constexpr std::string_view kSensorLogHeader =
    "t_s,module,joint_rad,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
    "joint_command_rad";

namespace sensor_log_detail {
template <typename T>
constexpr std::array<T, kSensorLogMaxModules> Filled(const T& value) {
  std::array<T, kSensorLogMaxModules> a{};
  a.fill(value);
  return a;
}
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace sensor_log_detail

/// One time step of the chain. Values of missing data are NaN (a new step has NaN everywhere),
/// and their bit is clear.
struct SensorStep {
  double t_s = 0;
  int module_count = 0;  // highest module index with a row in this step, plus one
  std::array<double, kSensorLogMaxModules> joint_rad = sensor_log_detail::Filled(sensor_log_detail::kNaN);
  std::array<double, kSensorLogMaxModules> joint_command_rad = sensor_log_detail::Filled(sensor_log_detail::kNaN);
  std::array<std::array<double, 3>, kSensorLogMaxModules> accel_m_s2 =
      sensor_log_detail::Filled(std::array<double, 3>{sensor_log_detail::kNaN, sensor_log_detail::kNaN,
                                                      sensor_log_detail::kNaN});
  std::array<std::array<double, 3>, kSensorLogMaxModules> gyro_rad_s =
      sensor_log_detail::Filled(std::array<double, 3>{sensor_log_detail::kNaN, sensor_log_detail::kNaN,
                                                      sensor_log_detail::kNaN});
  // Bit i: module i has that value (all three axes for the IMU groups).
  uint64_t has_row = 0, has_joint = 0, has_accel = 0, has_gyro = 0, has_command = 0;
};

struct SensorLogDiagnostic {
  int line = 0;
  int column = 0;
  std::string message;
  /// "<source>:<line>:<col>: <message>"
  std::string Format(std::string_view source) const;
};

class SensorLogParser {
 public:
  struct Options {
    int max_modules = kSensorLogMaxModules;  // rows with a module index >= this are errors
    size_t max_line_bytes = 4096;            // a longer line is an error (and skipped)
    size_t max_diagnostics = 100;            // kept; bad_lines() counts them all
  };
  using StepSink = std::function<void(const SensorStep&)>;

  /// @throws std::invalid_argument for max_modules outside 1..64 or max_line_bytes < 64.
  SensorLogParser(const Options& options, StepSink sink);
  explicit SensorLogParser(StepSink sink) : SensorLogParser(Options{}, std::move(sink)) {}

  /// Any number of bytes. A bad line gives a diagnostic and is skipped whole; the rest of the
  /// log is still read (the caller decides whether any diagnostic is fatal).
  void Feed(std::span<const char> bytes);
  void FeedText(std::string_view text) { Feed(std::span<const char>(text.data(), text.size())); }
  /// End of input: delivers the last step (and flags a last line without a newline).
  void Finish();

  const std::vector<SensorLogDiagnostic>& diagnostics() const { return diagnostics_; }
  uint64_t steps() const { return steps_; }
  uint64_t rows() const { return rows_; }
  uint64_t bad_lines() const { return bad_lines_; }

 private:
  void Line(std::string_view line);
  bool Row(std::string_view line);  // false: a diagnostic was recorded
  void Error(int column, std::string message);
  void Deliver();

  Options options_;
  StepSink sink_;
  std::string line_;
  bool line_too_long_ = false;
  int line_number_ = 0;
  enum class Header : uint8_t { kExpected, kOk, kBad };
  Header header_ = Header::kExpected;
  bool step_open_ = false;
  SensorStep step_;
  double last_t_s_ = -std::numeric_limits<double>::infinity();
  std::vector<SensorLogDiagnostic> diagnostics_;
  uint64_t steps_ = 0, rows_ = 0, bad_lines_ = 0;
};

}  // namespace snake::estimators
