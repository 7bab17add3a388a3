#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

#include "snake/protocol/can_frame.h"
#include "snake/protocol/status.h"

// The fixed cyclic PDO mapping of a snake module (documented in protocol/CAN.md).
//
// One control cycle on the bus: the host sends every module's RPDO1, then SYNC. At SYNC each
// module latches its RPDO1 (all modules switch setpoints together: one transaction per cycle)
// and answers with TPDO1 (motion) and TPDO2 (IMU); TPDO3 (power/thermal) and TPDO4 (spring and
// fault masks) follow every N-th SYNC (transmission type N, default 10).
//
// Values are fixed-point, little-endian. For signed fields the most negative code (e.g. INT16_MIN)
// is reserved for "not commanded" / "not available" and decodes to NaN; encoding saturates to
// the largest magnitude code instead of wrapping, and reports which fields were clamped.
// Codecs are pure and allocation-free.
namespace snake::protocol::pdo {

inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Scales (SI units per least-significant bit).
inline constexpr double kPositionScale_rad = 1e-4;     // int16: +-3.2767 rad
inline constexpr double kVelocityScale_rad_s = 1e-3;   // int16: +-32.767 rad/s
inline constexpr double kTorqueScale_Nm = 1e-3;        // int16: +-32.767 N*m
inline constexpr double kAccelScale_m_s2 = 0.04;       // int11: +-40.92 m/s^2 (4.2 g)
inline constexpr double kGyroScale_rad_s = 0.015;      // int10: +-7.665 rad/s
inline constexpr double kCurrentScale_A = 1e-3;        // int16: +-32.767 A
inline constexpr double kVoltageScale_V = 0.01;        // uint16: 0..655.34 V (0xffff n/a)
inline constexpr double kTemperatureScale_C = 0.01;    // int16: +-327.67 degC
inline constexpr double kDeflectionScale_rad = 1e-4;   // int16: +-3.2767 rad

/// RPDO1 (0x200 + node, 7 bytes): the cyclic command. NaN = not commanded.
struct CyclicCommand {
  float position_rad = kNaN;
  float velocity_rad_s = kNaN;
  float torque_Nm = kNaN;   // tau_d + feed-forward (the module sums them anyway)
  uint8_t sequence = 0;     // host counter, echoed in TPDO1 (latency, loss, reordering)
};

// TPDO1 status bits.
inline constexpr uint8_t kStatusFaultLatched = 0x01;   // some fault code is active
inline constexpr uint8_t kStatusLimiting = 0x02;       // some limit code is active
inline constexpr uint8_t kStatusCommandExpired = 0x04; // command lifetime ran out
inline constexpr uint8_t kStatusDerating = 0x08;       // thermal derating active
inline constexpr uint8_t kStatusCounterShift = 4;      // bits 4..7: TPDO1 counter mod 16

/// TPDO1 (0x180 + node, 8 bytes): motion feedback, every SYNC.
struct MotionFeedback {
  float position_rad = kNaN;
  float velocity_rad_s = kNaN;
  float torque_Nm = kNaN;
  uint8_t ack_sequence = 0;  // sequence of the RPDO1 applied at this SYNC
  uint8_t status = 0;        // kStatus* bits; counter() in the high nibble
  uint8_t counter() const { return static_cast<uint8_t>(status >> kStatusCounterShift); }
};

/// TPDO2 (0x280 + node, 8 bytes): IMU, every SYNC. 64-bit little-endian word:
/// bits 0-10 accel x, 11-21 accel y, 22-32 accel z (int11), 33-42 gyro x, 43-52 gyro y,
/// 53-62 gyro z (int10), bit 63 = saturated (a channel was clipped by the sensor or the codec).
struct ImuFeedback {
  std::array<float, 3> accel_m_s2{kNaN, kNaN, kNaN};
  std::array<float, 3> gyro_rad_s{kNaN, kNaN, kNaN};
  bool saturated = false;
};

/// TPDO3 (0x380 + node, 8 bytes): power and thermal, every N-th SYNC.
struct PowerFeedback {
  float motor_current_A = kNaN;
  float bus_voltage_V = kNaN;
  float winding_temperature_C = kNaN;
  float board_temperature_C = kNaN;
};

/// TPDO4 (0x480 + node, 8 bytes): spring state and fault masks, every N-th SYNC.
/// fault_mask bit i = fault code i+1 (codes 1..16); limit_mask bit i = limit code 32+i (32..47).
struct SpringFeedback {
  float deflection_rad = kNaN;
  float motor_position_rad = kNaN;
  uint16_t fault_mask = 0;
  uint16_t limit_mask = 0;
};

/// Which fields an encoder clamped (bit i = the i-th field in declaration order).
struct EncodeReport {
  uint8_t clamped_fields = 0;
  bool ok() const { return clamped_fields == 0; }
};

EncodeReport EncodeCommand(uint8_t node_id, const CyclicCommand& in, CanFrame* out);
DecodeStatus DecodeCommand(const CanFrame& frame, uint8_t* node_id, CyclicCommand* out);

EncodeReport EncodeMotion(uint8_t node_id, const MotionFeedback& in, CanFrame* out);
DecodeStatus DecodeMotion(const CanFrame& frame, uint8_t* node_id, MotionFeedback* out);

EncodeReport EncodeImu(uint8_t node_id, const ImuFeedback& in, CanFrame* out);
DecodeStatus DecodeImu(const CanFrame& frame, uint8_t* node_id, ImuFeedback* out);

EncodeReport EncodePower(uint8_t node_id, const PowerFeedback& in, CanFrame* out);
DecodeStatus DecodePower(const CanFrame& frame, uint8_t* node_id, PowerFeedback* out);

EncodeReport EncodeSpring(uint8_t node_id, const SpringFeedback& in, CanFrame* out);
DecodeStatus DecodeSpring(const CanFrame& frame, uint8_t* node_id, SpringFeedback* out);

/// Signed fixed-point helpers, exposed for tests and for other mappings.
/// Encodes `value / scale` rounded to nearest into a `bits`-wide two's-complement code.
/// NaN gives the reserved code -2^(bits-1); out-of-range (or infinite) values saturate to
/// +-(2^(bits-1) - 1) and set *clamped.
int32_t ToFixed(double value, double scale, int bits, bool* clamped);
/// Inverse of ToFixed; the reserved code gives NaN.
float FromFixed(int32_t code, double scale, int bits);

/// Bus budget of this mapping, worst-case bit stuffing, 11-bit identifiers.
struct CyclicBudget {
  int bits_per_cycle = 0;        // everything sent in one average cycle
  double frames_per_cycle = 0;   // average
  double utilisation = 0;        // at the requested rate, 0..1+
  double max_rate_hz = 0;        // highest rate at utilisation_limit
  double bus_limited_rate_hz = 0;  // highest rate at 100 % utilisation
};
struct BudgetOptions {
  int num_modules = 16;
  double bitrate_bps = 1e6;
  double rate_hz = 100;
  int slow_divider = 10;         // TPDO3/TPDO4 transmission type (every N-th SYNC)
  double utilisation_limit = 0.75;
};
CyclicBudget ComputeCyclicBudget(const BudgetOptions& options);

}  // namespace snake::protocol::pdo
