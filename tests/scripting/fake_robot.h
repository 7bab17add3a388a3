#pragma once

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "snake/scripting/host.h"
#include "snake/scripting/schema.h"

// A stand-in for the daemon in simulated time: it records every command the mission sends as a
// line of text, and answers telemetry from values the test sets. Gait and set commands move its
// gait state (a ramp `over` a time is linear), so `wait until gait.x > ...` sees them.
namespace snake::scripting::testing {

class FakeRobot : public CommandSink, public TelemetryView {
 public:
  explicit FakeRobot(const Schema& schema) : schema_(schema) {
    SetDefaults();
  }

  void set_now(double now_s) { now_s_ = now_s; }
  /// Sets a telemetry value by path: ("module", "temperature", 3, 65.0); index 0 when unindexed.
  bool SetNumber(std::string_view group, std::string_view field, int index, double value) {
    const auto gf = Find(group, field);
    if (!gf) return false;
    values_[{gf->first, gf->second, index}] = Stored{value, {}};
    return true;
  }
  bool SetText(std::string_view group, std::string_view field, int index, std::string_view value) {
    const auto gf = Find(group, field);
    if (!gf) return false;
    const auto& f = schema_.telemetry[static_cast<std::size_t>(gf->first)].fields[static_cast<std::size_t>(gf->second)];
    for (std::size_t i = 0; i < f.enum_values.size(); ++i)
      if (f.enum_values[i] == value) {
        values_[{gf->first, gf->second, index}] = Stored{static_cast<double>(i), {}};
        return true;
      }
    return false;
  }
  /// Makes a reading unavailable with a reason.
  bool SetUnavailable(std::string_view group, std::string_view field, int index, std::string reason) {
    const auto gf = Find(group, field);
    if (!gf) return false;
    values_[{gf->first, gf->second, index}] = Stored{0.0, std::move(reason)};
    return true;
  }
  /// Refuse the next commands of this kind with a reason (the sink's "cannot do that now").
  void Refuse(CommandKind kind, std::string reason) { refusals_[kind] = std::move(reason); }

  const std::vector<std::string>& lines() const { return lines_; }
  const std::vector<Command>& commands() const { return commands_; }
  const std::vector<double>& command_times() const { return times_; }

  // --- CommandSink ---
  SinkResult Submit(const Command& c) override {
    if (auto it = refusals_.find(c.kind); it != refusals_.end()) {
      reason_ = it->second;
      return {false, reason_};
    }
    lines_.push_back(Render(c));
    Command copy = c;
    copy.args = {};
    commands_.push_back(copy);
    times_.push_back(c.time_s);
    switch (c.kind) {
      case CommandKind::kGait: {
        current_gait_ = -1;
        for (std::size_t g = 0; g < schema_.gaits.size(); ++g)
          if (schema_.gaits[g].name == c.name) current_gait_ = static_cast<int>(g);
        gait_.clear();
        if (current_gait_ >= 0)
          for (const auto& p : schema_.gaits[static_cast<std::size_t>(current_gait_)].parameters)
            gait_[p.name] = Ramp{0.0, 0.0, 0.0, 0.0};
        for (const auto& a : c.args) gait_[std::string(a.name)] = Ramp{a.value, a.value, now_s_, now_s_};
        break;
      }
      case CommandKind::kSet: {
        auto it = gait_.find(std::string(c.name));
        if (it == gait_.end()) {
          reason_ = "the current gait has no parameter '" + std::string(c.name) + "'";
          lines_.pop_back();
          commands_.pop_back();
          times_.pop_back();
          return {false, reason_};
        }
        if (const auto* spec = Parameter(c.name); spec != nullptr && !(spec->dim == c.value_dim)) {
          reason_ = std::string(c.name) + " of " + schema_.gaits[static_cast<std::size_t>(current_gait_)].name + " is in " +
                    ToString(spec->dim) + ", not " + ToString(c.value_dim);
          lines_.pop_back();
          commands_.pop_back();
          times_.pop_back();
          return {false, reason_};
        }
        const double from = it->second.At(now_s_);
        it->second = Ramp{from, c.value, now_s_, now_s_ + c.over_s};
        break;
      }
      case CommandKind::kComplianceOn:
      case CommandKind::kComplianceOff:
        SetNumber("compliance", "on", 0, c.kind == CommandKind::kComplianceOn ? 1.0 : 0.0);
        break;
      case CommandKind::kStop:
      case CommandKind::kRelease:
        current_gait_ = -1;
        gait_.clear();
        break;
      default: break;
    }
    return {};
  }

