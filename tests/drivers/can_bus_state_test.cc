// The bus-state machine fed with error frames laid out as linux/can/error.h defines them.
#include "snake/drivers/can_bus_state.h"

#include <linux/can.h>
#include <linux/can/error.h>

#include <gtest/gtest.h>

namespace snake::drivers {
namespace {

protocol::CanFrame ErrorFrame(uint32_t error_class, uint8_t crtl = 0, uint8_t tx_counter = 0, uint8_t rx_counter = 0) {
  protocol::CanFrame f;
  f.can_id = CAN_ERR_FLAG | error_class;
  f.len = CAN_ERR_DLC;
  f.data[1] = crtl;
  f.data[6] = tx_counter;
  f.data[7] = rx_counter;
  return f;
}

TEST(CanBusStateMachineTest, WalksFaultConfinementAndCountsRestarts) {
  CanBusStateMachine m;
  EXPECT_EQ(m.state(), CanBusState::kErrorActive);
  EXPECT_TRUE(m.OnFrame(ErrorFrame(CAN_ERR_CRTL | CAN_ERR_CNT, CAN_ERR_CRTL_TX_WARNING, 96, 0)));
  EXPECT_EQ(m.state(), CanBusState::kErrorWarning);
  EXPECT_EQ(m.counters().tx_error_counter, 96);
  EXPECT_TRUE(m.OnFrame(ErrorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE)));
  EXPECT_EQ(m.state(), CanBusState::kErrorPassive);
  EXPECT_TRUE(m.OnFrame(ErrorFrame(CAN_ERR_BUSOFF)));
  EXPECT_EQ(m.state(), CanBusState::kBusOff);
  // A bus-off controller stays bus-off until it restarts, whatever else it reports.
  EXPECT_FALSE(m.OnFrame(ErrorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE)));
  EXPECT_FALSE(m.OnFrame(ErrorFrame(CAN_ERR_BUSOFF)));
  EXPECT_EQ(m.counters().bus_offs, 1u);
  EXPECT_TRUE(m.OnFrame(ErrorFrame(CAN_ERR_RESTARTED)));
  EXPECT_EQ(m.state(), CanBusState::kErrorActive);
  EXPECT_EQ(m.counters().restarts, 1u);
  EXPECT_EQ(m.counters().error_frames, 6u);
  // Warning, then back to active when the counters fall.
  m.OnFrame(ErrorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING));
  EXPECT_EQ(m.state(), CanBusState::kErrorWarning);
  EXPECT_TRUE(m.OnFrame(ErrorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE)));
  EXPECT_EQ(m.state(), CanBusState::kErrorActive);
}

TEST(CanBusStateMachineTest, CountsErrorClassesAndIgnoresDataFrames) {
  CanBusStateMachine m;
  EXPECT_FALSE(m.OnFrame(protocol::MakeCanFrame(0x181, {1, 2, 3})));
  EXPECT_EQ(m.counters().error_frames, 0u);
  m.OnFrame(ErrorFrame(CAN_ERR_ACK));
  m.OnFrame(ErrorFrame(CAN_ERR_PROT | CAN_ERR_BUSERROR));
  m.OnFrame(ErrorFrame(CAN_ERR_LOSTARB));
  m.OnFrame(ErrorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW));
  m.OnFrame(ErrorFrame(CAN_ERR_TRX));
  m.OnFrame(ErrorFrame(CAN_ERR_TX_TIMEOUT));
  EXPECT_EQ(m.counters().ack_errors, 1u);
  EXPECT_EQ(m.counters().protocol_errors, 1u);
  EXPECT_EQ(m.counters().lost_arbitration, 1u);
  EXPECT_EQ(m.counters().controller_overflows, 1u);
  EXPECT_EQ(m.counters().transceiver_errors, 1u);
  EXPECT_EQ(m.counters().tx_timeouts, 1u);
  EXPECT_EQ(m.state(), CanBusState::kErrorActive);  // none of these changes the state alone
}

TEST(NoAckDetectorTest, RepeatedFullQueueIsNoAckAndOneSuccessClearsIt) {
  NoAckDetector d(3);
  EXPECT_FALSE(d.OnWrite(false, true));
  EXPECT_FALSE(d.OnWrite(false, true));
  EXPECT_FALSE(d.OnWrite(true, false));  // congestion that cleared: not a fault
  EXPECT_FALSE(d.OnWrite(false, true));
  EXPECT_FALSE(d.OnWrite(false, false));  // another error does not count toward no-ACK
  EXPECT_FALSE(d.OnWrite(false, true));
  EXPECT_TRUE(d.OnWrite(false, true));
  EXPECT_TRUE(d.no_ack());
  EXPECT_FALSE(d.OnWrite(false, true));  // reported once per episode
  EXPECT_EQ(d.episodes(), 1u);
  EXPECT_EQ(d.enobufs(), 6u);
  d.OnWrite(true, false);
  EXPECT_FALSE(d.no_ack());
}

}  // namespace
}  // namespace snake::drivers
