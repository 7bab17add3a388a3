#pragma once

// Valid ranges of module settings and setpoints, shared by the protobuf validator
// (meta_codec.cc) and the CAN object dictionary (object_dictionary.cc), so both transports
// accept exactly the same values. protocol/README.md lists them.
namespace snake::protocol::limits {

struct Range {
  double min;
  double max;
};

inline constexpr double kPi = 3.14159265358979323846;

// Setpoints (NaN means "not commanded" and is always accepted).
inline constexpr Range kPosition_rad{-kPi, kPi};
inline constexpr Range kVelocity_rad_s{-50, 50};
inline constexpr Range kTorque_Nm{-50, 50};
inline constexpr Range kPwm{-1, 1};

// Gains of one loop of the modified PID.
inline constexpr Range kGainKp{0, 1000};
inline constexpr Range kGainKi{0, 1000};
inline constexpr Range kGainKd{0, 100};
inline constexpr Range kGainDeadzone{0, 10};
inline constexpr Range kGainPunch{0, 100};
inline constexpr Range kGainOutputMax{0, 100};
inline constexpr Range kGainIntegralLimit{0, 100};

// Actuator model parameters.
inline constexpr Range kSpringConstant_Nm_rad{0.1, 100};
inline constexpr Range kDeflectionOffset_rad{-1, 1};
inline constexpr Range kTorqueFeedforward_pwm_Nm{0, 10};

// Timing and actions.
inline constexpr unsigned kMaxCommandLifetime_ms = 60000;  // 0 disables the watchdog
inline constexpr unsigned kMaxIdentify_ms = 60000;
inline constexpr unsigned kMaxLedChannel = 255;

}  // namespace snake::protocol::limits
