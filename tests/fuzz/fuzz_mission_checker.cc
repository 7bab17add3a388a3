// The whole mission pipeline fed arbitrary text: parse, check against the daemon's real mission
// schema, and, when it compiles, run it for a bounded number of ticks against a robot that
// accepts everything. Nothing may crash, and every tick must stay within its step budget; a
// global stop must end any mission within the abort handler's budget.
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_check.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/interpreter.h"

namespace {

using namespace snake::scripting;

class NullRobot : public CommandSink, public TelemetryView {
 public:
  SinkResult Submit(const Command&) override { return {}; }
  Reading Read(int, int, int index) const override {
    Reading r{true, 0.25 * index, index % 2 == 0, 0, {}};
    return r;
  }
  int Count(int) const override { return 16; }
  int CurrentGait() const override { return 1; }
  Reading ReadGaitParameter(std::string_view) const override { return Reading{true, 0.5, false, -1, {}}; }
};

const Schema& TheSchema() {
  static const Schema schema = snake::daemon::MissionSchema();
  return schema;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const SourceFile file{"fuzz.mission", std::string(reinterpret_cast<const char*>(data), size)};
  const CompileResult r = Compile(file, TheSchema());
  FUZZ_CHECK((r.program == nullptr) == !r.diagnostics.empty());
  for (const auto& d : r.diagnostics) {
    FUZZ_CHECK(d.location.offset <= size);
    FUZZ_CHECK(!d.message.empty());
  }
  if (!r.program) return 0;
  NullRobot robot;
  InterpreterOptions options;
  options.steps_per_tick = 2000;
  Interpreter dut(*r.program, robot, robot, options);
  dut.Start(0.0);
  int t = 0;
  for (; t < 200 && !dut.finished(); ++t) {
    FUZZ_CHECK(dut.Tick(t * 0.05).steps <= options.steps_per_tick);
    if (t == 20) dut.Fault("imu", 3);
  }
  dut.Stop("fuzz stop");
  for (int k = 0; k < 60 && !dut.finished(); ++k) dut.Tick((t + k) * 0.05);
  FUZZ_CHECK(dut.finished());
  return 0;
}
