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
};

class CanBus {
 public:
  virtual ~CanBus() = default;
  /// Queues a frame for transmission. Non-blocking; false (and counted) when the queue is full.
  [[nodiscard]] virtual bool TrySend(const protocol::CanFrame& frame) = 0;
  /// Moves up to out.size() received frames into `out`; returns how many. Non-blocking.
  virtual size_t Poll(std::span<CanRxFrame> out) = 0;
  virtual CanBusStats stats() const = 0;
  virtual std::string name() const = 0;
};

}  // namespace snake::drivers
