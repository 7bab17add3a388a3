#include "snake/vcan_sim/thermal.h"

#include <algorithm>

namespace snake::vcan_sim {

void ThermalEstimator::Step(double current_A, double sensor_C, double dt) {
  const double r = p_.winding_resistance_20C_ohm *
                   (1.0 + p_.copper_coefficient_per_K * (winding_C_ - 20.0));
  power_W_ = current_A * current_A * r;
  const double q_wh = (winding_C_ - housing_C_) / p_.winding_to_housing_K_W;
  const double q_hs = (housing_C_ - sensor_C) / p_.housing_to_sensor_K_W;
  winding_C_ += (power_W_ - q_wh) * dt / p_.winding_capacity_J_K;
  housing_C_ += (q_wh - q_hs) * dt / p_.housing_capacity_J_K;
}

ThermalPlant::ThermalPlant(const ThermalPlantParams& params)
    : p_(params), winding_C_(params.ambient_C), housing_C_(params.ambient_C), body_C_(params.ambient_C) {}

void ThermalPlant::Step(double winding_current_A, double dt) {
  const double r = p_.winding_resistance_20C_ohm *
                   (1.0 + p_.copper_coefficient_per_K * (winding_C_ - 20.0));
  power_W_ = winding_current_A * winding_current_A * r;
  const double q_wh = (winding_C_ - housing_C_) / p_.winding_to_housing_K_W;
  const double q_hb = (housing_C_ - body_C_) / p_.housing_to_body_K_W;
  const double q_ba = (body_C_ - p_.ambient_C) / p_.body_to_ambient_K_W;
  winding_C_ += (power_W_ - q_wh) * dt / p_.winding_capacity_J_K;
  housing_C_ += (q_wh - q_hb) * dt / p_.housing_capacity_J_K;
  body_C_ += (q_hb + p_.electronics_power_W - q_ba) * dt / p_.body_capacity_J_K;
}

double ThermalDerating(double winding_C, double warn_C, double max_C) {
  if (winding_C <= warn_C) return 1.0;
  if (winding_C >= max_C) return 0.0;
  return std::clamp((max_C - winding_C) / (max_C - warn_C), 0.0, 1.0);
}

}  // namespace snake::vcan_sim
