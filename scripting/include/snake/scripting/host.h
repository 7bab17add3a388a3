#pragma once

#include <span>
#include <string_view>

#include "snake/scripting/token.h"
#include "snake/scripting/units.h"

// How a running mission meets the daemon: commands leave only through a CommandSink, telemetry
// is read through a TelemetryView, and time is whatever the host passes to Interpreter::Tick().
namespace snake::scripting {

enum class CommandKind : uint8_t {
  kGait,           // name = gait, args = the parameters given (others keep the host's defaults)
  kSet,            // name = parameter, value, over_s (0: immediately)
  kComplianceOn,   // args = rho per parameter
  kComplianceOff,
  kMotion,         // name = torque motion, args
  kHold,           // hold the current posture
  kStop,           // stop the gait (modules hold position)
  kRelease,        // zero torque
  kGains,          // args = gains
  kLifetime,       // value = command lifetime in s
  kLog,            // text
  kMark,           // text
};
std::string_view ToString(CommandKind kind);

struct CommandArg {
  std::string_view name;
  double value = 0.0;  // base units (rad, s, Nm, ...; LANGUAGE.md "Units")
  Dim dim;             // the sink refuses a unit the running gait's parameter does not have
};

/// Views in a Command are valid only during CommandSink::Submit().
struct Command {
  CommandKind kind = CommandKind::kStop;
  std::string_view name;
  std::span<const CommandArg> args;
  double value = 0.0;
  Dim value_dim;  // kSet: the value's unit (checked against the running gait by the sink)
  double over_s = 0.0;
  std::string_view text;
  SourceLocation location;  // the statement that sent it
  double time_s = 0.0;      // the mission clock when it was sent
};

/// The sink refuses what it cannot do now (a parameter the current gait does not have, a value
/// out of range, motion while e-stopped) with a one-line reason: the mission then fails with a
/// runtime error at the statement. Nothing is dropped silently.
struct SinkResult {
  bool accepted = true;
  std::string_view reason;  // valid until the next Submit()
};

class CommandSink {
 public:
  virtual ~CommandSink() = default;
  virtual SinkResult Submit(const Command& command) = 0;
};

/// One telemetry reading. ok = false means "not available now" (module absent, no estimate
/// yet) with a reason; reading it is a runtime error at the expression, never a default value.
struct Reading {
  bool ok = false;
  double number = 0.0;   // kNumber, in base units
  bool boolean = false;  // kBool
  int enum_index = -1;   // kString: index into the field's enum_values
  std::string_view reason;
};

/// Group and field indices are those of the Schema the mission was compiled against; index is
/// the 1-based module number for indexed groups, 0 otherwise.
class TelemetryView {
 public:
  virtual ~TelemetryView() = default;
  virtual Reading Read(int group, int field, int index) const = 0;
  /// How many entries an indexed group has now (module[*] iterates 1..Count).
  virtual int Count(int group) const = 0;
  /// The current gait: index into Schema::gaits, or -1 for none.
  virtual int CurrentGait() const = 0;
  /// `gait.<parameter>`: the current gait's commanded value of that parameter (base units).
  virtual Reading ReadGaitParameter(std::string_view parameter) const = 0;
};

}  // namespace snake::scripting
