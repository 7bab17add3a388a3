#include "snake/daemon/mission_schema.h"

#include <numbers>
#include <string>

#include "snake/protocol/fault_codes.h"

namespace snake::daemon {
namespace {

using scripting::Dim;
namespace dims = scripting::dims;

struct UnitMapping {
  std::string_view suffix;  // in the library's field name
  std::string_view unit;    // the library's unit text
  Dim dim;
  double scale_from_base;
};

constexpr double kTwoPi = 2.0 * std::numbers::pi;
// Longest suffixes first: "_rad_per_SL" before "_rad".
const UnitMapping kMappings[] = {
    {"_rad_per_module", "rad/module", dims::kAngle / dims::kModule, 1.0},
    {"_cycles_per_module", "cycles/module", dims::kAngle / dims::kModule, 1.0 / kTwoPi},
    {"_cycles_per_SL", "cycles/SL", dims::kAngle / dims::kSnakeLength, 1.0 / kTwoPi},
    {"_rad_per_SL", "rad/SL", dims::kAngle / dims::kSnakeLength, 1.0},
    {"_cycles_s", "cycles/s", dims::kAngularRate, 1.0 / kTwoPi},
    {"_rad_s", "rad/s", dims::kAngularRate, 1.0},
    {"_rad", "rad", dims::kAngle, 1.0},
    {"_SL", "SL", dims::kSnakeLength, 1.0},
};

struct Mapped {
  std::string script_name;
  Dim dim;
  double scale_from_base = 1.0;
};

Mapped Map(const gaits::ParameterRange& range) {
  const std::string_view name = range.name;
  for (const auto& m : kMappings) {
    if (name.size() > m.suffix.size() && name.substr(name.size() - m.suffix.size()) == m.suffix &&
        range.unit == m.unit)
      return {std::string(name.substr(0, name.size() - m.suffix.size())), m.dim, m.scale_from_base};
  }
  return {std::string(name), dims::kNone, 1.0};  // "1": a ratio
}

scripting::TelemetryField Field(std::string name, Dim dim) {
  scripting::TelemetryField f;
  f.name = std::move(name);
  f.dim = dim;
  return f;
}
scripting::TelemetryField Flag(std::string name) {
  scripting::TelemetryField f;
  f.name = std::move(name);
  f.type = scripting::ValueType::kBool;
  return f;
}

}  // namespace

std::optional<gaits::GaitKind> GaitKindFromName(std::string_view name) {
  for (int k = 0; k < gaits::kGaitKindCount; ++k) {
    const auto kind = static_cast<gaits::GaitKind>(k);
    if (gaits::ToString(kind) == name) return kind;
  }
  return std::nullopt;
}

std::optional<LibraryParameter> ToLibraryParameter(gaits::GaitKind kind, std::string_view script_name) {
  for (const auto& range : gaits::Ranges(kind)) {
    const Mapped m = Map(range);
    if (m.script_name == script_name) return LibraryParameter{range.name, m.scale_from_base};
  }
  return std::nullopt;
}

scripting::Schema MissionSchema() {
  scripting::Schema s;
  for (int k = 0; k < gaits::kGaitKindCount; ++k) {
    const auto kind = static_cast<gaits::GaitKind>(k);
    scripting::GaitSpec gait;
    gait.name = std::string(gaits::ToString(kind));
    for (const auto& range : gaits::Ranges(kind)) {
      const Mapped m = Map(range);
      // Ranges in the language's base units: library value / scale_from_base.
      gait.parameters.push_back({m.script_name, m.dim, range.min / m.scale_from_base, range.max / m.scale_from_base});
    }
    s.gaits.push_back(std::move(gait));
  }
  // The Ch. 9 torque motions (gaits/low_impedance.h). Sliding's lambda is N*m per sqrt(rad per
  // unit length) for the square-root law: the language has no half powers, so it is in Nm.
  s.motions.push_back({"roll_in_shape", {{"nu", dims::kTorque / dims::kAngle, -100.0, 100.0},
                                         {"max_torque", dims::kTorque, 0.0, 12.0}}});
  s.motions.push_back({"sliding", {{"lambda", dims::kTorque, -100.0, 100.0},
                                   {"head_amplitude", dims::kTorque, 0.0, 12.0},
                                   {"head_frequency", dims::kAngularRate, -100.0, 100.0},
                                   {"max_torque", dims::kTorque, 0.0, 12.0}}});
  s.gains = {{"kp", dims::kTorque / dims::kAngle, 0.0, 1000.0},
             {"kd", dims::kTorque * dims::kTime / dims::kAngle, 0.0, 100.0}};
  for (uint32_t code = 1; code <= 255; ++code) {
    if (!protocol::IsKnownFaultCode(code)) continue;
    const auto c = static_cast<protocol::FaultCode>(code);
    if (protocol::IsFault(c)) s.fault_kinds.emplace_back(protocol::FaultName(c));
  }
  // Not a module's own fault: the daemon's supervisor reports a module that stops answering.
  s.fault_kinds.emplace_back("module_lost");
  scripting::TelemetryGroup module{"module", true, {}};
  module.fields = {Field("position", dims::kAngle),      Field("velocity", dims::kAngularRate),
                   Field("torque", dims::kTorque),       Field("current", dims::kCurrent),
                   Field("temperature", dims::kTemperature), Field("winding_temperature", dims::kTemperature),
                   Flag("present"),                      Flag("faulted")};
  scripting::TelemetryGroup chain{"chain", false, {Field("count", dims::kNone), Field("expected", dims::kNone)}};
  scripting::TelemetryGroup estimate{"estimate", false,
                                     {Field("roll", dims::kAngle), Field("pitch", dims::kAngle),
                                      Field("yaw", dims::kAngle), Flag("healthy"), Field("outliers", dims::kNone)}};
  scripting::TelemetryField bus_state;
  bus_state.name = "state";
  bus_state.type = scripting::ValueType::kString;
  bus_state.enum_values = {"ok", "warning", "passive", "bus_off", "lost"};
  scripting::TelemetryGroup bus{"bus", false, {Field("loss", dims::kNone), bus_state}};
  scripting::TelemetryGroup loop{"loop", false,
                                 {Field("period", dims::kTime), Field("period_error_p99", dims::kTime),
                                  Field("overruns", dims::kNone)}};
  scripting::TelemetryGroup compliance{"compliance", false, {Flag("on")}};
  s.telemetry = {module, chain, estimate, bus, loop, compliance};
  return s;
}

}  // namespace snake::daemon
