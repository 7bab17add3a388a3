#include "snake/estimators/sensor_log.h"

#include <charconv>
#include <cmath>
#include <stdexcept>

namespace snake::estimators {

namespace {

constexpr int kColumns = 10;
constexpr const char* kColumnNames[kColumns] = {"t_s",          "module",       "joint_rad",    "accel_x_m_s2",
                                                "accel_y_m_s2", "accel_z_m_s2", "gyro_x_rad_s", "gyro_y_rad_s",
                                                "gyro_z_rad_s", "joint_command_rad"};

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

enum class Field : uint8_t { kValue, kMissing, kBad };

Field ParseNumber(std::string_view text, double* out) {
  if (text.empty() || text == "NA") return Field::kMissing;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, *out);
  if (ec != std::errc() || ptr != end || !std::isfinite(*out)) return Field::kBad;
  return Field::kValue;
}

}  // namespace

std::string SensorLogDiagnostic::Format(std::string_view source) const {
  return std::string(source) + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " + message;
}

SensorLogParser::SensorLogParser(const Options& options, StepSink sink) : options_(options), sink_(std::move(sink)) {
  if (options_.max_modules < 1 || options_.max_modules > kSensorLogMaxModules) {
    throw std::invalid_argument("SensorLogParser: max_modules = " + std::to_string(options_.max_modules) +
                                " (must be 1.." + std::to_string(kSensorLogMaxModules) + ")");
  }
  if (options_.max_line_bytes < 64) {
    throw std::invalid_argument("SensorLogParser: max_line_bytes = " + std::to_string(options_.max_line_bytes) +
                                " (must be at least 64)");
  }
  if (!sink_) throw std::invalid_argument("SensorLogParser: no step sink");
  line_.reserve(options_.max_line_bytes);
}

void SensorLogParser::Feed(std::span<const char> bytes) {
  for (const char c : bytes) {
    if (c == '\n') {
      ++line_number_;
      if (line_too_long_) {
        Error(static_cast<int>(options_.max_line_bytes) + 1,
              "line longer than " + std::to_string(options_.max_line_bytes) + " bytes");
      } else {
        Line(line_);
      }
      line_.clear();
      line_too_long_ = false;
    } else if (line_.size() < options_.max_line_bytes) {
      line_.push_back(c);
    } else {
      line_too_long_ = true;
    }
  }
}

void SensorLogParser::Finish() {
  if (!line_.empty() || line_too_long_) {
    ++line_number_;
    if (line_too_long_) {
      Error(static_cast<int>(options_.max_line_bytes) + 1, "line longer than " + std::to_string(options_.max_line_bytes) + " bytes");
    } else {
      Line(line_);
    }
    line_.clear();
    line_too_long_ = false;
  }
  if (header_ == Header::kExpected) Error(1, "no header line (expected: " + std::string(kSensorLogHeader) + ")");
  Deliver();
}

void SensorLogParser::Error(int column, std::string message) {
  ++bad_lines_;
  if (diagnostics_.size() < options_.max_diagnostics) diagnostics_.push_back({line_number_, column, std::move(message)});
}

void SensorLogParser::Deliver() {
  if (!step_open_) return;
  ++steps_;
  sink_(step_);
  step_open_ = false;
}

void SensorLogParser::Line(std::string_view raw) {
  const std::string_view line = Trim(raw);
  if (line.empty() || line.front() == '#') return;
  if (header_ == Header::kBad) {
    ++bad_lines_;  // columns of unknown meaning: not read (the header's diagnostic says why)
    return;
  }
  if (header_ == Header::kExpected) {
    if (line != kSensorLogHeader) {
      Error(1, "expected the header line '" + std::string(kSensorLogHeader) + "'; no row of this log is read");
      header_ = Header::kBad;
      return;
    }
    header_ = Header::kOk;
    return;
  }
  if (Row(line)) ++rows_;
}

