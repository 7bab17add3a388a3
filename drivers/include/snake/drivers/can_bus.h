#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "snake/protocol/can_frame.h"

// The small interface every CAN transport implements (SocketCAN, vcan_sim's in-process and
// cross-process virtual buses). Non-blocking on both sides, so the control cycle can use it.
namespace snake::drivers {

struct CanRxFrame {
  protocol::CanFrame frame;
  int64_t timestamp_ns = 0;  // receive time (bus clock, CLOCK_MONOTONIC for SocketCAN)
};

/// Error state of the controller (ISO 11898-1 fault confinement).
enum class CanBusState : uint8_t { kErrorActive, kErrorWarning, kErrorPassive, kBusOff };

struct CanBusStats {
  uint64_t tx_frames = 0;
  uint64_t rx_frames = 0;
  uint64_t tx_refused = 0;   // TrySend found the transmit queue full
  uint64_t rx_dropped = 0;   // frames lost because the receive queue overflowed
  uint64_t error_frames = 0;
  CanBusState state = CanBusState::kErrorActive;
  uint64_t bus_offs = 0;     // entries into bus-off
  uint64_t restarts = 0;     // controller restarts after bus-off
  bool no_ack = false;       // transmissions are not acknowledged (bus unpowered or alone on it)
};

class CanBus {
 public:
  virtual ~CanBus() = default;
  /// Queues a frame for transmission. Non-blocking; false (and counted) when the queue is full.
  [[nodiscard]] virtual bool TrySend(const protocol::CanFrame& frame) = 0;
  /// Moves up to out.size() received frames into `out`; returns how many. Non-blocking.
  virtual size_t Poll(std::span<CanRxFrame> out) = 0;
  /// Stop / e-stop: drops every frame queued for transmission but not yet on the bus, so no
  /// stale frame is sent later (yarp-devices #246). Returns how many frames were dropped where
  /// the transport can count them (a queue it does not own may be dropped without a count).
  /// Non-blocking.
  virtual size_t FlushTx() = 0;
  /// Blocks until a frame may be readable or until deadline_ns (CLOCK_MONOTONIC). Returns
  /// false, at once, where the transport cannot wait (vcan_sim's in-process bus, whose time is
  /// advanced through a TimeSource): the caller then sleeps through its TimeSource instead.
  virtual bool WaitReadable(int64_t deadline_ns) {
    (void)deadline_ns;
    return false;
  }
  virtual CanBusStats stats() const = 0;
  virtual std::string name() const = 0;
};

}  // namespace snake::drivers
