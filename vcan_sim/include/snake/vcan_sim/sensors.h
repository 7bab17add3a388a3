#pragma once

#include <array>
#include <cstdint>

#include "snake/common/random.h"
#include "snake/vcan_sim/firmware.h"
#include "snake/vcan_sim/sea_plant.h"

// Sensor models of one module: two magnetic encoders, motor current, bus voltage, board
// temperature and a 3-axis accelerometer and gyro. Each has noise, resolution and bias; the
// defaults follow the spec where it gives numbers:
//   * IMU: thesis_estimation.md 7.6 (sigma_accel 0.3 m/s^2, sigma_gyro 0.02 rad/s, gyro bias
//     random walk 1e-3 rad/s/sqrt(s));
//   * encoders: 14 bits per turn (thesis_sea_control.md T4: torque LSB 3.068e-3 N*m).
// Reading taken for the encoders: the spec's sigma_phi = 0.01 rad (7.6) is the joint-angle
// noise the estimator is evaluated with, not the noise of each of the two encoders; applied to
// both it would put 0.11 N*m of noise on the deflection torque and make the torque loop's D term
// useless. So each encoder gets a magnetic encoder's jitter (0.5 mrad) and the estimator's
// sigma_phi is an extra, host-visible noise on the reported joint angle
// (`reported_position_noise_rad`, 0 by default; the 7.6 scenarios set 0.01).
namespace snake::vcan_sim {

struct EncoderParams {
  int bits_per_turn = 14;
  double noise_rad = 0.0005;
  double bias_rad = 0.0;
};

struct ImuParams {
  double accel_noise_m_s2 = 0.3;
  std::array<double, 3> accel_bias_m_s2{0, 0, 0};
  double accel_range_m_s2 = 39.24;        // +-4 g
  double accel_resolution_m_s2 = 0.0012;  // 16 bits over +-4 g
  double gyro_noise_rad_s = 0.02;
  double gyro_bias_walk_rad_s_sqrt_s = 1e-3;
  double gyro_initial_bias_rad_s = 0.0;   // sigma of each axis' bias at power-up
  double gyro_range_rad_s = 34.9;         // +-2000 deg/s
  double gyro_resolution_rad_s = 0.00107; // 16 bits over +-2000 deg/s
};

struct AnalogParams {
  double current_noise_A = 0.005;
  double current_resolution_A = 0.001;
  double voltage_noise_V = 0.05;
  double voltage_resolution_V = 0.01;
  double temperature_noise_C = 0.1;
  double temperature_resolution_C = 0.0625;
  double bus_resistance_ohm = 0.5;  // supply droop seen by the module
};

struct SensorParams {
  EncoderParams output_encoder;
  EncoderParams motor_encoder;
  ImuParams imu;
  AnalogParams analog;
  double reported_position_noise_rad = 0.0;
};

struct ImuReading {
  std::array<double, 3> accel_m_s2{0, 0, 0};
  std::array<double, 3> gyro_rad_s{0, 0, 0};
  bool saturated = false;
};

/// Faults injected into the sensors (vcan_sim fault injection).
struct SensorFaults {
  bool output_encoder_stuck = false;
  bool motor_encoder_stuck = false;
  bool imu_sign_flip = false;  // the Table 4.5 experiment: the IMU mounted upside down
};

class Sensors {
 public:
  Sensors(const SensorParams& params, uint64_t seed);

  /// Samples the actuator sensors for one tick.
  SensorReadings Sample(const SeaState& plant, double supply_V, double board_true_C);
  /// Samples the IMU from the true specific force and angular rate in the module frame.
  ImuReading SampleImu(const std::array<double, 3>& specific_force_m_s2,
                       const std::array<double, 3>& angular_rate_rad_s, double dt);
  /// Joint angle as reported to the host: the output encoder plus the optional extra noise.
  double ReportedPosition(double encoder_rad);

  SensorFaults* mutable_faults() { return &faults_; }
  const SensorFaults& faults() const { return faults_; }
  const std::array<double, 3>& gyro_bias() const { return gyro_bias_; }
  const SensorParams& params() const { return params_; }

 private:
  double Encoder(const EncoderParams& p, double true_rad, bool stuck, double* held);

  SensorParams params_;
  Rng rng_;
  SensorFaults faults_;
  double held_output_ = 0, held_motor_ = 0;
  bool have_held_ = false;
  std::array<double, 3> gyro_bias_{0, 0, 0};
};

/// Rounds `value` to a multiple of `lsb` (lsb <= 0: unchanged).
double Quantize(double value, double lsb);

}  // namespace snake::vcan_sim
