#include "snake/vcan_sim/modified_pid.h"

#include <algorithm>
#include <cmath>

namespace snake::vcan_sim {

double PidStep(const PidGains& g, PidState* s, double target, double measured, double dt) {
  const double raw = target - measured;
  double e = 0;
  if (g.shifted_deadzone) {
    e = raw > 0 ? std::max(0.0, raw - g.deadzone) : std::min(0.0, raw + g.deadzone);
  } else {
    e = std::abs(raw) <= g.deadzone ? 0.0 : raw;
  }
  const double sign = e > 0 ? 1.0 : (e < 0 ? -1.0 : 0.0);
  const double u_p = g.kp * e + g.punch * sign;
  const double x = g.d_on_measurement ? -measured : e;
  const double u_d = s->first ? 0.0 : g.kd * (x - s->previous) / dt;
  s->previous = x;
  s->first = false;
  const double u_pd = u_p + u_d;
  const double level = std::isnan(g.integral_limit) ? g.output_max : g.integral_limit;
  const double headroom = std::max(0.0, level - std::abs(u_pd));
  s->integral = std::clamp(s->integral + g.ki * e * dt, -headroom, headroom);
  s->p_term = u_p;
  s->d_term = u_d;
  return std::clamp(u_pd + s->integral, -g.output_max, g.output_max);
}

}  // namespace snake::vcan_sim