bool SensorLogParser::Row(std::string_view line) {
  std::string_view fields[kColumns];
  int columns[kColumns];
  int n = 0;
  size_t start = 0;
  for (;;) {
    const size_t comma = line.find(',', start);
    const std::string_view f = line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start);
    if (n == kColumns) {
      Error(static_cast<int>(start) + 1, "more than " + std::to_string(kColumns) + " fields");
      return false;
    }
    columns[n] = static_cast<int>(start) + 1;
    fields[n++] = Trim(f);
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (n != kColumns) {
    Error(static_cast<int>(line.size()) + 1,
          std::to_string(n) + " fields, expected " + std::to_string(kColumns) + " (" + std::string(kSensorLogHeader) + ")");
    return false;
  }
  double v[kColumns];
  Field kind[kColumns];
  for (int k = 0; k < kColumns; ++k) {
    kind[k] = ParseNumber(fields[k], &v[k]);
    if (kind[k] == Field::kBad) {
      Error(columns[k], std::string(kColumnNames[k]) + ": '" + std::string(fields[k]) + "' is not a finite number or NA");
      return false;
    }
  }
  if (kind[0] != Field::kValue) {
    Error(columns[0], "t_s is missing (every row needs its time)");
    return false;
  }
  if (kind[1] != Field::kValue || v[1] != std::floor(v[1]) || v[1] < 0 || v[1] >= options_.max_modules) {
    Error(columns[1], "module: '" + std::string(fields[1]) + "' is not a module index 0.." +
                          std::to_string(options_.max_modules - 1));
    return false;
  }
  // An IMU group counts only when all three axes are there: a partial one is an error, since
  // the filters drop whole groups (thesis 4.2.7) and a lone axis would be lost silently.
  for (int first : {3, 6}) {
    const int present = (kind[first] == Field::kValue) + (kind[first + 1] == Field::kValue) + (kind[first + 2] == Field::kValue);
    if (present != 0 && present != 3) {
      Error(columns[first], std::string(first == 3 ? "accel" : "gyro") +
                                ": give all three axes or none (NA), not " + std::to_string(present));
      return false;
    }
  }
  // Every check that can refuse the row comes before it opens (or closes) a step: a refused
  // row leaves no trace, not even an empty step.
  const double t = v[0];
  const int m = static_cast<int>(v[1]);
  const uint64_t bit = uint64_t{1} << m;
  if (step_open_ && t != step_.t_s) {
    if (t < step_.t_s) {
      Error(columns[0], "t_s = " + std::string(fields[0]) + " goes back in time (the step before is at " +
                            std::to_string(step_.t_s) + " s)");
      return false;
    }
    Deliver();
  }
  if (!step_open_) {
    if (t <= last_t_s_) {
      Error(columns[0], "t_s = " + std::string(fields[0]) + " is not after the last step (" + std::to_string(last_t_s_) +
                            " s); steps must be contiguous and in increasing time");
      return false;
    }
    step_ = SensorStep{};  // NaN everywhere
    step_.t_s = t;
    step_open_ = true;
    last_t_s_ = t;
  }
  if (step_.has_row & bit) {
    Error(columns[1], "module " + std::to_string(m) + " appears twice at t_s = " + std::string(fields[0]));
    return false;
  }
  step_.has_row |= bit;
  step_.module_count = std::max(step_.module_count, m + 1);
  const size_t i = static_cast<size_t>(m);
  if (kind[2] == Field::kValue) {
    step_.joint_rad[i] = v[2];
    step_.has_joint |= bit;
  }
  if (kind[3] == Field::kValue) {
    step_.accel_m_s2[i] = {v[3], v[4], v[5]};
    step_.has_accel |= bit;
  }
  if (kind[6] == Field::kValue) {
    step_.gyro_rad_s[i] = {v[6], v[7], v[8]};
    step_.has_gyro |= bit;
  }
  if (kind[9] == Field::kValue) {
    step_.joint_command_rad[i] = v[9];
    step_.has_command |= bit;
  }
  return true;
}

}  // namespace snake::estimators