  // --- TelemetryView ---
  Reading Read(int group, int field, int index) const override {
    Reading r;
    const auto& g = schema_.telemetry[static_cast<std::size_t>(group)];
    const auto& f = g.fields[static_cast<std::size_t>(field)];
    if (g.indexed && (index < 1 || index > Count(group))) {
      reason_storage_ = "there is no " + g.name + "[" + std::to_string(index) + "]";
      r.reason = reason_storage_;
      return r;
    }
    auto it = values_.find({group, field, index});
    if (it == values_.end()) it = values_.find({group, field, -1});  // a default for every index
    if (it == values_.end()) {
      reason_storage_ = "no data";
      r.reason = reason_storage_;
      return r;
    }
    if (!it->second.unavailable.empty()) {
      reason_storage_ = it->second.unavailable;
      r.reason = reason_storage_;
      return r;
    }
    r.ok = true;
    r.number = it->second.value;
    r.boolean = it->second.value != 0.0;
    r.enum_index = f.type == ValueType::kString ? static_cast<int>(it->second.value) : -1;
    return r;
  }
  int Count(int group) const override {
    if (schema_.telemetry[static_cast<std::size_t>(group)].name != "module") return 0;
    const auto gf = Find("chain", "count");
    if (!gf) return 0;
    auto it = values_.find({gf->first, gf->second, 0});
    return it == values_.end() ? 0 : static_cast<int>(it->second.value);
  }
  int CurrentGait() const override { return current_gait_; }
  Reading ReadGaitParameter(std::string_view parameter) const override {
    Reading r;
    auto it = gait_.find(std::string(parameter));
    if (it == gait_.end()) {
      r.reason = current_gait_ < 0 ? "no gait is running" : "the current gait has no such parameter";
      return r;
    }
    r.ok = true;
    r.number = it->second.At(now_s_);
    return r;
  }

  /// One command as a golden-file line: "t=1.000 set amplitude 0.9 over=2".
  static std::string Render(const Command& c) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "t=%.3f ", c.time_s);
    std::string out = buf;
    out += ToString(c.kind);
    if (!c.name.empty()) out += " " + std::string(c.name);
    for (const auto& a : c.args) out += " " + std::string(a.name) + "=" + Num(a.value);
    if (c.kind == CommandKind::kSet || c.kind == CommandKind::kLifetime) out += " " + Num(c.value);
    if (c.kind == CommandKind::kSet && c.over_s > 0) out += " over=" + Num(c.over_s);
    if (!c.text.empty()) out += " " + std::string(c.text);
    return out;
  }
  static std::string Num(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v);
    return buf;
  }

 private:
  struct Stored {
    double value = 0.0;
    std::string unavailable;
  };
  struct Ramp {
    double from = 0, to = 0, t0 = 0, t1 = 0;
    double At(double t) const {
      if (t >= t1 || t1 <= t0) return to;
      if (t <= t0) return from;
      return from + (to - from) * (t - t0) / (t1 - t0);
    }
  };

  const ParameterSpec* Parameter(std::string_view name) const {
    if (current_gait_ < 0) return nullptr;
    for (const auto& p : schema_.gaits[static_cast<std::size_t>(current_gait_)].parameters)
      if (p.name == name) return &p;
    return nullptr;
  }

  std::optional<std::pair<int, int>> Find(std::string_view group, std::string_view field) const {
    for (std::size_t g = 0; g < schema_.telemetry.size(); ++g) {
      if (schema_.telemetry[g].name != group) continue;
      for (std::size_t f = 0; f < schema_.telemetry[g].fields.size(); ++f)
        if (schema_.telemetry[g].fields[f].name == field) return std::pair{static_cast<int>(g), static_cast<int>(f)};
    }
    return std::nullopt;
  }

  void SetDefaults() {
    SetNumber("chain", "count", 0, 16);
    SetNumber("chain", "expected", 0, 16);
    for (const auto* f : {"position", "velocity", "torque", "current", "faulted"}) SetNumber("module", f, -1, 0);
    SetNumber("module", "temperature", -1, 35);
    SetNumber("module", "winding_temperature", -1, 40);
    SetNumber("module", "present", -1, 1);
    for (const auto* f : {"roll", "pitch", "yaw", "outliers"}) SetNumber("estimate", f, 0, 0);
    SetNumber("estimate", "healthy", 0, 1);
    SetNumber("bus", "loss", 0, 0);
    SetText("bus", "state", 0, "ok");
    SetNumber("loop", "period", 0, 0.002);
    SetNumber("loop", "period_error_p99", 0, 20e-6);
    SetNumber("loop", "overruns", 0, 0);
    SetNumber("compliance", "on", 0, 0);
  }

  const Schema& schema_;
  double now_s_ = 0.0;
  std::map<std::tuple<int, int, int>, Stored> values_;
  std::map<CommandKind, std::string> refusals_;
  std::map<std::string, Ramp> gait_;
  int current_gait_ = -1;
  std::vector<std::string> lines_;
  std::vector<Command> commands_;
  std::vector<double> times_;
  std::string reason_;
  mutable std::string reason_storage_;
};

}  // namespace snake::scripting::testing
