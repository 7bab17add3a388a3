#pragma once

// Motor-winding thermal models (thesis App. B.3.4, Fig. B.10; spec thesis_sea_control.md
// section 8). The thesis gives the structure (winding, housing, sensor) but no values; every
// number here is the spec's placeholder (reading A11) and configurable.
namespace snake::vcan_sim {

/// The firmware's estimator: a two-node network anchored to the measured sensor temperature
/// T_s (spec 8.2). Explicit Euler with both fluxes computed before either update.
///   P = I^2 R_w(T_w),  R_w(T) = R_w20 (1 + alpha (T - 20))
///   C_w T_w' = P - (T_w - T_h)/R_wh;   C_h T_h' = (T_w - T_h)/R_wh - (T_h - T_s)/R_hs
struct ThermalEstimatorParams {
  double winding_resistance_20C_ohm = 69.9;
  double copper_coefficient_per_K = 0.0;  // 0.00393 for copper; 0 = constant resistance
  double winding_to_housing_K_W = 4.0;    // R_wh
  double winding_capacity_J_K = 2.0;      // C_w
  double housing_to_sensor_K_W = 6.0;     // R_hs
  double housing_capacity_J_K = 20.0;     // C_h
};

class ThermalEstimator {
 public:
  explicit ThermalEstimator(const ThermalEstimatorParams& params) : p_(params) {}

  /// Starts both nodes at the sensor temperature (power-up, reading of spec 8.2).
  void Reset(double sensor_C) {
    winding_C_ = sensor_C;
    housing_C_ = sensor_C;
  }
  /// One step with the measured winding current and sensor temperature.
  void Step(double current_A, double sensor_C, double dt);

  double winding_C() const { return winding_C_; }
  double housing_C() const { return housing_C_; }
  double power_W() const { return power_W_; }
  const ThermalEstimatorParams& params() const { return p_; }

 private:
  ThermalEstimatorParams p_;
  double winding_C_ = 25;
  double housing_C_ = 25;
  double power_W_ = 0;
};

/// The emulator's "true" thermal plant: an open three-node chain winding -> housing -> module
/// body (where the board temperature sensor sits) -> ambient (spec 8.2, "optional three-node
/// chain for the emulator's true plant"). Placeholder values, chosen so that the stall power
/// of 33 W heats the winding by about 70 K in a few seconds, as in Fig. B.10.
struct ThermalPlantParams {
  double winding_resistance_20C_ohm = 69.9;
  double copper_coefficient_per_K = 0.00393;
  double winding_to_housing_K_W = 4.0;
  double winding_capacity_J_K = 2.0;
  double housing_to_body_K_W = 6.0;
  double housing_capacity_J_K = 20.0;
  double body_to_ambient_K_W = 8.0;
  double body_capacity_J_K = 60.0;
  double ambient_C = 25.0;
  double electronics_power_W = 1.92;  // resting 40 mA at 48 V (Table B.1), heats the body
};

class ThermalPlant {
 public:
  explicit ThermalPlant(const ThermalPlantParams& params);
  void Step(double winding_current_A, double dt);

  double winding_C() const { return winding_C_; }
  double housing_C() const { return housing_C_; }
  double body_C() const { return body_C_; }
  double power_W() const { return power_W_; }
  void set_ambient_C(double t) { p_.ambient_C = t; }

 private:
  ThermalPlantParams p_;
  double winding_C_;
  double housing_C_;
  double body_C_;
  double power_W_ = 0;
};

/// PWM limit from the winding estimate (spec 8.4, reading A12): 1 up to T_warn, linear to 0 at
/// T_max, 0 above.
double ThermalDerating(double winding_C, double warn_C, double max_C);

}  // namespace snake::vcan_sim
