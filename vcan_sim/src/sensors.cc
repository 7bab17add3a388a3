#include "snake/vcan_sim/sensors.h"

#include <algorithm>
#include <cmath>

namespace snake::vcan_sim {
namespace {
constexpr double kTwoPi = 6.283185307179586;
}  // namespace

double Quantize(double value, double lsb) {
  if (lsb <= 0) return value;
  return std::round(value / lsb) * lsb;
}

Sensors::Sensors(const SensorParams& params, uint64_t seed) : params_(params), rng_(seed) {
  for (double& b : gyro_bias_) b = rng_.Normal(0, params_.imu.gyro_initial_bias_rad_s);
}

double Sensors::Encoder(const EncoderParams& p, double true_rad, bool stuck, double* held) {
  if (stuck && have_held_) return *held;
  const double lsb = kTwoPi / std::ldexp(1.0, p.bits_per_turn);
  const double v = Quantize(true_rad + p.bias_rad + rng_.Normal(0, p.noise_rad), lsb);
  *held = v;
  return v;
}

SensorReadings Sensors::Sample(const SeaState& plant, double supply_V, double board_true_C) {
  const AnalogParams& a = params_.analog;
  SensorReadings r;
  r.output_rad = Encoder(params_.output_encoder, plant.output_rad, faults_.output_encoder_stuck,
                         &held_output_);
  r.motor_rad = Encoder(params_.motor_encoder, plant.motor_rad, faults_.motor_encoder_stuck,
                        &held_motor_);
  have_held_ = true;
  r.current_A = Quantize(plant.winding_current_A + rng_.Normal(0, a.current_noise_A),
                         a.current_resolution_A);
  const double droop = plant.supply_current_A * a.bus_resistance_ohm;
  r.bus_voltage_V = Quantize(supply_V - droop + rng_.Normal(0, a.voltage_noise_V),
                             a.voltage_resolution_V);
  r.board_C = Quantize(board_true_C + rng_.Normal(0, a.temperature_noise_C),
                       a.temperature_resolution_C);
  return r;
}

ImuReading Sensors::SampleImu(const std::array<double, 3>& specific_force_m_s2,
                              const std::array<double, 3>& angular_rate_rad_s, double dt) {
  const ImuParams& p = params_.imu;
  ImuReading r;
  const double sign = faults_.imu_sign_flip ? -1.0 : 1.0;
  const double walk = p.gyro_bias_walk_rad_s_sqrt_s * std::sqrt(dt);
  for (size_t i = 0; i < 3; ++i) {
    gyro_bias_[i] += rng_.Normal(0, walk);
    const double a = sign * specific_force_m_s2[i] + p.accel_bias_m_s2[i] +
                     rng_.Normal(0, p.accel_noise_m_s2);
    const double g = sign * angular_rate_rad_s[i] + gyro_bias_[i] + rng_.Normal(0, p.gyro_noise_rad_s);
    const double ac = std::clamp(a, -p.accel_range_m_s2, p.accel_range_m_s2);
    const double gc = std::clamp(g, -p.gyro_range_rad_s, p.gyro_range_rad_s);
    r.saturated = r.saturated || ac != a || gc != g;
    r.accel_m_s2[i] = Quantize(ac, p.accel_resolution_m_s2);
    r.gyro_rad_s[i] = Quantize(gc, p.gyro_resolution_rad_s);
  }
  return r;
}

double Sensors::ReportedPosition(double encoder_rad) {
  if (params_.reported_position_noise_rad <= 0) return encoder_rad;
  return encoder_rad + rng_.Normal(0, params_.reported_position_noise_rad);
}

}  // namespace snake::vcan_sim
