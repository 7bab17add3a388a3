#include "snake/gaits/parameter_control.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace snake::gaits {

std::string_view ToString(ParameterMode mode) {
  switch (mode) {
    case ParameterMode::kManual:
      return "manual";
    case ParameterMode::kCompliant:
      return "compliant";
    case ParameterMode::kAutomatic:
      return "automatic";
  }
  return "unknown";
}

void Validate(const ParameterControl& control, std::string_view name) {
  // The name is built into a string only on failure: a valid control validates without
  // allocating (the compliant controller's SetControl is allocation-free).
  const auto who = [&] { return std::string(name); };
  if (control.mode != ParameterMode::kManual && control.mode != ParameterMode::kCompliant &&
      control.mode != ParameterMode::kAutomatic) {
    throw std::invalid_argument(who() + ".mode = " + std::to_string(static_cast<int>(control.mode)) +
                                " is not manual (0), compliant (1) or automatic (2)");
  }
  if (!std::isfinite(control.rho)) {
    throw std::invalid_argument(who() + ".rho = " + std::to_string(control.rho) + " is not finite");
  }
  if (!std::isfinite(control.manual_rate_per_s)) {
    throw std::invalid_argument(who() + ".manual_rate_per_s = " + std::to_string(control.manual_rate_per_s) +
                                " is not finite");
  }
}

}  // namespace snake::gaits
