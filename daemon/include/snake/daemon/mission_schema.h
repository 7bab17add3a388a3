#pragma once

#include <optional>
#include <string_view>

#include "snake/gaits/gait_parameters.h"
#include "snake/scripting/schema.h"

// The mission language's view of this robot: the gaits library's gaits and parameters, the
// Ch. 9 torque motions, the module gains, the fault kinds of protocol/ and the telemetry the
// daemon publishes. snakectl check and snaked compile missions against the same schema.
namespace snake::daemon {

/// Script names drop the gaits library's unit suffix ("amplitude_rad" -> "amplitude",
/// "temporal_frequency_cycles_s" -> "temporal_frequency"); the unit becomes the dimension, so
/// `0.5Hz` and `3.14rad/s` both fill a cycles/s parameter.
scripting::Schema MissionSchema();

/// A script parameter of a gait, mapped back to the library: its name and the factor from the
/// language's base units to the library's (1 / (2 pi) for cycles).
struct LibraryParameter {
  std::string_view name;
  double scale_from_base = 1.0;
};
std::optional<LibraryParameter> ToLibraryParameter(gaits::GaitKind kind, std::string_view script_name);
std::optional<gaits::GaitKind> GaitKindFromName(std::string_view name);

}  // namespace snake::daemon
