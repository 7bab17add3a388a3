#pragma once

#include <cstdint>

#include "snake/common/random.h"

// Packet-level link faults for the emulator's transports (UDP, serial links, the CAN hub):
// loss, delay with jitter, duplication and reordering. Seeded, so a scenario replays exactly.
namespace snake::vcan_sim {

struct LinkImpairment {
  double loss = 0;          // probability that a packet is lost
  double delay_s = 0;       // fixed one-way delay
  double jitter_s = 0;      // plus a uniform random delay in [0, jitter_s)
  double duplicate = 0;     // probability that a packet arrives twice
  double reorder = 0;       // probability that a packet is held back behind the next ones
  double reorder_hold_s = 2e-3;  // how long a reordered packet is held
  bool active() const { return loss > 0 || delay_s > 0 || jitter_s > 0 || duplicate > 0 || reorder > 0; }
};

class ImpairedLink {
 public:
  ImpairedLink(const LinkImpairment& impairment, uint64_t seed) : p_(impairment), rng_(seed) {}

  /// The fate of one packet sent at `t_s`: writes 0, 1 or 2 arrival times into `arrivals` and
  /// returns how many.
  int Schedule(double t_s, double arrivals[2]);

  const LinkImpairment& impairment() const { return p_; }
  void set_impairment(const LinkImpairment& p) { p_ = p; }
  uint64_t lost() const { return lost_; }
  uint64_t duplicated() const { return duplicated_; }
  uint64_t reordered() const { return reordered_; }

 private:
  double Delay();

  LinkImpairment p_;
  Rng rng_;
  uint64_t lost_ = 0, duplicated_ = 0, reordered_ = 0;
};

}  // namespace snake::vcan_sim
