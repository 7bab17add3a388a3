#include "snake/vcan_sim/link_impairment.h"

namespace snake::vcan_sim {

double ImpairedLink::Delay() {
  double d = p_.delay_s + (p_.jitter_s > 0 ? rng_.Uniform(0, p_.jitter_s) : 0.0);
  if (p_.reorder > 0 && rng_.Bernoulli(p_.reorder)) {
    d += p_.reorder_hold_s;
    ++reordered_;
  }
  return d;
}

int ImpairedLink::Schedule(double t_s, double arrivals[2]) {
  if (p_.loss > 0 && rng_.Bernoulli(p_.loss)) {
    ++lost_;
    return 0;
  }
  arrivals[0] = t_s + Delay();
  if (p_.duplicate > 0 && rng_.Bernoulli(p_.duplicate)) {
    ++duplicated_;
    arrivals[1] = t_s + Delay();
    return 2;
  }
  return 1;
}

}  // namespace snake::vcan_sim
