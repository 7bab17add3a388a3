#pragma once

#include <stdlib.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>

namespace snake::daemon {

// A fake systemd: a Unix datagram socket in a fresh temp directory, named by $NOTIFY_SOCKET.
class FakeNotifySocket {
 public:
  FakeNotifySocket() {
    char tmpl[] = "/tmp/snaked_notify_XXXXXX";
    const char* dir = ::mkdtemp(tmpl);
    if (dir == nullptr) return;  // bound() stays false and the test fails
    dir_ = dir;
    path_ = dir_ + "/notify";
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path_.c_str(), sizeof(a.sun_path) - 1);
    bound_ = ::bind(fd_, reinterpret_cast<const sockaddr*>(&a), sizeof(a)) == 0;
    timeval tv{2, 0};  // a missing message fails the test instead of hanging it
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    ::setenv("NOTIFY_SOCKET", path_.c_str(), 1);
  }
  ~FakeNotifySocket() {
    ::unsetenv("NOTIFY_SOCKET");
    if (fd_ >= 0) ::close(fd_);
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  FakeNotifySocket(const FakeNotifySocket&) = delete;
  FakeNotifySocket& operator=(const FakeNotifySocket&) = delete;
  bool bound() const { return bound_; }
  /// The next datagram if one is already queued, else empty (does not wait).
  std::string TryReceive() {
    char buf[4096];
    const ssize_t n = ::recvfrom(fd_, buf, sizeof(buf), MSG_DONTWAIT, nullptr, nullptr);
    return n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
  }
  /// The next datagram (empty on timeout).
  std::string Receive() {
    char buf[4096];
    const ssize_t n = ::recvfrom(fd_, buf, sizeof(buf), 0, nullptr, nullptr);
    return n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
  }

 private:
  std::string dir_;
  std::string path_;
  int fd_ = -1;
  bool bound_ = false;
};

}  // namespace snake::daemon
