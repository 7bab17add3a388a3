#pragma once

#include <string>

#include "snake/drivers/can_bus.h"

// A raw SocketCAN socket on a can*/vcan* interface (classic frames), non-blocking, with error
// frames enabled. This is the part the emulator needs; filters, SO_RXQ_OVFL drop counting,
// hardware timestamps, ENOBUFS handling and the bus-state machine come with the drivers issue.
namespace snake::drivers {

class SocketCanBus final : public CanBus {
 public:
  struct Options {
    std::string interface = "vcan0";
    bool receive_own = false;  // CAN_RAW_RECV_OWN_MSGS
  };

  /// @throws std::runtime_error naming the interface and the reason (no AF_CAN in this kernel,
  /// no such interface, ...).
  explicit SocketCanBus(const Options& options);
  ~SocketCanBus() override;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;

  bool TrySend(const protocol::CanFrame& frame) override;
  size_t Poll(std::span<CanRxFrame> out) override;
  CanBusStats stats() const override { return stats_; }
  std::string name() const override { return "socketcan:" + options_.interface; }
  int fd() const { return fd_; }

  /// True when this kernel supports PF_CAN raw sockets (tests skip SocketCAN otherwise).
  static bool KernelSupportsCan(std::string* why);

 private:
  Options options_;
  int fd_ = -1;
  CanBusStats stats_;
};

}  // namespace snake::drivers
