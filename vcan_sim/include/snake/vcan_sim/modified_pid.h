#pragma once

#include <limits>

// The "modified PID" of every loop of the module firmware (thesis Fig. B.8, App. B.3.3; spec
// thesis_sea_control.md section 6.2): a deadzone, a directional punch, output clamping, and an
// anti-windup that lets the integral fill only the headroom the PD part leaves.
//
//   e   = (|r - y| <= DZ) ? 0 : r - y          deadzone, not shifted (reading A7), boundary inclusive
//   uP  = Kp e + Punch sgn(e)                  no punch inside the deadzone
//   uD  = Kd (x - x_prev) / dt,  x = -y (derivative on measurement) or e; 0 on the first step
//   uPD = uP + uD                              punch counts as part of the PD output (reading A8)
//   A   = clamp(A + Ki e dt, -lim, +lim),  lim = max(0, L - |uPD|)   the state is clamped (A9)
//   u   = clamp(uPD + A, -Max, +Max)
namespace snake::vcan_sim {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct PidGains {
  double kp = 0;
  double ki = 0;
  double kd = 0;
  double deadzone = 0;
  double punch = 0;
  double output_max = 1;
  /// Anti-windup level L; NaN means L = output_max (reading A9).
  double integral_limit = kNaN;
  bool d_on_measurement = true;
  /// Alternative (a) of spec 6.2: e = sgn(e) max(0, |e| - DZ). Off by default.
  bool shifted_deadzone = false;
};

struct PidState {
  double integral = 0;
  double previous = 0;  // previous derivative input
  bool first = true;
  // Terms of the last step, for telemetry and tests.
  double p_term = 0;
  double d_term = 0;
};

/// One controller step. Real-time safe: no allocation, no branches on the heap.
double PidStep(const PidGains& gains, PidState* state, double target, double measured, double dt);

/// Forgets the integral and the derivative history (a loop that stops being commanded).
inline void PidReset(PidState* state) { *state = PidState{}; }

}  // namespace snake::vcan_sim
