#include "snake/vcan_sim/sim_can_bus.h"

#include <linux/can/error.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "snake/protocol/can_timing.h"

namespace snake::vcan_sim {

using protocol::CanFrame;

// ---- endpoint ----

class SimCanBus::Endpoint final : public drivers::CanBus {
 public:
  Endpoint(SimCanBus* bus, std::string name, int index)
      : bus_(bus), name_(std::move(name)), index_(index) {}
  ~Endpoint() override {
    if (bus_ != nullptr) bus_->Detach(this);
  }

  bool TrySend(const CanFrame& frame) override {
    std::lock_guard<std::recursive_mutex> lock(bus_->mu_);
    const bool ok = bus_->Enqueue(index_, frame, bus_->now_s_);
    if (ok) {
      ++stats_.tx_frames;
    } else {
      ++stats_.tx_refused;
    }
    return ok;
  }

  size_t Poll(std::span<drivers::CanRxFrame> out) override {
    std::lock_guard<std::recursive_mutex> lock(bus_->mu_);
    size_t n = 0;
    while (n < out.size() && !rx_.empty()) {
      out[n++] = rx_.front();
      rx_.pop_front();
    }
    stats_.rx_frames += n;
    return n;
  }

  size_t FlushTx() override {
    std::lock_guard<std::recursive_mutex> lock(bus_->mu_);
    // Only frames still waiting for arbitration: the one on the wire (if any) has already
    // been delivered in this model, as it would be on a real bus.
    Participant& p = bus_->participants_[static_cast<size_t>(index_)];
    const size_t dropped = p.tx.size();
    p.tx.clear();
    return dropped;
  }

  drivers::CanBusStats stats() const override {
    std::lock_guard<std::recursive_mutex> lock(bus_->mu_);
    drivers::CanBusStats s = stats_;
    const Participant& p = bus_->participants_[static_cast<size_t>(index_)];
    s.state = p.bus_off ? drivers::CanBusState::kBusOff
                        : p.tec > 127 ? drivers::CanBusState::kErrorPassive
                                      : p.tec > 95 ? drivers::CanBusState::kErrorWarning
                                                   : drivers::CanBusState::kErrorActive;
    return s;
  }
  std::string name() const override { return "sim:" + name_; }

  // Called with the bus mutex held.
  void Push(const CanFrame& f, double t_s, size_t depth) {
    if (rx_.size() >= depth) {
      ++stats_.rx_dropped;
      ++bus_->stats_.dropped_rx_overflow;
      return;
    }
    if (f.error()) ++stats_.error_frames;
    rx_.push_back({f, static_cast<int64_t>(std::llround(t_s * 1e9))});
  }

 private:
  friend class SimCanBus;
  SimCanBus* bus_;
  std::string name_;
  int index_;
  std::deque<drivers::CanRxFrame> rx_;
  drivers::CanBusStats stats_;
};

// ---- bus ----

SimCanBus::SimCanBus(const SimCanBusOptions& options) : options_(options) {}

SimCanBus::~SimCanBus() {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  for (Participant& p : participants_) {
    if (p.endpoint != nullptr) p.endpoint->bus_ = nullptr;
  }
}

int SimCanBus::AddNode(const std::string& name, Listener listener) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  Participant p;
  p.name = name;
  p.listener = std::move(listener);
  participants_.push_back(std::move(p));
  return static_cast<int>(participants_.size() - 1);
}

std::shared_ptr<drivers::CanBus> SimCanBus::Connect(const std::string& name) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  Participant p;
  p.name = name;
  participants_.push_back(std::move(p));
  const int index = static_cast<int>(participants_.size() - 1);
  auto e = std::make_shared<Endpoint>(this, name, index);
  participants_.back().endpoint = e.get();
  return e;
}

void SimCanBus::Detach(Endpoint* e) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  for (Participant& p : participants_) {
    if (p.endpoint == e) {
      p.endpoint = nullptr;
      p.tx.clear();
    }
  }
}

bool SimCanBus::Enqueue(int index, const CanFrame& frame, double at_s) {
  Participant& p = participants_[static_cast<size_t>(index)];
  if (p.bus_off || p.tx.size() >= options_.tx_queue_depth) return false;
  p.tx.push_back({frame, at_s});
  return true;
}

bool SimCanBus::NodeSend(int node, const CanFrame& frame, double at_s) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  return Enqueue(node, frame, at_s);
}

