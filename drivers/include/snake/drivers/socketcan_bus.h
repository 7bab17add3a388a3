#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "snake/drivers/can_bus.h"
#include "snake/drivers/can_bus_state.h"

// A raw SocketCAN socket on a can*/vcan* interface, non-blocking:
//  * kernel filters (CAN_RAW_FILTER), so the control process never wakes for foreign traffic;
//  * error frames enabled and folded into the bus-state machine (active, warning, passive,
//    bus-off, restarts counted), which stats() reports for safety; error frames are consumed
//    here, never handed to protocol code;
//  * drop counting with SO_RXQ_OVFL (frames the kernel dropped because we read too slowly; the
//    kernel reports the count with the next frame it queues after the drops);
//  * receive timestamps (SO_TIMESTAMPNS, moved onto CLOCK_MONOTONIC);
//  * ENOBUFS/EAGAIN on write, repeated, reported as "no ACK / bus not powered";
//  * a short kernel transmit queue (SO_SNDBUF at the minimum) so that at most a few frames can
//    be stale, and FlushTx that restarts the interface where allowed;
//  * CAN FD opt-in (CAN_RAW_FD_FRAMES; the interface's MTU must be 72).
namespace snake::drivers {

class SocketCanBus final : public CanBus {
 public:
  struct Filter {
    uint32_t id = 0;
    uint32_t mask = 0;  // CAN_RAW_FILTER semantics: received when (id ^ frame) & mask == 0
  };
  struct Options {
    std::string interface = "vcan0";
    bool receive_own = false;        // CAN_RAW_RECV_OWN_MSGS
    std::vector<Filter> filters;     // empty: every frame
    bool fd = false;                 // CAN FD opt-in
    int send_buffer_bytes = 0;       // 0: the kernel's minimum (a few frames)
    int receive_buffer_bytes = 1 << 18;
    int no_ack_threshold = 8;        // consecutive full-queue writes before "no ACK"
    /// FlushTx takes the interface down and up, which drops the kernel queue and the
    /// controller's pending mailboxes. Needs CAP_NET_ADMIN; off by default.
    bool flush_restarts_interface = false;
  };

  /// @throws std::runtime_error naming the interface and the reason (no AF_CAN in this kernel,
  /// no such interface, FD asked of a classic interface, ...).
  explicit SocketCanBus(const Options& options);
  ~SocketCanBus() override;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;

  bool TrySend(const protocol::CanFrame& frame) override;
  /// CAN FD frame (needs Options::fd).
  bool TrySendFd(const protocol::CanFdFrame& frame);
  size_t Poll(std::span<CanRxFrame> out) override;
  size_t FlushTx() override;
  bool WaitReadable(int64_t deadline_ns) override;
  CanBusStats stats() const override;
  std::string name() const override { return "socketcan:" + options_.interface; }
  int fd() const { return fd_; }
  const CanErrorCounters& error_counters() const { return state_.counters(); }
  /// FD frames longer than 8 bytes received (the snake mapping defines none): counted, skipped.
  uint64_t fd_frames_skipped() const { return fd_frames_skipped_; }
  uint64_t flushes() const { return flushes_; }

  /// True when this kernel supports PF_CAN raw sockets (tests skip SocketCAN otherwise).
  static bool KernelSupportsCan(std::string* why);
  /// True when `interface` exists (and this kernel has AF_CAN).
  static bool InterfaceExists(const std::string& interface, std::string* why);

 private:
  bool Write(const void* data, size_t size);

  Options options_;
  int fd_ = -1;
  int ifindex_ = 0;
  CanBusStats stats_;
  CanBusStateMachine state_;
  NoAckDetector no_ack_;
  uint32_t kernel_drops_ = 0;
  uint64_t fd_frames_skipped_ = 0;
  uint64_t flushes_ = 0;
};

}  // namespace snake::drivers
