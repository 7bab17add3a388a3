// The estimators' sensor log parser on arbitrary bytes, fed in chunks (fuzz_check.h).
// Properties: never crashes; feeding in chunks gives exactly the steps and diagnostics of
// feeding at once; steps come in strictly increasing time; every value present is finite and
// every value absent is NaN; the bit masks stay within module_count.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "fuzz_check.h"
#include "snake/estimators/sensor_log.h"

using snake::estimators::SensorLogParser;
using snake::estimators::SensorStep;

namespace {

struct Run {
  std::vector<SensorStep> steps;
  uint64_t bad_lines = 0;
  size_t diagnostics = 0;
};

Run Parse(std::string_view text, size_t chunk) {
  Run r;
  SensorLogParser::Options o;
  o.max_line_bytes = 256;
  SensorLogParser p(o, [&](const SensorStep& s) { r.steps.push_back(s); });
  for (size_t i = 0; i < text.size(); i += chunk) p.FeedText(text.substr(i, chunk));
  p.Finish();
  r.bad_lines = p.bad_lines();
  r.diagnostics = p.diagnostics().size();
  return r;
}

bool Check(double v, bool present) { return present ? std::isfinite(v) : std::isnan(v); }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const size_t chunk = 1 + data[0] % 32;
  // Most inputs start with the header, so that rows get parsed.
  std::string text = (data[0] & 0x80) ? std::string() : std::string(snake::estimators::kSensorLogHeader) + "\n";
  text.append(reinterpret_cast<const char*>(data + 1), size - 1);
  const Run whole = Parse(text, text.size() + 1);
  const Run chunked = Parse(text, chunk);
  FUZZ_CHECK(whole.steps.size() == chunked.steps.size());
  FUZZ_CHECK(whole.bad_lines == chunked.bad_lines);
  FUZZ_CHECK(whole.diagnostics == chunked.diagnostics);
  double last = -INFINITY;
  for (size_t k = 0; k < whole.steps.size(); ++k) {
    const SensorStep& s = whole.steps[k];
    FUZZ_CHECK(s.t_s > last);
    last = s.t_s;
    FUZZ_CHECK(s.t_s == chunked.steps[k].t_s && s.has_row == chunked.steps[k].has_row);
    FUZZ_CHECK(s.module_count >= 1 && s.module_count <= 64);
    const uint64_t within = s.module_count == 64 ? ~uint64_t{0} : (uint64_t{1} << s.module_count) - 1;
    for (uint64_t m : {s.has_row, s.has_joint, s.has_accel, s.has_gyro, s.has_command}) FUZZ_CHECK((m & ~within) == 0);
    FUZZ_CHECK(((s.has_joint | s.has_accel | s.has_gyro | s.has_command) & ~s.has_row) == 0);
    for (int i = 0; i < 64; ++i) {
      const uint64_t bit = uint64_t{1} << i;
      const size_t u = static_cast<size_t>(i);
      FUZZ_CHECK(Check(s.joint_rad[u], (s.has_joint & bit) != 0));
      FUZZ_CHECK(Check(s.joint_command_rad[u], (s.has_command & bit) != 0));
      for (int a = 0; a < 3; ++a) {
        FUZZ_CHECK(Check(s.accel_m_s2[u][static_cast<size_t>(a)], (s.has_accel & bit) != 0));
        FUZZ_CHECK(Check(s.gyro_rad_s[u][static_cast<size_t>(a)], (s.has_gyro & bit) != 0));
      }
    }
  }
  return 0;
}
