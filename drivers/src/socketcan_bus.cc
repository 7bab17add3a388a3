#include "snake/drivers/socketcan_bus.h"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "snake/drivers/time_source.h"

namespace snake::drivers {
namespace {

static_assert(sizeof(protocol::CanFrame) == CAN_MTU, "CanFrame must be struct can_frame");
static_assert(sizeof(protocol::CanFdFrame) == CANFD_MTU, "CanFdFrame must be struct canfd_frame");

bool FillIfreq(const std::string& name, ifreq* ifr) {
  if (name.empty() || name.size() >= IFNAMSIZ) return false;
  std::memcpy(ifr->ifr_name, name.c_str(), name.size() + 1);
  return true;
}

}  // namespace

bool SocketCanBus::KernelSupportsCan(std::string* why) {
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) {
    if (why != nullptr) *why = std::string("socket(PF_CAN, SOCK_RAW, CAN_RAW): ") + std::strerror(errno);
    return false;
  }
  ::close(fd);
  return true;
}

bool SocketCanBus::InterfaceExists(const std::string& interface, std::string* why) {
  if (!KernelSupportsCan(why)) return false;
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  ifreq ifr{};
  const bool ok = FillIfreq(interface, &ifr) && ::ioctl(fd, SIOCGIFINDEX, &ifr) == 0;
  if (!ok && why != nullptr) *why = "no CAN interface '" + interface + "' (ip link add dev " + interface + " type vcan)";
  ::close(fd);
  return ok;
}

SocketCanBus::SocketCanBus(const Options& options) : options_(options), no_ack_(options.no_ack_threshold) {
  const auto fail = [&](const std::string& what) {
    const int err = errno;
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    throw std::runtime_error("socketcan: interface '" + options_.interface + "': " + what +
                             (err != 0 ? std::string(": ") + std::strerror(err) : std::string()));
  };
  errno = 0;
  fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd_ < 0) fail("cannot open a raw CAN socket");
  ifreq ifr{};
  if (!FillIfreq(options_.interface, &ifr)) {
    errno = ENAMETOOLONG;
    fail("bad interface name");
  }
  if (::ioctl(fd_, SIOCGIFINDEX, &ifr) < 0) fail("no such interface");
  ifindex_ = ifr.ifr_ifindex;
  if (options_.fd) {
    if (::ioctl(fd_, SIOCGIFMTU, &ifr) < 0) fail("cannot read the MTU");
    if (ifr.ifr_mtu != CANFD_MTU) {
      errno = 0;
      fail("CAN FD asked for, but the interface's MTU is " + std::to_string(ifr.ifr_mtu) +
           " (a CAN FD interface has 72: ip link set " + options_.interface + " mtu 72)");
    }
    const int on = 1;
    if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) < 0) fail("CAN_RAW_FD_FRAMES");
  }
  if (!options_.filters.empty()) {
    std::vector<can_filter> f;
    for (const Filter& x : options_.filters) f.push_back({x.id, x.mask});
    if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, f.data(), static_cast<socklen_t>(f.size() * sizeof(can_filter))) < 0) {
      fail("CAN_RAW_FILTER");
    }
  }
  const can_err_mask_t errors = CAN_ERR_MASK;
  if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errors, sizeof errors) < 0) fail("CAN_RAW_ERR_FILTER");
  const int own = options_.receive_own ? 1 : 0;
  ::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &own, sizeof own);
  const int on = 1;
  if (::setsockopt(fd_, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0) fail("SO_RXQ_OVFL");
  if (::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0) fail("SO_TIMESTAMPNS");
  // The kernel clamps SO_SNDBUF to its minimum: a queue of a few frames at most, so few can be
  // stale when the bus stops acknowledging.
  const int sndbuf = options_.send_buffer_bytes;
  ::setsockopt(fd_, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
  const int rcvbuf = options_.receive_buffer_bytes;
  ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifindex_;
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) fail("cannot bind");
}

SocketCanBus::~SocketCanBus() {
  if (fd_ >= 0) ::close(fd_);
}

bool SocketCanBus::Write(const void* data, size_t size) {
  const ssize_t n = ::write(fd_, data, size);
  const bool ok = n == static_cast<ssize_t>(size);
  // A full queue (ENOBUFS from the qdisc, EAGAIN from our short socket buffer) means nothing
  // is leaving: repeated, that is a bus where nobody acknowledges.
  no_ack_.OnWrite(ok, !ok && (errno == ENOBUFS || errno == EAGAIN));
  if (ok) {
    ++stats_.tx_frames;
  } else {
    ++stats_.tx_refused;
  }
  return ok;
}

bool SocketCanBus::TrySend(const protocol::CanFrame& frame) { return Write(&frame, sizeof frame); }

