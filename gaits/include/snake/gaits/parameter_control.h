#pragma once

#include <cstdint>
#include <string_view>

// How one gait parameter is commanded each tick (gait spec 2.8 and 4.1, thesis 3.1.3 and 5.1).
// The compliant controllers, pole climbing and pipe navigation, all form their commands
// through this one law:
//
//   manual      alpha_cmd = previous command + rate dt    (a fixed value has rate 0;
//                                                          gamma = omega t has rate omega)
//   compliant   alpha_cmd = alpha_hat + rho                (the estimate plus a constant offset)
//   automatic   alpha_cmd = an external value              (phi from the head's roll)
//
// The compliant law is exact (C1): no low-pass acts on it, because a filter between the
// estimate and the command would change the closed loop the thesis tuned rho for. Only the
// operator-set values may be smoothed (gait spec 4.2 step 5), which is the generator's job.
namespace snake::gaits {

enum class ParameterMode : uint8_t {
  kManual = 0,
  kCompliant = 1,
  kAutomatic = 2,
};
std::string_view ToString(ParameterMode mode);

struct ParameterControl {
  ParameterMode mode = ParameterMode::kManual;
  /// kCompliant: the offset from the estimate, in the parameter's unit (rad, cycles, SL ...).
  /// Its sign is meaningful (C5): rho < 0 commands less than estimated.
  double rho = 0;
  /// kManual: the command integrates this rate, in the parameter's unit per second.
  double manual_rate_per_s = 0;
};

/// @throws std::invalid_argument naming `name` when rho or the rate is not finite or the mode
/// is not one of the enumerators.
void Validate(const ParameterControl& control, std::string_view name);

/// One tick of the law. Real-time safe. `previous_command` is the last command of this
/// parameter (manual mode), `estimate` the filter's alpha_hat (compliant mode) and `external`
/// the automatic value (automatic mode); the inputs a mode does not use are ignored.
inline double CommandParameter(const ParameterControl& control, double previous_command, double estimate,
                               double external, double dt_s) noexcept {
  switch (control.mode) {
    case ParameterMode::kCompliant:
      return estimate + control.rho;
    case ParameterMode::kAutomatic:
      return external;
    case ParameterMode::kManual:
    default:
      return previous_command + control.manual_rate_per_s * dt_s;
  }
}

}  // namespace snake::gaits
