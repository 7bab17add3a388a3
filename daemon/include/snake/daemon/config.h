#pragma once

#include <filesystem>
#include <iosfwd>
#include <string>
#include <string_view>
#include <vector>

#include "snaked/v1/config.pb.h"

// snaked's configuration file: protobuf text format (daemon/proto/snaked/v1/config.proto, the
// schema and every default), parsed with protobuf's TextFormat, then checked as a whole. The
// daemon only ever sees a configuration that passed ValidateConfig with every default filled
// in. Setup code: allocates, throws.
namespace snake::daemon {

using snaked::v1::DaemonConfig;

/// Where the defaults of the daemon's paths come from. systemd sets $RUNTIME_DIRECTORY and
/// $STATE_DIRECTORY for RuntimeDirectory= and StateDirectory= (the first entry when there are
/// several); without them (a developer's shell) the defaults are relative: ./snaked-run and
/// ./snaked-state. No absolute path of any machine is built in.
struct ConfigEnvironment {
  std::string runtime_directory = "snaked-run";
  std::string state_directory = "snaked-state";
  /// The CLI socket's default group: "snaked" under systemd (snaked.service runs as that
  /// user, systemd/sysusers.d creates the group), "" (the daemon's own group) in a developer's
  /// shell, where the group usually does not exist. FromProcess() decides by $RUNTIME_DIRECTORY.
  std::string cli_group = "snaked";
  /// $RUNTIME_DIRECTORY / $STATE_DIRECTORY when set and not empty, else the relative defaults.
  static ConfigEnvironment FromProcess();
};

/// Parses `text` (named `file_name` in messages), fills in the defaults and validates.
/// @throws std::invalid_argument with every problem found, one per line:
///   syntax and unknown fields: "<file>:<line>:<col>: <protobuf's message>" (1-based);
///   values: "<file>:<line>:<col>: <field path>: <what is wrong>" or
///           "<file>:<line>:<col>: <field path> = <value> is outside [lo, hi]", where the place
///   is the value's, or the enclosing block's for a missing field (no place if there is none).
DaemonConfig ParseConfig(std::string_view text, std::string_view file_name, const ConfigEnvironment& env);
DaemonConfig ParseConfig(std::string_view text, std::string_view file_name);

/// Reads and parses a file (messages name it as given).
/// @throws std::invalid_argument as ParseConfig, or naming the file that cannot be read.
DaemonConfig LoadConfig(const std::filesystem::path& path, const ConfigEnvironment& env);
DaemonConfig LoadConfig(const std::filesystem::path& path);

/// Fills in every absent field with its default (config.proto's comments). Idempotent.
void ApplyDefaults(DaemonConfig* config, const ConfigEnvironment& env);

/// Checks a configuration with the defaults applied (semantic checks only; no place in the
/// messages). @throws std::invalid_argument "<source>: <field path>: ..." one problem a line.
void ValidateConfig(const DaemonConfig& config, std::string_view source);

/// One emulated chain "sim" of 16 modules on the in-process bus, 500 Hz, every other default
/// (paths from `env`). Valid. What `snaked --sim` and an empty configuration run.
DaemonConfig DefaultSimConfig(const ConfigEnvironment& env);
DaemonConfig DefaultSimConfig();

/// `snaked --sim` on top of a configuration: its chains replaced by DefaultSimConfig's chain
/// (and e-stop overrides naming the old chains dropped); the rest kept.
DaemonConfig WithEmulatedChain(DaemonConfig config, const ConfigEnvironment& env);

/// The configuration in text format (the effective one, for --check-config and the log).
std::string ToText(const DaemonConfig& config);

/// `snaked --check-config PATH`: loads and validates, prints "<path>: OK" and a summary to
/// `out` or the errors to `err`. Returns the process exit status (0 valid, 1 not).
int CheckConfigFile(const std::filesystem::path& path, const ConfigEnvironment& env, std::ostream& out,
                    std::ostream& err);

// ---------------------------------------------------------------------------------------------
// SIGHUP: what may change while running.

/// One field that differs between the running and the new configuration.
struct ConfigChange {
  std::string field;   // path, e.g. "log.max_age_days", "chains[1]"
  std::string before;  // text-format value ("" when absent)
  std::string after;
  std::string reason;  // why it was refused (empty when applied)
};

/// The outcome of comparing the running configuration with a newly loaded one (both complete:
/// LoadConfig's output). Live-safe changes (daemon/README.md, "What SIGHUP may change"):
///   - log retention (max_age_days, max_size_mb) and raw_can;
///   - the estimator's outlier detection on/off, its threshold and the rate divider;
///   - gaits: default_gait and blend_time_s; max_joint_velocity_rad_s only when lowered;
///   - safety limits only when they tighten (a higher min_rad, a lower max, a lower
///     temperature, fewer module_loss_cycles, DEGRADE -> STOP_CHAIN);
///   - the CLI socket's mode and group (the socket is chmod/chown'ed in place).
/// Everything else needs a restart and is refused, with the reason: chains (they are opened
/// and discovered at start), the control rate, real-time settings and CPU affinity, the
/// filter kind (its state would restart), loosened safety limits and changed limit
/// strategies, e-stop actions and the command lifetime (the modules are configured with it
/// at start), the log directory and the socket path. A field no rule covers is refused.
struct ReloadPlan {
  std::vector<ConfigChange> applied;
  std::vector<ConfigChange> refused;
  /// The running configuration with the applied changes: what the daemon runs after SIGHUP.
  DaemonConfig result;
  bool changed() const { return !applied.empty() || !refused.empty(); }
  /// One line per change, "applied log.max_age_days: 30 -> 7" / "refused control.rate_hz:
  /// 500 -> 250 (needs a restart: ...)", or "no changes".
  std::string Describe() const;
};

/// Decides what a reload does. If applying the live-safe changes alone would leave an
/// inconsistent configuration (e.g. the gait speed above a tightened safety speed while the
/// gait speed's own change is refused), every change is refused and the reason says so.
ReloadPlan PlanReload(const DaemonConfig& running, const DaemonConfig& next);

/// The reload rule's field paths (leaves of the schema, repeated fields as a whole), for the
/// test that every field of config.proto has a rule.
std::vector<std::string> ReloadRuleFields();

}  // namespace snake::daemon
