#include "snake/daemon/mission_host.h"

#include <cmath>
#include <cstring>
#include <stdexcept>

#include "snake/daemon/mission_schema.h"
#include "snake/daemon/torque_motion.h"

namespace snake::daemon {
namespace {

int GroupIndex(const scripting::Schema& schema, std::string_view name) {
  for (std::size_t i = 0; i < schema.telemetry.size(); ++i)
    if (schema.telemetry[i].name == name) return static_cast<int>(i);
  throw std::invalid_argument("MissionHost: the schema has no telemetry group '" + std::string(name) +
                              "'; build it with daemon::MissionSchema()");
}

void CopyName(char* out, std::size_t size, std::string_view name) {
  const std::size_t n = std::min(name.size(), size - 1);
  if (n > 0) std::memcpy(out, name.data(), n);  // an empty view may have a null data()
  out[n] = '\0';
}

scripting::Reading Number(double v) {
  scripting::Reading r;
  r.ok = true;
  r.number = v;
  return r;
}
scripting::Reading Flag(bool v) {
  scripting::Reading r;
  r.ok = true;
  r.boolean = v;
  r.number = v ? 1.0 : 0.0;
  return r;
}

}  // namespace

MissionHost::MissionHost(const scripting::Schema& schema, const SeqLock<TelemetrySnapshot>& telemetry,
                         SpscQueue<ControlCommand>& commands, MissionHostOptions options)
    : schema_(schema), telemetry_(telemetry), commands_(commands), options_(std::move(options)) {
  module_group_ = GroupIndex(schema, "module");
  chain_group_ = GroupIndex(schema, "chain");
  estimate_group_ = GroupIndex(schema, "estimate");
  bus_group_ = GroupIndex(schema, "bus");
  loop_group_ = GroupIndex(schema, "loop");
  compliance_group_ = GroupIndex(schema, "compliance");
  reason_.reserve(256);
}

void MissionHost::Refresh() {
  snapshot_ = telemetry_.Read();
  if (!commanded_view()) {
    // Everything sent has been applied: the control thread's state is the truth (it may have
    // stopped the gait itself, e.g. on a fault).
    gait_running_ = snapshot_.gait_running;
    gait_ = snapshot_.gait;
  }
}

scripting::SinkResult MissionHost::Refuse(std::string reason) {
  reason_ = std::move(reason);
  return {false, reason_};
}

scripting::SinkResult MissionHost::Push(const ControlCommand& command) {
  ControlCommand c = command;
  c.sequence = sent_ + 1;
  // The control thread drains the queue every cycle; a full queue means it is not running.
  if (!commands_.TryPush(c)) return Refuse("the control loop is not taking commands (queue full)");
  sent_ = c.sequence;
  switch (c.kind) {
    case ControlCommand::Kind::kGait:
    case ControlCommand::Kind::kSet:
      gait_running_ = true;
      gait_ = c.gait;
      break;
    case ControlCommand::Kind::kStop:
    case ControlCommand::Kind::kRelease:
    case ControlCommand::Kind::kHold:
    case ControlCommand::Kind::kMotion:
      gait_running_ = false;  // a torque motion replaces the gait
      break;
    default: break;
  }
  return {};
}

const scripting::ParameterSpec* MissionHost::GaitSpec(gaits::GaitKind kind, std::string_view parameter) const {
  for (const auto& g : schema_.gaits) {
    if (g.name != gaits::ToString(kind)) continue;
    for (const auto& spec : g.parameters)
      if (spec.name == parameter) return &spec;
  }
  return nullptr;
}

scripting::SinkResult MissionHost::Submit(const scripting::Command& c) {
  using scripting::CommandKind;
  ControlCommand out;
  const bool moves = c.kind == CommandKind::kGait || c.kind == CommandKind::kSet ||
                     c.kind == CommandKind::kComplianceOn || c.kind == CommandKind::kMotion ||
                     c.kind == CommandKind::kGains;
  if (moves && options_.motion_refusal) {
    if (std::string why = options_.motion_refusal(); !why.empty()) return Refuse(std::move(why));
  }
  switch (c.kind) {
    case CommandKind::kLog:
    case CommandKind::kMark:
      if (options_.log) options_.log(c.kind == CommandKind::kLog ? "mission log" : "mission mark", c.text);
      return {};
    case CommandKind::kGait: {
      const auto kind = GaitKindFromName(c.name);
      if (!kind) return Refuse("unknown gait '" + std::string(c.name) + "'");
      out.kind = ControlCommand::Kind::kGait;
      out.gait = gaits::DefaultParameters(*kind);
      for (const auto& a : c.args) {
        const auto p = ToLibraryParameter(*kind, a.name);
        if (!p) return Refuse("gait " + std::string(c.name) + " has no parameter '" + std::string(a.name) + "'");
        gaits::SetParameter(out.gait, p->name, a.value * p->scale_from_base);
      }
      try {
        gaits::Validate(out.gait);
      } catch (const std::invalid_argument& e) {
        return Refuse(e.what());
      }
      return Push(out);
    }
    case CommandKind::kSet: {
      if (!gait_running_) return Refuse("no gait is running");
      const gaits::GaitKind kind = gaits::KindOf(gait_);
      const auto p = ToLibraryParameter(kind, c.name);
      if (!p) {
        return Refuse("the running gait " + std::string(gaits::ToString(kind)) + " has no parameter '" +
                      std::string(c.name) + "'");
      }
      // The checker could not always know the gait: the unit the command carries must be this gait's.
      if (const auto* spec = GaitSpec(kind, c.name); spec != nullptr && !(spec->dim == c.value_dim))
        return Refuse(std::string(c.name) + " of " + std::string(gaits::ToString(kind)) + " is in " +
                      scripting::ToString(spec->dim) + ", not " + scripting::ToString(c.value_dim));
      out.kind = ControlCommand::Kind::kSet;
      out.gait = gait_;
      gaits::SetParameter(out.gait, p->name, c.value * p->scale_from_base);
      try {
        gaits::Validate(out.gait);
      } catch (const std::invalid_argument& e) {
        return Refuse(e.what());
      }
      out.over_s = c.over_s;
      return Push(out);
    }
    case CommandKind::kComplianceOn: {
      if (!gait_running_) return Refuse("compliance needs a running gait");
      const gaits::GaitKind kind = gaits::KindOf(gait_);
      if (!options_.compliance_any_gait && !HasCompliantModel(kind))
        return Refuse("snaked has no compliant model for " + std::string(gaits::ToString(kind)) +
                      " (only rolling_helix, pole_climbing and pipe_crawl)");
      out.kind = ControlCommand::Kind::kComplianceOn;
      for (const auto& a : c.args) {
        const auto p = ToLibraryParameter(kind, a.name);
        if (!p) return Refuse("the running gait " + std::string(gaits::ToString(kind)) + " has no parameter '" + std::string(a.name) + "'");
        if (out.value_count == ControlCommand::kMaxValues) return Refuse("too many compliance parameters");
        if (!(a.value >= 0) || !std::isfinite(a.value)) return Refuse("rho " + std::string(a.name) + " must be finite and >= 0");
        if (const auto* spec = GaitSpec(kind, a.name); spec != nullptr && !(spec->dim == a.dim))
          return Refuse("rho " + std::string(a.name) + " of " + std::string(gaits::ToString(kind)) + " is in " +
                        scripting::ToString(spec->dim) + ", not " + scripting::ToString(a.dim));
        CopyName(out.names[static_cast<std::size_t>(out.value_count)].text, sizeof out.names[0].text, p->name);
        out.values[static_cast<std::size_t>(out.value_count++)] = a.value * p->scale_from_base;
      }
      return Push(out);
    }
    case CommandKind::kMotion:
    case CommandKind::kGains: {
      if (c.kind == CommandKind::kMotion && !options_.torque_motions)
        return Refuse("snaked does not run the torque motions yet");
      if (c.kind == CommandKind::kGains && !options_.module_gains)
        return Refuse(options_.module_gains_refusal.empty() ? std::string("snaked does not send module gains yet")
                                                            : options_.module_gains_refusal);
      out.kind = c.kind == CommandKind::kMotion ? ControlCommand::Kind::kMotion : ControlCommand::Kind::kGains;
      CopyName(out.motion, sizeof out.motion, c.name);
      const std::vector<scripting::ParameterSpec>* specs = &schema_.gains;
      for (const auto& m : schema_.motions)
        if (c.kind == CommandKind::kMotion && m.name == c.name) specs = &m.arguments;
      for (const auto& a : c.args) {
        if (out.value_count == ControlCommand::kMaxValues) return Refuse("too many arguments");
        if (!std::isfinite(a.value)) return Refuse(std::string(a.name) + " is not finite");
        // Constants were range-checked by the checker; computed values are checked here.
        for (const auto& spec : *specs) {
          if (spec.name == a.name && (a.value < spec.min || a.value > spec.max)) {
            return Refuse(std::string(a.name) + " = " + scripting::FormatQuantity(a.value, spec.dim) +
                          " is outside its range [" + scripting::FormatQuantity(spec.min, spec.dim) + ", " +
                          scripting::FormatQuantity(spec.max, spec.dim) + "]");
          }
        }
        CopyName(out.names[static_cast<std::size_t>(out.value_count)].text, sizeof out.names[0].text, a.name);
        out.values[static_cast<std::size_t>(out.value_count++)] = a.value;
      }
      // The library's own checks (nu = 0, head_amplitude over max_torque, ...) here, off the
      // control thread, with its message.
      if (c.kind == CommandKind::kMotion) {
        if (std::string why = TorqueMotionProblem(out, options_.module_count, options_.head_joint_lateral); !why.empty())
          return Refuse(why);
      }
      return Push(out);
    }
    case CommandKind::kComplianceOff: out.kind = ControlCommand::Kind::kComplianceOff; return Push(out);
    case CommandKind::kHold: out.kind = ControlCommand::Kind::kHold; return Push(out);
    case CommandKind::kStop: out.kind = ControlCommand::Kind::kStop; return Push(out);
    case CommandKind::kRelease: out.kind = ControlCommand::Kind::kRelease; return Push(out);
    case CommandKind::kLifetime:
      out.kind = ControlCommand::Kind::kLifetime;
      out.value = c.value;
      if (!(c.value >= 0.01 && c.value <= 60.0))
        return Refuse("lifetime " + scripting::FormatNumber(c.value * 1e3) + " ms is outside [10 ms, 60 s]");
      if (options_.rate_hz > 0 && c.value * options_.rate_hz < 3.0)
        return Refuse("lifetime " + scripting::FormatNumber(c.value * 1e3) + " ms" +
                      " is shorter than 3 control periods at " + scripting::FormatNumber(options_.rate_hz) + " Hz");
      return Push(out);
  }
  return Refuse("unknown command");
}

scripting::Reading MissionHost::Read(int group, int field, int index) const {
  const std::string_view name = schema_.telemetry[static_cast<std::size_t>(group)].fields[static_cast<std::size_t>(field)].name;
  scripting::Reading none;
  if (group == module_group_) {
    if (index < 1 || index > snapshot_.module_count) {
      none.reason = "no such module in the chain";
      return none;
    }
    const auto& m = snapshot_.modules[static_cast<std::size_t>(index - 1)];
    if (name == "present") return Flag(m.present);
    if (!m.present) {
      none.reason = "the module is not answering";
      return none;
    }
    if (name == "position") return Number(m.position_rad);
    if (name == "velocity") return Number(m.velocity_rad_s);
    if (name == "torque") return Number(m.torque_Nm);
    if (name == "current") return Number(m.current_A);
    if (name == "temperature") return Number(m.temperature_degC);
    if (name == "winding_temperature") return Number(m.winding_temperature_degC);
    if (name == "faulted") return Flag(m.faulted);
  } else if (group == chain_group_) {
    if (name == "count") return Number(snapshot_.module_count);
    if (name == "expected") return Number(snapshot_.expected_modules);
  } else if (group == estimate_group_) {
    if (name == "healthy") return Flag(snapshot_.estimator_healthy);
    if (name == "outliers") return Number(snapshot_.outliers);
    if (!snapshot_.estimate_valid) {
      none.reason = "no estimate yet";
      return none;
    }
    if (name == "roll") return Number(snapshot_.roll_rad);
    if (name == "pitch") return Number(snapshot_.pitch_rad);
    if (name == "yaw") return Number(snapshot_.yaw_rad);
  } else if (group == bus_group_) {
    if (name == "loss") return Number(snapshot_.bus_loss);
    if (name == "state") {
      scripting::Reading r;
      r.ok = true;
      r.enum_index = snapshot_.bus_state;
      return r;
    }
  } else if (group == loop_group_) {
    if (name == "period") return Number(snapshot_.loop_period_s);
    if (name == "period_error_p99") return Number(snapshot_.loop_period_error_p99_s);
    if (name == "overruns") return Number(snapshot_.loop_overruns);
  } else if (group == compliance_group_) {
    if (name == "on") return Flag(snapshot_.compliance_on);
  }
  none.reason = "not published by this daemon";
  return none;
}

int MissionHost::Count(int group) const { return group == module_group_ ? snapshot_.module_count : 0; }

int MissionHost::CurrentGait() const {
  const bool running = commanded_view() ? gait_running_ : snapshot_.gait_running;
  if (!running) return -1;
  const std::string_view name = gaits::ToString(gaits::KindOf(commanded_view() ? gait_ : snapshot_.gait));
  for (std::size_t i = 0; i < schema_.gaits.size(); ++i)
    if (schema_.gaits[i].name == name) return static_cast<int>(i);
  return -1;
}

scripting::Reading MissionHost::ReadGaitParameter(std::string_view parameter) const {
  scripting::Reading r;
  // While commands are on their way, the value commanded; then what the control thread runs
  // (during a ramp, the ramp's present value).
  const bool running = commanded_view() ? gait_running_ : snapshot_.gait_running;
  const gaits::GaitParameters& gait = commanded_view() ? gait_ : snapshot_.gait;
  if (!running) {
    r.reason = "no gait is running";
    return r;
  }
  const gaits::GaitKind kind = gaits::KindOf(gait);
  const auto p = ToLibraryParameter(kind, parameter);
  const auto v = p ? gaits::GetParameter(gait, p->name) : std::nullopt;
  if (!v) {
    r.reason = "the running gait has no such parameter";
    return r;
  }
  return Number(*v / p->scale_from_base);
}

}  // namespace snake::daemon
