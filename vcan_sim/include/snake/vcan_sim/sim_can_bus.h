#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "snake/common/random.h"
#include "snake/drivers/can_bus.h"
#include "snake/protocol/can_frame.h"

// An in-process virtual CAN bus with a bit-timing model: classic CAN at a configured bitrate,
// each frame taking its exact length in bits (stuff bits counted from its bit stream, CRC and
// intermission included), arbitration by identifier priority whenever the bus falls idle, a
// transmit queue per node, and bus-load statistics. Identical frames sent at once merge (as on a
// real bus, where LSS answers from several slaves overlap); different frames with the same
// identifier collide and cost an error frame, the senders' error counters rise, and a node
// whose transmit error counter passes 255 goes bus-off.
//
// Two kinds of participants:
//  * nodes (emulated modules) live on the simulation thread and get every frame synchronously,
//    at the simulated time it ends on the bus, so they can answer within the same AdvanceTo();
//  * endpoints (the daemon, the Unix-socket hub's clients) are drivers::CanBus objects, safe to
//    use from any thread.
// Time is the simulation's: AdvanceTo(t) runs the bus up to t.
namespace snake::vcan_sim {

struct SimCanBusOptions {
  double bitrate_bps = 1e6;
  bool exact_bit_stuffing = true;  // false: every frame takes its worst case
  size_t tx_queue_depth = 256;
  size_t rx_queue_depth = 4096;    // endpoints only
  bool receive_own = false;        // endpoints see their own frames (CAN_RAW_RECV_OWN_MSGS)
  double restart_s = 0.1;          // automatic bus-off recovery (the kernel's restart-ms)
};

struct SimCanBusStats {
  uint64_t frames = 0;
  uint64_t bits = 0;
  double busy_s = 0;
  uint64_t collisions = 0;
  uint64_t error_frames = 0;
  uint64_t dropped_by_loss = 0;
  uint64_t dropped_rx_overflow = 0;
};

class SimCanBus {
 public:
  /// A node's receive callback: the frame and the simulated time it ended on the bus.
  using Listener = std::function<void(const protocol::CanFrame&, double time_s)>;

  explicit SimCanBus(const SimCanBusOptions& options = {});
  ~SimCanBus();
  SimCanBus(const SimCanBus&) = delete;
  SimCanBus& operator=(const SimCanBus&) = delete;

  /// Adds a simulation-thread node; returns its handle for NodeSend().
  int AddNode(const std::string& name, Listener listener);
  /// Queues a frame of node `node` for transmission from time `at_s` (simulation thread, also
  /// from inside a listener). False if the node's queue is full or it is bus-off.
  bool NodeSend(int node, const protocol::CanFrame& frame, double at_s);
  /// A thread-safe endpoint for a client of the bus.
  std::shared_ptr<drivers::CanBus> Connect(const std::string& name);

  /// Runs arbitration, transmission and delivery up to `t_s` (simulation thread).
  void AdvanceTo(double t_s);
  double now_s() const;

  SimCanBusStats stats() const;
  /// Fraction of time the bus was busy since the last call (bus load over that window).
  double TakeLoad();
  const SimCanBusOptions& options() const { return options_; }

  // ---- fault injection ----
  /// Each delivery to each receiver is lost with this probability (receiver overruns).
  void SetLoss(double probability, uint64_t seed);
  /// Each transmission is destroyed by an error frame with this probability (noise).
  void SetErrorRate(double probability, uint64_t seed);
  /// Drives a node or endpoint (by name) into bus-off; it recovers after restart_s when
  /// `recover` is set, else stays off until RecoverNode().
  bool ForceBusOff(const std::string& name, bool recover);
  bool RecoverNode(const std::string& name);
  /// A babbling node: floods the bus with `frame` back to back from `start_s` for `duration_s`.
  void AddBabbler(const protocol::CanFrame& frame, double start_s, double duration_s);

 private:
  struct Pending {
    protocol::CanFrame frame;
    double at_s = 0;
  };
  class Endpoint;
  struct Participant {
    std::string name;
    Listener listener;     // nodes
    Endpoint* endpoint = nullptr;  // endpoints (weak: the endpoint unregisters itself)
    std::deque<Pending> tx;
    int tec = 0;           // transmit error counter
    bool bus_off = false;
    double recover_at_s = -1;
    // Babbler
    bool babbler = false;
    double babble_until_s = 0;
  };

  bool Enqueue(int index, const protocol::CanFrame& frame, double at_s);
  void Deliver(int sender, const protocol::CanFrame& frame, double t_end);
  void DeliverErrorFrame(double t, uint32_t error_class);
  int Find(const std::string& name) const;
  void Detach(Endpoint* e);
  double FrameSeconds(const protocol::CanFrame& f) const;

  SimCanBusOptions options_;
  mutable std::recursive_mutex mu_;
  std::vector<Participant> participants_;
  double now_s_ = 0;
  double bus_free_at_s_ = 0;
  SimCanBusStats stats_;
  double load_window_start_s_ = 0;
  double load_busy_start_s_ = 0;
  double loss_ = 0;
  double error_rate_ = 0;
  Rng loss_rng_{1};
  Rng error_rng_{2};
};

}  // namespace snake::vcan_sim
