#include "snake/protocol/meta_codec.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

#include "snake/protocol/limits.h"

namespace snake::protocol {
namespace {

using limits::Range;

MetaResult OutOfRange(const char* field, const char* reason, double value) {
  MetaResult r;
  r.status = MetaStatus::kOutOfRange;
  r.field = field;
  r.reason = reason;
  r.value = value;
  return r;
}

// Setpoints and gains: NaN allowed where it means "not commanded".
bool InRange(double v, Range r) { return std::isfinite(v) && v >= r.min && v <= r.max; }

#define SNAKE_CHECK_RANGE(msg, getter, path, range, reason)                        \
  if ((msg).has_##getter() && !InRange((msg).getter(), range)) {                   \
    return OutOfRange(path, reason, static_cast<double>((msg).getter()));          \
  }
#define SNAKE_CHECK_SETPOINT(msg, getter, path, range, reason)                     \
  if ((msg).has_##getter() && !std::isnan((msg).getter()) &&                       \
      !InRange((msg).getter(), range)) {                                           \
    return OutOfRange(path, reason, static_cast<double>((msg).getter()));          \
  }
#define SNAKE_CHECK_MEASURED(msg, getter, path)                                    \
  if ((msg).has_##getter() && std::isinf((msg).getter())) {                        \
    return OutOfRange(path, "must be finite, or NaN when not available",           \
                      static_cast<double>((msg).getter()));                        \
  }
#define SNAKE_CHECK_MAX(msg, getter, path, max, reason)                            \
  if ((msg).has_##getter() && (msg).getter() > (max)) {                            \
    return OutOfRange(path, reason, static_cast<double>((msg).getter()));          \
  }
#define SNAKE_CHECK_ENUM(msg, getter, path, valid_fn, reason)                      \
  if ((msg).has_##getter() && !valid_fn((msg).getter())) {                         \
    return OutOfRange(path, reason, static_cast<double>((msg).getter()));          \
  }
#define SNAKE_RETURN_IF_BAD(expr)                                                  \
  do {                                                                             \
    const MetaResult r_ = (expr);                                                  \
    if (!r_.ok()) return r_;                                                       \
  } while (false)

// Field paths are static strings so that validation never allocates.
struct LoopPaths {
  const char* kp;
  const char* ki;
  const char* kd;
  const char* deadzone;
  const char* punch;
  const char* output_max;
  const char* integral_limit;
};

MetaResult ValidateLoop(const v1::LoopGains& g, const LoopPaths& p) {
  SNAKE_CHECK_RANGE(g, kp, p.kp, limits::kGainKp, "must be finite and in [0, 1000]");
  SNAKE_CHECK_RANGE(g, ki, p.ki, limits::kGainKi, "must be finite and in [0, 1000]");
  SNAKE_CHECK_RANGE(g, kd, p.kd, limits::kGainKd, "must be finite and in [0, 100]");
  SNAKE_CHECK_RANGE(g, deadzone, p.deadzone, limits::kGainDeadzone,
                    "must be finite and in [0, 10]");
  SNAKE_CHECK_RANGE(g, punch, p.punch, limits::kGainPunch, "must be finite and in [0, 100]");
  SNAKE_CHECK_RANGE(g, output_max, p.output_max, limits::kGainOutputMax,
                    "must be finite and in [0, 100]");
  SNAKE_CHECK_RANGE(g, integral_limit, p.integral_limit, limits::kGainIntegralLimit,
                    "must be finite and in [0, 100]");
  return {};
}

#define SNAKE_LOOP_PATHS(prefix)                                                       \
  LoopPaths {                                                                          \
    prefix ".kp", prefix ".ki", prefix ".kd", prefix ".deadzone", prefix ".punch",     \
        prefix ".output_max", prefix ".integral_limit"                                 \
  }

MetaResult ValidateGains(const v1::ControllerGains& g, bool in_info) {
  if (g.has_position()) {
    SNAKE_RETURN_IF_BAD(ValidateLoop(g.position(), in_info ? SNAKE_LOOP_PATHS("info.gains.position")
                                                           : SNAKE_LOOP_PATHS("command.gains.position")));
  }
  if (g.has_velocity()) {
    SNAKE_RETURN_IF_BAD(ValidateLoop(g.velocity(), in_info ? SNAKE_LOOP_PATHS("info.gains.velocity")
                                                           : SNAKE_LOOP_PATHS("command.gains.velocity")));
  }
  if (g.has_torque()) {
    SNAKE_RETURN_IF_BAD(ValidateLoop(g.torque(), in_info ? SNAKE_LOOP_PATHS("info.gains.torque")
                                                         : SNAKE_LOOP_PATHS("command.gains.torque")));
  }
  SNAKE_CHECK_RANGE(g, spring_constant_nm_per_rad,
                    in_info ? "info.gains.spring_constant_nm_per_rad"
                            : "command.gains.spring_constant_nm_per_rad",
                    limits::kSpringConstant_Nm_rad, "must be finite and in [0.1, 100] N*m/rad");
  SNAKE_CHECK_RANGE(g, deflection_offset_rad,
                    in_info ? "info.gains.deflection_offset_rad"
                            : "command.gains.deflection_offset_rad",
                    limits::kDeflectionOffset_rad, "must be finite and in [-1, 1] rad");
  SNAKE_CHECK_RANGE(g, torque_feedforward_pwm_per_nm,
                    in_info ? "info.gains.torque_feedforward_pwm_per_nm"
                            : "command.gains.torque_feedforward_pwm_per_nm",
                    limits::kTorqueFeedforward_pwm_Nm, "must be finite and in [0, 10] PWM/(N*m)");
  return {};
}

bool PolicyValid(int v) {
  return v1::LifetimePolicy_IsValid(v) && v != v1::LIFETIME_POLICY_UNSPECIFIED;
}
bool PortValid(int v) { return v == v1::PORT_PROXIMAL || v == v1::PORT_DISTAL; }

MetaResult ValidateCommand(const v1::Command& c) {
  SNAKE_CHECK_SETPOINT(c, position_rad, "command.position_rad", limits::kPosition_rad,
                       "must be NaN (not commanded) or finite in [-pi, pi] rad");
  SNAKE_CHECK_SETPOINT(c, velocity_rad_s, "command.velocity_rad_s", limits::kVelocity_rad_s,
                       "must be NaN (not commanded) or finite in [-50, 50] rad/s");
  SNAKE_CHECK_SETPOINT(c, torque_nm, "command.torque_nm", limits::kTorque_Nm,
                       "must be NaN (not commanded) or finite in [-50, 50] N*m");
  SNAKE_CHECK_SETPOINT(c, feedforward_torque_nm, "command.feedforward_torque_nm",
                       limits::kTorque_Nm,
                       "must be NaN (not commanded) or finite in [-50, 50] N*m");
  SNAKE_CHECK_SETPOINT(c, pwm, "command.pwm", limits::kPwm,
                       "must be NaN (not commanded) or finite in [-1, 1]");
  if (c.has_gains()) SNAKE_RETURN_IF_BAD(ValidateGains(c.gains(), false));
  SNAKE_CHECK_MAX(c, command_lifetime_ms, "command.command_lifetime_ms",
                  limits::kMaxCommandLifetime_ms, "must be at most 60000 ms (0 disables)");
  SNAKE_CHECK_ENUM(c, lifetime_policy, "command.lifetime_policy", PolicyValid,
                   "must be ZERO_TORQUE, HOLD_POSITION or DAMP");
  if (c.has_led()) {
    SNAKE_CHECK_MAX(c.led(), red, "command.led.red", limits::kMaxLedChannel, "must be in [0, 255]");
    SNAKE_CHECK_MAX(c.led(), green, "command.led.green", limits::kMaxLedChannel,
                    "must be in [0, 255]");
    SNAKE_CHECK_MAX(c.led(), blue, "command.led.blue", limits::kMaxLedChannel,
                    "must be in [0, 255]");
  }
  return {};
}

MetaResult ValidateVector(const v1::Vector3& v, const char* px, const char* py, const char* pz) {
  SNAKE_CHECK_MEASURED(v, x, px);
  SNAKE_CHECK_MEASURED(v, y, py);
  SNAKE_CHECK_MEASURED(v, z, pz);
  return {};
}

MetaResult ValidateFeedback(const v1::Feedback& f) {
  SNAKE_CHECK_MEASURED(f, position_rad, "feedback.position_rad");
  SNAKE_CHECK_MEASURED(f, velocity_rad_s, "feedback.velocity_rad_s");
  SNAKE_CHECK_MEASURED(f, torque_nm, "feedback.torque_nm");
  SNAKE_CHECK_MEASURED(f, deflection_rad, "feedback.deflection_rad");
  SNAKE_CHECK_MEASURED(f, motor_position_rad, "feedback.motor_position_rad");
  SNAKE_CHECK_MEASURED(f, motor_current_a, "feedback.motor_current_a");
  SNAKE_CHECK_MEASURED(f, bus_voltage_v, "feedback.bus_voltage_v");
  SNAKE_CHECK_MEASURED(f, board_temperature_c, "feedback.board_temperature_c");
  SNAKE_CHECK_MEASURED(f, winding_temperature_c, "feedback.winding_temperature_c");
  SNAKE_CHECK_MEASURED(f, position_command_rad, "feedback.position_command_rad");
  SNAKE_CHECK_MEASURED(f, velocity_command_rad_s, "feedback.velocity_command_rad_s");
  SNAKE_CHECK_MEASURED(f, torque_command_nm, "feedback.torque_command_nm");
  SNAKE_CHECK_MEASURED(f, pwm, "feedback.pwm");
  if (f.has_accelerometer_m_s2()) {
    SNAKE_RETURN_IF_BAD(ValidateVector(f.accelerometer_m_s2(), "feedback.accelerometer_m_s2.x",
                                       "feedback.accelerometer_m_s2.y",
                                       "feedback.accelerometer_m_s2.z"));
  }
  if (f.has_gyro_rad_s()) {
    SNAKE_RETURN_IF_BAD(ValidateVector(f.gyro_rad_s(), "feedback.gyro_rad_s.x",
                                       "feedback.gyro_rad_s.y", "feedback.gyro_rad_s.z"));
  }
  return {};
}

constexpr uint64_t kMaxMac = (uint64_t{1} << 48) - 1;

MetaResult ValidateIdentity(const v1::Identity& id, const char* mac_path, const char* type_path) {
  SNAKE_CHECK_MAX(id, mac, mac_path, kMaxMac, "must fit in 48 bits");
  SNAKE_CHECK_ENUM(id, type, type_path, v1::ModuleType_IsValid,
                   "must be HEAD, BODY, TAIL or BRIDGED");
  return {};
}

MetaResult ValidateNeighbor(const v1::Neighbor& n, bool proximal) {
  if (n.has_identity()) {
    SNAKE_RETURN_IF_BAD(ValidateIdentity(
        n.identity(), proximal ? "info.proximal.identity.mac" : "info.distal.identity.mac",
        proximal ? "info.proximal.identity.type" : "info.distal.identity.type"));
  }
  SNAKE_CHECK_ENUM(n, remote_port, proximal ? "info.proximal.remote_port" : "info.distal.remote_port",
                   PortValid, "must be PROXIMAL or DISTAL");
  return {};
}

MetaResult ValidateInfo(const v1::Info& i) {
  if (i.has_identity()) {
    SNAKE_RETURN_IF_BAD(ValidateIdentity(i.identity(), "info.identity.mac", "info.identity.type"));
  }
  if (i.has_proximal()) SNAKE_RETURN_IF_BAD(ValidateNeighbor(i.proximal(), true));
  if (i.has_distal()) SNAKE_RETURN_IF_BAD(ValidateNeighbor(i.distal(), false));
  if (i.has_gains()) SNAKE_RETURN_IF_BAD(ValidateGains(i.gains(), true));
  SNAKE_CHECK_MAX(i, command_lifetime_ms, "info.command_lifetime_ms",
                  limits::kMaxCommandLifetime_ms, "must be at most 60000 ms (0 disables)");
  SNAKE_CHECK_ENUM(i, lifetime_policy, "info.lifetime_policy", PolicyValid,
                   "must be ZERO_TORQUE, HOLD_POSITION or DAMP");
  return {};
}

}  // namespace

const char* MetaStatusName(MetaStatus s) {
  switch (s) {
    case MetaStatus::kOk: return "ok";
    case MetaStatus::kTooLarge: return "message too large";
    case MetaStatus::kBufferTooSmall: return "output buffer too small";
    case MetaStatus::kMalformed: return "malformed message";
    case MetaStatus::kUnsupportedVersion: return "unsupported protocol version";
    case MetaStatus::kOutOfRange: return "out of range";
  }
  return "unknown";
}

std::string MetaResult::ToString() const {
  std::string s = MetaStatusName(status);
  if (*field != '\0') {
    char value_text[32];
    std::snprintf(value_text, sizeof value_text, "%g", value);
    s += std::string(": ") + field + " = " + value_text;
  }
  if (*reason != '\0') s += std::string(" (") + reason + ")";
  return s;
}

MetaResult ValidateMeta(const v1::MetaMessage& m) {
  if (m.has_header() && m.header().has_protocol_version() &&
      static_cast<uint32_t>(m.header().protocol_version()) != kProtocolVersion) {
    MetaResult r;
    r.status = MetaStatus::kUnsupportedVersion;
    r.field = "header.protocol_version";
    r.reason = "this module speaks protocol version 1";
    r.value = m.header().protocol_version();
    return r;
  }
  if (m.has_command()) SNAKE_RETURN_IF_BAD(ValidateCommand(m.command()));
  if (m.has_request()) {
    SNAKE_CHECK_MAX(m.request(), identify_ms, "request.identify_ms", limits::kMaxIdentify_ms,
                    "must be at most 60000 ms");
  }
  if (m.has_feedback()) SNAKE_RETURN_IF_BAD(ValidateFeedback(m.feedback()));
  if (m.has_info()) SNAKE_RETURN_IF_BAD(ValidateInfo(m.info()));
  if (m.has_link_announce()) {
    const auto& a = m.link_announce();
    if (a.has_identity()) {
      SNAKE_RETURN_IF_BAD(ValidateIdentity(a.identity(), "link_announce.identity.mac",
                                           "link_announce.identity.type"));
    }
    SNAKE_CHECK_ENUM(a, port, "link_announce.port", PortValid, "must be PROXIMAL or DISTAL");
  }
  if (m.has_rejection()) {
    SNAKE_CHECK_ENUM(m.rejection(), code, "rejection.code", v1::RejectCode_IsValid,
                     "must be a known RejectCode");
    SNAKE_CHECK_ENUM(m.rejection(), fault, "rejection.fault", v1::FaultCode_IsValid,
                     "must be a known FaultCode");
  }
  return {};
}

MetaResult EncodeMeta(const v1::MetaMessage& message, std::span<uint8_t> out, size_t max_bytes) {
  MetaResult r = ValidateMeta(message);
  if (!r.ok()) return r;
  const size_t size = message.ByteSizeLong();
  if (size > max_bytes) {
    r.status = MetaStatus::kTooLarge;
    r.value = static_cast<double>(size);
    return r;
  }
  if (size > out.size()) {
    r.status = MetaStatus::kBufferTooSmall;
    r.value = static_cast<double>(size);
    return r;
  }
  if (!message.SerializeWithCachedSizesToArray(out.data())) {
    r.status = MetaStatus::kMalformed;
    return r;
  }
  r.size = size;
  return r;
}

MetaResult DecodeMeta(std::span<const uint8_t> in, v1::MetaMessage* message, size_t max_bytes) {
  MetaResult r;
  if (in.size() > max_bytes) {
    r.status = MetaStatus::kTooLarge;
    r.value = static_cast<double>(in.size());
    return r;
  }
  if (!message->ParseFromArray(in.data(), static_cast<int>(in.size()))) {
    r.status = MetaStatus::kMalformed;
    return r;
  }
  r = ValidateMeta(*message);
  r.size = in.size();
  return r;
}

std::string FormatMetaText(const v1::MetaMessage& message) {
  std::string out;
  google::protobuf::TextFormat::PrintToString(message, &out);
  return out;
}

namespace {
class CollectFirstError final : public google::protobuf::io::ErrorCollector {
 public:
  void AddError(int line, google::protobuf::io::ColumnNumber column,
                const std::string& message) override {
    if (first_.empty()) {
      first_ = std::to_string(line + 1) + ":" + std::to_string(column + 1) + ": " + message;
    }
  }
  const std::string& first() const { return first_; }

 private:
  std::string first_;
};
}  // namespace

v1::MetaMessage ParseMetaText(std::string_view text) {
  v1::MetaMessage m;
  google::protobuf::TextFormat::Parser parser;
  CollectFirstError errors;
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(std::string(text), &m)) {
    throw std::invalid_argument(errors.first().empty() ? "meta-message text does not parse"
                                                       : errors.first());
  }
  return m;
}

}  // namespace snake::protocol
