#pragma once

#include <limits>
#include <string>
#include <vector>

#include "snake/scripting/units.h"

// What the host (the daemon, or a test) offers a mission: its gaits, motions, gains, fault kinds
// and telemetry. The checker resolves every name against it; the scripting library itself knows
// no robot (it depends on common only). daemon/ builds the schema from the gaits library.
namespace snake::scripting {

enum class ValueType : uint8_t { kNumber, kBool, kString };

/// A named numeric argument (gait parameter, motion argument, gain). min/max are in base units;
/// the checker rejects a constant outside them, the host rejects a computed one at run time.
struct ParameterSpec {
  std::string name;
  Dim dim;
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};

struct GaitSpec {
  std::string name;
  std::vector<ParameterSpec> parameters;
};

/// A torque motion (roll_in_shape, sliding, ...): like a gait, with its own arguments.
struct MotionSpec {
  std::string name;
  std::vector<ParameterSpec> arguments;
};

struct TelemetryField {
  std::string name;
  ValueType type = ValueType::kNumber;
  Dim dim;
  std::vector<std::string> enum_values;  // kString fields: the values the host can report
};

/// `chain.count` is field "count" of group "chain"; `module[3].temperature` is field
/// "temperature" of the indexed group "module" (1-based, the chain's numbering from the head).
struct TelemetryGroup {
  std::string name;
  bool indexed = false;
  std::vector<TelemetryField> fields;
};

struct Schema {
  std::vector<GaitSpec> gaits;
  std::vector<MotionSpec> motions;
  std::vector<ParameterSpec> gains;
  std::vector<std::string> fault_kinds;
  /// Not "gait", "mission" or "event": those groups are the language's own (LANGUAGE.md).
  std::vector<TelemetryGroup> telemetry;
};

}  // namespace snake::scripting
