#include "snake/drivers/can_bus_state.h"

#include <linux/can.h>
#include <linux/can/error.h>

namespace snake::drivers {

const char* ToString(CanBusState s) {
  switch (s) {
    case CanBusState::kErrorActive: return "error_active";
    case CanBusState::kErrorWarning: return "error_warning";
    case CanBusState::kErrorPassive: return "error_passive";
    case CanBusState::kBusOff: return "bus_off";
  }
  return "?";
}

bool CanBusStateMachine::OnFrame(const protocol::CanFrame& f) {
  if ((f.can_id & CAN_ERR_FLAG) == 0) return false;
  const CanBusState before = state_;
  const uint32_t cls = f.can_id & CAN_ERR_MASK;
  ++counters_.error_frames;
  if (cls & CAN_ERR_TX_TIMEOUT) ++counters_.tx_timeouts;
  if (cls & CAN_ERR_LOSTARB) ++counters_.lost_arbitration;
  if (cls & CAN_ERR_PROT) ++counters_.protocol_errors;
  if (cls & CAN_ERR_TRX) ++counters_.transceiver_errors;
  if (cls & CAN_ERR_ACK) ++counters_.ack_errors;
  if (cls & CAN_ERR_CNT) {
    counters_.tx_error_counter = f.data[6];
    counters_.rx_error_counter = f.data[7];
  }
  if (cls & CAN_ERR_CRTL) {
    const uint8_t c = f.data[1];
    if (c & (CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW)) ++counters_.controller_overflows;
    // data[1] reports the level just reached; a bus-off controller stays bus-off until restart.
    if (state_ != CanBusState::kBusOff) {
      if (c & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)) {
        state_ = CanBusState::kErrorPassive;
      } else if (c & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING)) {
        state_ = CanBusState::kErrorWarning;
      } else if (c & CAN_ERR_CRTL_ACTIVE) {
        state_ = CanBusState::kErrorActive;
      }
    }
  }
  if (cls & CAN_ERR_BUSOFF) {
    if (state_ != CanBusState::kBusOff) ++counters_.bus_offs;
    state_ = CanBusState::kBusOff;
  }
  if (cls & CAN_ERR_RESTARTED) {
    ++counters_.restarts;
    state_ = CanBusState::kErrorActive;  // the controller restarts with cleared counters
  }
  return state_ != before;
}

bool NoAckDetector::OnWrite(bool ok, bool enobufs) {
  if (ok) {
    consecutive_ = 0;
    no_ack_ = false;
    return false;
  }
  if (!enobufs) return false;
  ++enobufs_;
  if (++consecutive_ >= threshold_ && !no_ack_) {
    no_ack_ = true;
    ++episodes_;
    return true;
  }
  return false;
}

}  // namespace snake::drivers
