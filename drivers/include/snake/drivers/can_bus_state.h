#pragma once

#include <cstdint>

#include "snake/drivers/can_bus.h"
#include "snake/protocol/can_frame.h"

// The controller's error state from SocketCAN error frames (linux/can/error.h), and the
// "nobody acknowledges" detector for repeated ENOBUFS. Pure state machines: frames and write
// results in, state out; no I/O, so they are tested without AF_CAN.
//
// States follow ISO 11898-1 fault confinement: error active -> warning (an error counter at 96)
// -> error passive (at 128) -> bus-off (transmit counter past 255). A bus-off controller
// leaves it only through a restart (CAN_ERR_RESTARTED: automatic with `ip link set can0 type
// can restart-ms N`, or manual), which is counted: safety treats a restart as an event, not
// only as the state it returns to.
namespace snake::drivers {

struct CanErrorCounters {
  uint64_t error_frames = 0;
  uint64_t bus_offs = 0;
  uint64_t restarts = 0;
  uint64_t ack_errors = 0;          // CAN_ERR_ACK: a frame we sent was not acknowledged
  uint64_t protocol_errors = 0;     // CAN_ERR_PROT: bit, form, stuff, CRC errors
  uint64_t lost_arbitration = 0;
  uint64_t controller_overflows = 0;  // CAN_ERR_CRTL RX/TX buffer overflow
  uint64_t transceiver_errors = 0;
  uint64_t tx_timeouts = 0;
  uint8_t tx_error_counter = 0;     // last reported (CAN_ERR_CNT)
  uint8_t rx_error_counter = 0;
};

class CanBusStateMachine {
 public:
  /// Feeds one frame; non-error frames are ignored. Returns true when the state changed.
  bool OnFrame(const protocol::CanFrame& frame);
  CanBusState state() const { return state_; }
  const CanErrorCounters& counters() const { return counters_; }

 private:
  CanBusState state_ = CanBusState::kErrorActive;
  CanErrorCounters counters_;
};

/// Linux answers write() with ENOBUFS when the interface's transmit queue is full. On a CAN bus
/// that happens when no other node acknowledges (the controller retransmits forever): the bus
/// is not powered, not terminated, or we are alone on it. One ENOBUFS is congestion; this many
/// in a row with no successful write in between is reported as "no ACK".
class NoAckDetector {
 public:
  explicit NoAckDetector(int threshold = 8) : threshold_(threshold) {}
  /// Returns true when the no-ACK condition starts with this result.
  bool OnWrite(bool ok, bool enobufs);
  bool no_ack() const { return no_ack_; }
  uint64_t episodes() const { return episodes_; }
  uint64_t enobufs() const { return enobufs_; }

 private:
  int threshold_;
  int consecutive_ = 0;
  bool no_ack_ = false;
  uint64_t episodes_ = 0;
  uint64_t enobufs_ = 0;
};

const char* ToString(CanBusState s);

}  // namespace snake::drivers
