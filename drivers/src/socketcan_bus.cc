#include "snake/drivers/socketcan_bus.h"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace snake::drivers {

bool SocketCanBus::KernelSupportsCan(std::string* why) {
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) {
    if (why != nullptr) *why = std::string("socket(PF_CAN, SOCK_RAW, CAN_RAW): ") + std::strerror(errno);
    return false;
  }
  ::close(fd);
  return true;
}

SocketCanBus::SocketCanBus(const Options& options) : options_(options) {
  const auto fail = [&](const std::string& what) {
    const int err = errno;
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    throw std::runtime_error("socketcan: interface '" + options_.interface + "': " + what + ": " + std::strerror(err));
  };
  fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd_ < 0) fail("cannot open a raw CAN socket");
  if (options_.interface.size() >= IFNAMSIZ) {
    errno = ENAMETOOLONG;
    fail("interface name too long");
  }
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, options_.interface.c_str(), options_.interface.size() + 1);
  if (::ioctl(fd_, SIOCGIFINDEX, &ifr) < 0) fail("no such interface");
  const can_err_mask_t errors = CAN_ERR_MASK;
  ::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errors, sizeof errors);
  const int own = options_.receive_own ? 1 : 0;
  ::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &own, sizeof own);
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) fail("cannot bind");
}

SocketCanBus::~SocketCanBus() {
  if (fd_ >= 0) ::close(fd_);
}

bool SocketCanBus::TrySend(const protocol::CanFrame& frame) {
  const ssize_t n = ::write(fd_, &frame, sizeof frame);
  if (n == static_cast<ssize_t>(sizeof frame)) {
    ++stats_.tx_frames;
    return true;
  }
  ++stats_.tx_refused;
  return false;
}

size_t SocketCanBus::Poll(std::span<CanRxFrame> out) {
  size_t count = 0;
  while (count < out.size()) {
    protocol::CanFrame f;
    const ssize_t n = ::read(fd_, &f, sizeof f);
    if (n != static_cast<ssize_t>(sizeof f)) break;
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    out[count].frame = f;
    out[count].timestamp_ns = static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
    if (f.error()) {
      ++stats_.error_frames;
      if (f.can_id & CAN_ERR_BUSOFF) stats_.state = CanBusState::kBusOff;
      if (f.can_id & CAN_ERR_RESTARTED) stats_.state = CanBusState::kErrorActive;
    }
    ++count;
  }
  stats_.rx_frames += count;
  return count;
}

}  // namespace snake::drivers