bool SocketCanBus::TrySendFd(const protocol::CanFdFrame& frame) {
  if (!options_.fd) {
    ++stats_.tx_refused;
    return false;
  }
  return Write(&frame, sizeof frame);
}

size_t SocketCanBus::Poll(std::span<CanRxFrame> out) {
  constexpr size_t kBatch = 16;
  std::array<protocol::CanFdFrame, kBatch> frames;
  std::array<iovec, kBatch> iov;
  std::array<mmsghdr, kBatch> msgs;
  alignas(cmsghdr) std::array<std::array<char, CMSG_SPACE(sizeof(timespec)) + CMSG_SPACE(sizeof(uint32_t))>, kBatch> control;
  size_t count = 0;
  while (count < out.size()) {
    const size_t want = std::min(kBatch, out.size() - count);
    for (size_t i = 0; i < want; ++i) {
      iov[i] = {&frames[i], options_.fd ? sizeof(protocol::CanFdFrame) : sizeof(protocol::CanFrame)};
      msgs[i] = {};
      msgs[i].msg_hdr.msg_iov = &iov[i];
      msgs[i].msg_hdr.msg_iovlen = 1;
      msgs[i].msg_hdr.msg_control = control[i].data();
      msgs[i].msg_hdr.msg_controllen = control[i].size();
    }
    const int got = ::recvmmsg(fd_, msgs.data(), static_cast<unsigned>(want), MSG_DONTWAIT, nullptr);
    if (got <= 0) break;
    for (size_t i = 0; i < static_cast<size_t>(got); ++i) {
      int64_t stamp = 0;
      msghdr& h = msgs[i].msg_hdr;
      for (cmsghdr* c = CMSG_FIRSTHDR(&h); c != nullptr; c = CMSG_NXTHDR(&h, c)) {
        if (c->cmsg_level != SOL_SOCKET) continue;
        if (c->cmsg_type == SCM_TIMESTAMPNS) {
          timespec ts{};
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          stamp = RealtimeStampToMonotonicNs(ts.tv_sec, ts.tv_nsec);
        } else if (c->cmsg_type == SO_RXQ_OVFL) {
          std::memcpy(&kernel_drops_, CMSG_DATA(c), sizeof kernel_drops_);  // cumulative
        }
      }
      const protocol::CanFdFrame& fr = frames[i];
      protocol::CanFrame f;
      if (msgs[i].msg_len == CANFD_MTU) {
        if (fr.len > 8) {
          ++fd_frames_skipped_;
          continue;
        }
        f.can_id = fr.can_id;
        f.len = fr.len;
        std::copy_n(fr.data.begin(), fr.len, f.data.begin());
      } else if (msgs[i].msg_len == CAN_MTU) {
        std::memcpy(static_cast<void*>(&f), &fr, sizeof f);
      } else {
        continue;  // not a CAN frame: cannot happen on a raw CAN socket
      }
      if (f.can_id & CAN_ERR_FLAG) {
        state_.OnFrame(f);  // consumed here: protocol code never sees error frames
        continue;
      }
      out[count].frame = f;
      out[count].timestamp_ns = stamp != 0 ? stamp : MonotonicClock::Instance().NowNs();
      ++count;
      ++stats_.rx_frames;
    }
    if (static_cast<size_t>(got) < want) break;
  }
  return count;
}

size_t SocketCanBus::FlushTx() {
  ++flushes_;
  if (!options_.flush_restarts_interface) {
    // The kernel queue cannot be emptied from user space without a restart; SO_SNDBUF at its
    // minimum bounds it to a few frames. Those are not counted.
    return 0;
  }
  ifreq ifr{};
  FillIfreq(options_.interface, &ifr);
  if (::ioctl(fd_, SIOCGIFFLAGS, &ifr) < 0) return 0;
  ifr.ifr_flags = static_cast<short>(ifr.ifr_flags & ~IFF_UP);
  if (::ioctl(fd_, SIOCSIFFLAGS, &ifr) < 0) return 0;  // no CAP_NET_ADMIN: nothing dropped
  ifr.ifr_flags = static_cast<short>(ifr.ifr_flags | IFF_UP);
  ::ioctl(fd_, SIOCSIFFLAGS, &ifr);
  return 0;
}

bool SocketCanBus::WaitReadable(int64_t deadline_ns) {
  WaitFdReadable(fd_, deadline_ns);
  return true;
}

CanBusStats SocketCanBus::stats() const {
  CanBusStats s = stats_;
  s.rx_dropped = kernel_drops_;
  s.error_frames = state_.counters().error_frames;
  s.state = state_.state();
  s.bus_offs = state_.counters().bus_offs;
  s.restarts = state_.counters().restarts;
  s.no_ack = no_ack_.no_ack();
  return s;
}

}  // namespace snake::drivers