double SimCanBus::now_s() const {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  return now_s_;
}

double SimCanBus::FrameSeconds(const CanFrame& f) const {
  const int bits = options_.exact_bit_stuffing
                       ? protocol::ExactFrameBits(f)
                       : protocol::WorstCaseFrameBits(f.remote() ? 0 : f.len, f.extended());
  return bits / options_.bitrate_bps;
}

int SimCanBus::Find(const std::string& name) const {
  for (size_t i = 0; i < participants_.size(); ++i) {
    if (participants_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

void SimCanBus::Deliver(int sender, const CanFrame& frame, double t_end) {
  for (size_t i = 0; i < participants_.size(); ++i) {
    Participant& p = participants_[i];
    const bool own = static_cast<int>(i) == sender;
    if (own && !(options_.receive_own && p.endpoint != nullptr)) continue;
    if (!own && loss_ > 0 && loss_rng_.Bernoulli(loss_)) {
      ++stats_.dropped_by_loss;
      continue;
    }
    if (p.listener) {
      p.listener(frame, t_end);
    } else if (p.endpoint != nullptr) {
      p.endpoint->Push(frame, t_end, options_.rx_queue_depth);
    }
  }
}

void SimCanBus::DeliverErrorFrame(double t, uint32_t error_class) {
  CanFrame e;
  e.can_id = protocol::kCanErrFlag | error_class;
  e.len = CAN_ERR_DLC;
  if (error_class & CAN_ERR_PROT) {
    e.data[2] = CAN_ERR_PROT_BIT;
    e.data[3] = CAN_ERR_PROT_LOC_UNSPEC;
  }
  for (Participant& p : participants_) {
    if (p.endpoint != nullptr) p.endpoint->Push(e, t, options_.rx_queue_depth);
  }
  ++stats_.error_frames;
}

void SimCanBus::AdvanceTo(double t_s) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  // Bus-off nodes recover after their restart time (128 x 11 recessive bits at the least).
  const auto recover = [&](double t) {
    for (Participant& p : participants_) {
      if (p.bus_off && p.recover_at_s >= 0 && t >= p.recover_at_s) {
        p.bus_off = false;
        p.tec = 0;
        p.recover_at_s = -1;
        if (p.endpoint != nullptr) {
          CanFrame r;
          r.can_id = protocol::kCanErrFlag | CAN_ERR_RESTARTED;
          r.len = CAN_ERR_DLC;
          p.endpoint->Push(r, t, options_.rx_queue_depth);
        }
      }
    }
  };
  for (;;) {
    // The earliest moment anyone wants the bus.
    double earliest = std::numeric_limits<double>::infinity();
    for (Participant& p : participants_) {
      if (!p.bus_off && !p.tx.empty()) earliest = std::min(earliest, p.tx.front().at_s);
    }
    const double start = std::max(bus_free_at_s_, earliest);
    if (!(start <= t_s)) break;
    recover(start);
    // Arbitration among everyone waiting at `start`: the lowest identifier wins (an 11-bit
    // identifier before a 29-bit one with the same base; a data frame before a remote frame).
    int winner = -1;
    uint64_t best = std::numeric_limits<uint64_t>::max();
    const auto priority = [](const CanFrame& f) {
      const uint32_t id = f.id();
      const uint64_t base = f.extended() ? (id >> 18) : id;
      const uint64_t ext = f.extended() ? (uint64_t{1} << 19 | (id & 0x3ffff)) : 0;
      return (base << 21) | (ext << 1) | (f.remote() ? 1u : 0u);
    };
    for (size_t i = 0; i < participants_.size(); ++i) {
      const Participant& p = participants_[i];
      if (p.bus_off || p.tx.empty() || p.tx.front().at_s > start) continue;
      const uint64_t pr = priority(p.tx.front().frame);
      if (pr < best) {
        best = pr;
        winner = static_cast<int>(i);
      }
    }
    if (winner < 0) break;
    const CanFrame frame = participants_[static_cast<size_t>(winner)].tx.front().frame;
    // Others sending the same identifier at once: identical frames merge, different ones
    // collide (a bit error in the data field) and must be sent again.
    std::vector<int> same;
    bool collision = false;
    for (size_t i = 0; i < participants_.size(); ++i) {
      const Participant& p = participants_[i];
      if (static_cast<int>(i) == winner || p.bus_off || p.tx.empty() || p.tx.front().at_s > start) continue;
      if (priority(p.tx.front().frame) != best) continue;
      same.push_back(static_cast<int>(i));
      if (!(p.tx.front().frame == frame)) collision = true;
    }
    const bool noise = error_rate_ > 0 && error_rng_.Bernoulli(error_rate_);
    if (collision || noise) {
      // Error frame after the faulty bit: modelled as the frame up to its data plus the 14
      // bits of an error frame and intermission.
      const double duration = (protocol::UnstuffedFrameBits(frame.len, frame.extended()) / 2 + 14) /
                              options_.bitrate_bps;
      bus_free_at_s_ = start + duration;
      stats_.busy_s += duration;
      ++stats_.collisions;
      std::vector<int> senders = same;
      senders.push_back(winner);
      for (int s : senders) {
        Participant& p = participants_[static_cast<size_t>(s)];
        p.tec += 8;
        if (p.tec > 255) {
          // Bus-off: pending frames are aborted; the controller restarts by itself after
          // restart_s (128 x 11 recessive bits at the least), as SocketCAN's restart-ms and
          // the modules' CAN peripherals do.
          p.bus_off = true;
          p.tx.clear();
          p.recover_at_s = bus_free_at_s_ + options_.restart_s;
          if (p.endpoint != nullptr) {
            CanFrame b;
            b.can_id = protocol::kCanErrFlag | CAN_ERR_BUSOFF;
            b.len = CAN_ERR_DLC;
            p.endpoint->Push(b, bus_free_at_s_, options_.rx_queue_depth);
          }
        }
      }
      DeliverErrorFrame(bus_free_at_s_, CAN_ERR_PROT);
      continue;
    }
    const double duration = FrameSeconds(frame);
    const double end = start + duration;
    bus_free_at_s_ = end;
    stats_.busy_s += duration;
    stats_.bits += static_cast<uint64_t>(std::llround(duration * options_.bitrate_bps));
    ++stats_.frames;
    std::vector<int> senders = same;
    senders.push_back(winner);
    for (int s : senders) {
      Participant& p = participants_[static_cast<size_t>(s)];
      p.tx.pop_front();
      if (p.tec > 0) --p.tec;
      if (p.babbler && end < p.babble_until_s) p.tx.push_back({frame, end});
    }
    // Delivery happens at the end of the frame; a listener may queue an answer right away.
    now_s_ = std::max(now_s_, end);
    Deliver(winner, frame, end);
  }
  recover(t_s);
  now_s_ = std::max(now_s_, t_s);
}

SimCanBusStats SimCanBus::stats() const {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  return stats_;
}

double SimCanBus::TakeLoad() {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  const double window = now_s_ - load_window_start_s_;
  const double busy = stats_.busy_s - load_busy_start_s_;
  load_window_start_s_ = now_s_;
  load_busy_start_s_ = stats_.busy_s;
  return window > 0 ? std::min(1.0, busy / window) : 0.0;
}

void SimCanBus::SetLoss(double probability, uint64_t seed) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  loss_ = std::clamp(probability, 0.0, 1.0);
  loss_rng_.Seed(seed);
}

void SimCanBus::SetErrorRate(double probability, uint64_t seed) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  error_rate_ = std::clamp(probability, 0.0, 1.0);
  error_rng_.Seed(seed);
}

bool SimCanBus::ForceBusOff(const std::string& name, bool recover) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  const int i = Find(name);
  if (i < 0) return false;
  Participant& p = participants_[static_cast<size_t>(i)];
  p.bus_off = true;
  p.tec = 256;
  p.recover_at_s = recover ? now_s_ + options_.restart_s : -1;
  if (p.endpoint != nullptr) {
    CanFrame b;
    b.can_id = protocol::kCanErrFlag | CAN_ERR_BUSOFF;
    b.len = CAN_ERR_DLC;
    p.endpoint->Push(b, now_s_, options_.rx_queue_depth);
  }
  return true;
}

bool SimCanBus::RecoverNode(const std::string& name) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  const int i = Find(name);
  if (i < 0) return false;
  participants_[static_cast<size_t>(i)].recover_at_s = now_s_;
  return true;
}

void SimCanBus::AddBabbler(const CanFrame& frame, double start_s, double duration_s) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  Participant p;
  p.name = "babbler";
  p.babbler = true;
  p.babble_until_s = start_s + duration_s;
  p.tx.push_back({frame, start_s});
  participants_.push_back(std::move(p));
}

}  // namespace snake::vcan_sim
