#include "snake/daemon/cli_server.h"

#include <grp.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <deque>
#include <iostream>
#include <map>
#include <optional>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "snake/daemon/cli_protocol.h"

namespace snake::daemon {
namespace {

namespace asio = boost::asio;
using Protocol = asio::local::stream_protocol;
using snaked::v1::ErrorCode;

constexpr double kMaxWatchRateHz = 100.0;
// A watcher that does not read: samples beyond this many unsent lines are skipped.
constexpr std::size_t kMaxQueuedLines = 16;
constexpr std::size_t kMaxClientName = 64;

std::string ErrnoText(int error) { return std::string(std::strerror(error)); }

[[noreturn]] void ThrowErrno(const std::string& what, int error) {
  throw std::runtime_error(what + ": " + ErrnoText(error));
}

std::optional<gid_t> LookupGroup(const std::string& name) {
  std::vector<char> buffer(4096);
  for (;;) {
    group entry{};
    group* result = nullptr;
    const int rc = getgrnam_r(name.c_str(), &entry, buffer.data(), buffer.size(), &result);
    if (rc == ERANGE && buffer.size() < (1u << 20)) {
      buffer.resize(buffer.size() * 2);
      continue;
    }
    if (rc != 0 || result == nullptr) return std::nullopt;
    return entry.gr_gid;
  }
}

std::string GroupName(gid_t gid) {
  std::vector<char> buffer(4096);
  group entry{};
  group* result = nullptr;
  if (getgrgid_r(gid, &entry, buffer.data(), buffer.size(), &result) == 0 && result != nullptr) return entry.gr_name;
  return "gid " + std::to_string(gid);
}

struct PasswdEntry {
  std::string name;
  gid_t gid = 0;
};

std::optional<PasswdEntry> LookupUser(uid_t uid) {
  std::vector<char> buffer(4096);
  passwd entry{};
  passwd* result = nullptr;
  if (getpwuid_r(uid, &entry, buffer.data(), buffer.size(), &result) != 0 || result == nullptr) return std::nullopt;
  return PasswdEntry{entry.pw_name, entry.pw_gid};
}

bool UserInGroup(const PasswdEntry& user, gid_t wanted) {
  int count = 32;
  std::vector<gid_t> groups(static_cast<std::size_t>(count));
  for (int attempt = 0; attempt < 4; ++attempt) {
    int n = count;
    if (getgrouplist(user.name.c_str(), user.gid, groups.data(), &n) >= 0) {
      groups.resize(static_cast<std::size_t>(n));
      return std::find(groups.begin(), groups.end(), wanted) != groups.end();
    }
    count = std::max(n, count * 2);
    groups.resize(static_cast<std::size_t>(count));
  }
  return false;
}

std::string SanitizeName(const std::string& name) {
  std::string out;
  for (char c : name) {
    if (out.size() >= kMaxClientName) break;
    out += (c >= 0x20 && c < 0x7f) ? c : '?';
  }
  return out;
}

}  // namespace

mode_t ParseSocketMode(std::string_view octal) {
  if (octal.empty() || octal.size() > 5)
    throw std::invalid_argument("socket mode '" + std::string(octal) + "': not an octal mode such as 0660");
  unsigned value = 0;
  for (char c : octal) {
    if (c < '0' || c > '7')
      throw std::invalid_argument("socket mode '" + std::string(octal) + "': not an octal mode such as 0660");
    value = value * 8 + static_cast<unsigned>(c - '0');
  }
  if (value > 07777) throw std::invalid_argument("socket mode '" + std::string(octal) + "': above 07777");
  return static_cast<mode_t>(value);
}

CliServerOptions CliServerOptions::FromConfig(const snaked::v1::Cli& cli) {
  CliServerOptions options;
  if (cli.has_socket_path()) options.socket_path = cli.socket_path();
  if (cli.has_mode()) options.mode = ParseSocketMode(cli.mode());
  if (cli.has_group()) options.group = cli.group();
  return options;
}

std::string CheckPeer(uid_t peer_uid, gid_t peer_gid, uid_t daemon_uid, gid_t socket_gid) {
  if (peer_uid == 0 || peer_uid == daemon_uid || peer_gid == socket_gid) return {};
  const auto user = LookupUser(peer_uid);
  if (user && UserInGroup(*user, socket_gid)) return {};
  std::string reason = "uid " + std::to_string(peer_uid);
  if (user) reason += " (" + user->name + ")";
  reason += " gid " + std::to_string(peer_gid) + " may not use snaked's socket: only root, uid " +
            std::to_string(daemon_uid) + " (the daemon's user) and members of group '" + GroupName(socket_gid) +
            "' (gid " + std::to_string(socket_gid) + ") may";
  return reason;
}

// ---------------------------------------------------------------------------------------------

class CliServer::Impl {
 public:
  class Session;

  Impl(CliServerOptions options, CliHandler& handler)
      : options_(std::move(options)), handler_(handler), accept_retry_(io_) {}

  void Start();
  void Stop();
  void SetPermissions(mode_t mode, const std::string& group);
  gid_t ResolveGroup(const std::string& group) const;
  void Log(std::string_view text) const {
    if (options_.log)
      options_.log(text);
    else
      std::cerr << "snaked cli: " << text << "\n";
  }

  void DoAccept();
  void OnAccepted(Protocol::socket socket);
  void OnLine(Session& session, const std::string& line);
  void Erase(uint64_t id) {
    sessions_.erase(id);
    connection_count_.store(sessions_.size());
  }

  CliServerOptions options_;
  CliHandler& handler_;
  LeaseManager leases_;
  asio::io_context io_{1};
  std::optional<Protocol::acceptor> acceptor_;
  asio::steady_timer accept_retry_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<std::size_t> connection_count_{0};
  std::map<uint64_t, std::shared_ptr<Session>> sessions_;  // I/O thread only
  uint64_t next_connection_ = 1;
  uid_t daemon_uid_ = 0;
  std::atomic<gid_t> socket_gid_{0};  // read by the I/O thread, changed by SetPermissions
  dev_t socket_dev_ = 0;
  ino_t socket_ino_ = 0;
};

class CliServer::Impl::Session : public std::enable_shared_from_this<Session> {
 public:
  Session(Impl& server, Protocol::socket socket, ClientInfo info)
      : server_(server),
        socket_(std::move(socket)),
        buffer_(server.options_.max_line_bytes + 1),
        idle_timer_(server.io_),
        watch_timer_(server.io_),
        info_(std::move(info)) {}

  ClientInfo& info() { return info_; }
  bool closed() const { return closed_; }
  std::size_t queued() const { return out_.size(); }

  void StartReading() {
    served_ = true;
    ArmIdle();
    DoRead();
  }

  void Send(const google::protobuf::Message& message) {
    if (closed_) return;
    out_.push_back(ToJsonLine(message));
    if (out_.size() == 1) DoWrite();
  }

  void SendAndClose(const google::protobuf::Message& message) {
    if (closed_) return;
    close_after_write_ = true;
    Send(message);
  }

  void ArmIdle() {
    if (server_.options_.idle_timeout.count() <= 0 || closed_) return;
    idle_timer_.expires_after(server_.options_.idle_timeout);
    idle_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
      // A wait that completed just before ArmIdle moved the expiry: not idle.
      if (self->idle_timer_.expiry() > asio::steady_timer::clock_type::now()) return;
      if (self->watch_) {
        self->ArmIdle();
        return;
      }
      self->server_.Log("closing " + self->info_.name + ": idle");
      self->SendAndClose(ErrorReply(
          0, snaked::v1::ERROR_IDLE_TIMEOUT,
          "no request for " + std::to_string(self->server_.options_.idle_timeout.count()) + " ms; connection closed"));
    });
  }

  // Watch: one sample now, then one per period on an absolute schedule.
  void BeginWatch(uint32_t id, const snaked::v1::Watch& watch) {
    watch_ = watch;
    watch_id_ = id;
    watch_seq_ = 0;
    ++watch_generation_;
    watch_timer_.expires_after(std::chrono::milliseconds(0));
    ScheduleWatch();
  }

  void Close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ignored;
    idle_timer_.cancel();
    watch_timer_.cancel();
    socket_.shutdown(Protocol::socket::shutdown_both, ignored);
    socket_.close(ignored);
    watch_.reset();
    if (server_.leases_.Disconnected(info_.connection_id))
      server_.Log("command lease of " + info_.name + " released: disconnected");
    if (served_) {
      try {
        server_.handler_.Disconnected(info_);
      } catch (const std::exception& e) {
        server_.Log(std::string("handler's Disconnected threw: ") + e.what());
      } catch (...) {
        server_.Log("handler's Disconnected threw");
      }
    }
    server_.Erase(info_.connection_id);  // `this` lives on in the pending handlers' pointers
  }

 private:
  void DoRead() {
    asio::async_read_until(
        socket_, buffer_, '\n',
        [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) { self->OnRead(ec, n); });
  }

  void OnRead(const boost::system::error_code& ec, std::size_t n) {
    if (closed_) return;
    if (ec == asio::error::not_found) {
      server_.Log("closing " + info_.name + ": request line longer than " +
                  std::to_string(server_.options_.max_line_bytes) + " bytes");
      SendAndClose(ErrorReply(
          0, snaked::v1::ERROR_LINE_TOO_LONG,
          "request line longer than " + std::to_string(server_.options_.max_line_bytes) + " bytes; connection closed"));
      return;
    }
    if (ec) {
      if (ec != asio::error::eof && ec != asio::error::operation_aborted && ec != asio::error::connection_reset)
        server_.Log("reading from " + info_.name + ": " + ec.message());
      Close();
      return;
    }
    const auto begin = asio::buffers_begin(buffer_.data());
    std::string line(begin, begin + static_cast<std::ptrdiff_t>(n));
    buffer_.consume(n);
    ArmIdle();
    server_.OnLine(*this, line);
    if (!closed_) DoRead();
  }

  void DoWrite() {
    asio::async_write(socket_, asio::buffer(out_.front()),
                      [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
                        if (self->closed_) return;
                        self->out_.pop_front();
                        if (ec) {
                          if (ec != asio::error::broken_pipe && ec != asio::error::connection_reset)
                            self->server_.Log("writing to " + self->info_.name + ": " + ec.message());
                          self->Close();
                          return;
                        }
                        if (!self->out_.empty())
                          self->DoWrite();
                        else if (self->close_after_write_)
                          self->Close();
                      });
  }

  void ScheduleWatch() {
    watch_timer_.async_wait(
        [self = shared_from_this(), generation = watch_generation_](const boost::system::error_code& ec) {
          if (ec || self->closed_ || !self->watch_ || generation != self->watch_generation_) return;
          self->WatchTick();
        });
  }

  void WatchTick() {
    const snaked::v1::Watch watch = *watch_;
    if (out_.size() < kMaxQueuedLines) {
      Reply reply;
      reply.set_id(watch_id_);
      snaked::v1::Error error;
      bool more = false;
      try {
        more = server_.handler_.WatchSample(watch, info_, reply.mutable_sample(), &error);
      } catch (const std::exception& e) {
        error.set_code(snaked::v1::ERROR_INTERNAL);
        error.set_message(std::string("internal error in watch: ") + e.what());
        server_.Log(error.message());
      } catch (...) {
        error.set_code(snaked::v1::ERROR_INTERNAL);
        error.set_message("internal error in watch");
        server_.Log(error.message());
      }
      if (!more) {
        if (error.code() == snaked::v1::ERROR_UNSPECIFIED) error.set_code(snaked::v1::ERROR_UNAVAILABLE);
        if (error.message().empty()) error.set_message("watch ended");
        watch_.reset();
        Send(ErrorReply(watch_id_, error.code(), error.message()));
        return;
      }
      ++watch_seq_;
      reply.set_ok(true);
      reply.mutable_sample()->set_seq(watch_seq_);
      const bool last = watch.count() != 0 && watch_seq_ >= watch.count();
      reply.mutable_sample()->set_last(last);
      Send(reply);
      if (last) {
        watch_.reset();
        return;
      }
    }
    const auto period = std::chrono::duration<double>(1.0 / watch.rate_hz());
    watch_timer_.expires_at(watch_timer_.expiry() + std::chrono::duration_cast<asio::steady_timer::duration>(period));
    ScheduleWatch();
  }

  Impl& server_;
  Protocol::socket socket_;
  asio::streambuf buffer_;
  asio::steady_timer idle_timer_;
  asio::steady_timer watch_timer_;
  ClientInfo info_;
  std::deque<std::string> out_;
  bool close_after_write_ = false;
  bool closed_ = false;
  bool served_ = false;  // passed the peer and limit checks: the handler knows of it
  std::optional<snaked::v1::Watch> watch_;
  uint32_t watch_id_ = 0;
  uint64_t watch_seq_ = 0;
  uint64_t watch_generation_ = 0;
};

void CliServer::Impl::Start() {
  if (thread_.joinable()) throw std::runtime_error("CLI server already started");
  const std::string& path = options_.socket_path;
  if (path.empty() || path.size() >= sizeof(sockaddr_un::sun_path))
    throw std::runtime_error("CLI socket path '" + path + "': empty or longer than " +
                             std::to_string(sizeof(sockaddr_un::sun_path) - 1) + " bytes");
  daemon_uid_ = geteuid();
  socket_gid_.store(ResolveGroup(options_.group));

  struct stat st {};
  if (lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode))
      throw std::runtime_error("CLI socket path '" + path + "' exists and is not a socket; not replacing it");
    // Is someone answering? A live server refuses our start; a dead one's file is replaced.
    Protocol::socket probe(io_);
    boost::system::error_code ec;
    probe.connect(Protocol::endpoint(path), ec);
    if (!ec) throw std::runtime_error("another server answers on '" + path + "' (is snaked already running?)");
    if (ec != asio::error::connection_refused)
      throw std::runtime_error("CLI socket '" + path + "' exists and cannot be probed: " + ec.message());
    if (unlink(path.c_str()) != 0) ThrowErrno("removing the stale CLI socket '" + path + "'", errno);
    Log("removed the stale socket " + path);
  } else if (errno != ENOENT) {
    ThrowErrno("CLI socket path '" + path + "'", errno);
  }

  acceptor_.emplace(io_);
  boost::system::error_code ec;
  acceptor_->open(Protocol(), ec);
  if (!ec) acceptor_->bind(Protocol::endpoint(path), ec);
  if (ec) {
    acceptor_.reset();
    throw std::runtime_error("binding the CLI socket '" + path + "': " + ec.message());
  }
  // Mode and group before listen(): until then every connect() is refused.
  auto fail = [&](const std::string& what, int error) {
    acceptor_.reset();
    unlink(path.c_str());
    ThrowErrno(what, error);
  };
  if (chmod(path.c_str(), options_.mode) != 0) fail("chmod of the CLI socket '" + path + "'", errno);
  if (!options_.group.empty() && chown(path.c_str(), static_cast<uid_t>(-1), socket_gid_.load()) != 0)
    fail("chown of the CLI socket '" + path + "' to group '" + options_.group + "'", errno);
  if (stat(path.c_str(), &st) != 0) fail("stat of the CLI socket '" + path + "'", errno);
  socket_dev_ = st.st_dev;
  socket_ino_ = st.st_ino;
  acceptor_->listen(asio::socket_base::max_listen_connections, ec);
  if (ec) fail("listen on the CLI socket '" + path + "'", ec.value());

  DoAccept();
  running_.store(true);
  thread_ = std::thread([this] {
    for (;;) {
      try {
        io_.run();
        break;
      } catch (const std::exception& e) {
        Log(std::string("I/O thread: ") + e.what());
      } catch (...) {
        Log("I/O thread: unknown exception");
      }
    }
  });
}

gid_t CliServer::Impl::ResolveGroup(const std::string& group) const {
  if (group.empty()) return getegid();
  const auto gid = LookupGroup(group);
  if (!gid)
    throw std::runtime_error("CLI socket group '" + group +
                             "' does not exist (create it, e.g. with systemd-sysusers, or set cli.group to \"\" "
                             "to keep the daemon's group)");
  return *gid;
}

void CliServer::Impl::SetPermissions(mode_t mode, const std::string& group) {
  if (!running_.load()) throw std::runtime_error("CLI server not running");
  const std::string& path = options_.socket_path;
  const gid_t gid = ResolveGroup(group);
  if (chmod(path.c_str(), mode) != 0) ThrowErrno("chmod of the CLI socket '" + path + "'", errno);
  if (chown(path.c_str(), static_cast<uid_t>(-1), gid) != 0)
    ThrowErrno("chown of the CLI socket '" + path + "' to group '" + group + "'", errno);
  socket_gid_.store(gid);
  char octal[16];
  std::snprintf(octal, sizeof octal, "%04o", static_cast<unsigned>(mode));
  Log(std::string("socket mode now ") + octal + ", group " + (group.empty() ? "the daemon's" : "'" + group + "'"));
}

void CliServer::Impl::Stop() {
  if (!thread_.joinable()) return;
  asio::post(io_, [this] {
    boost::system::error_code ignored;
    if (acceptor_) acceptor_->close(ignored);
    accept_retry_.cancel();
    std::vector<std::shared_ptr<Session>> all;
    for (auto& [id, session] : sessions_) all.push_back(session);
    for (auto& session : all) session->Close();
  });
  thread_.join();
  running_.store(false);
  acceptor_.reset();
  struct stat st {};
  if (stat(options_.socket_path.c_str(), &st) == 0 && st.st_dev == socket_dev_ && st.st_ino == socket_ino_)
    unlink(options_.socket_path.c_str());
}

void CliServer::Impl::DoAccept() {
  acceptor_->async_accept([this](const boost::system::error_code& ec, Protocol::socket socket) {
    if (ec == asio::error::operation_aborted || !acceptor_ || !acceptor_->is_open()) return;
    if (ec) {
      // EMFILE and the like: try again shortly rather than spin.
      Log("accept: " + ec.message());
      accept_retry_.expires_after(std::chrono::milliseconds(100));
      accept_retry_.async_wait([this](const boost::system::error_code& wait_ec) {
        if (!wait_ec && acceptor_ && acceptor_->is_open()) DoAccept();
      });
      return;
    }
    OnAccepted(std::move(socket));
    DoAccept();
  });
}

void CliServer::Impl::OnAccepted(Protocol::socket socket) {
  ClientInfo info;
  info.connection_id = next_connection_++;
  ucred cred{};
  socklen_t length = sizeof cred;
  const bool have_cred =
      getsockopt(socket.native_handle(), SOL_SOCKET, SO_PEERCRED, &cred, &length) == 0 && length == sizeof cred;
  if (have_cred) {
    info.uid = cred.uid;
    info.gid = cred.gid;
    info.pid = cred.pid;
  }
  info.name = "uid " + std::to_string(info.uid) + " pid " + std::to_string(info.pid);
  auto session = std::make_shared<Session>(*this, std::move(socket), info);
  sessions_.emplace(info.connection_id, session);
  connection_count_.store(sessions_.size());
  if (!have_cred) {
    Log("refused a connection: no peer credentials");
    session->SendAndClose(ErrorReply(0, snaked::v1::ERROR_PERMISSION_DENIED, "peer credentials unavailable"));
    return;
  }
  const std::string refusal = CheckPeer(info.uid, info.gid, daemon_uid_, socket_gid_.load());
  if (!refusal.empty()) {
    Log("refused pid " + std::to_string(info.pid) + ": " + refusal);
    session->SendAndClose(ErrorReply(0, snaked::v1::ERROR_PERMISSION_DENIED, refusal));
    return;
  }
  if (sessions_.size() > options_.max_clients) {
    Log("refused pid " + std::to_string(info.pid) + ": too many clients");
    session->SendAndClose(ErrorReply(0, snaked::v1::ERROR_TOO_MANY_CLIENTS,
                                     "too many clients (at most " + std::to_string(options_.max_clients) + ")"));
    return;
  }
  session->StartReading();
}

void CliServer::Impl::OnLine(Session& session, const std::string& line) {
  Request request;
  std::string error;
  if (!ParseJsonLine(line, &request, &error)) {
    session.Send(ErrorReply(RecoverRequestId(line), snaked::v1::ERROR_BAD_REQUEST, "malformed request: " + error));
    return;
  }
  const uint32_t id = request.id();
  ClientInfo& info = session.info();
  if (!request.client().empty()) info.name = SanitizeName(request.client());
  const CommandClass command_class = Classify(request);
  if (command_class == CommandClass::kNone) {
    session.Send(ErrorReply(id, snaked::v1::ERROR_BAD_REQUEST,
                            "request has no command (one of status, modules, chain, gait, set, stop, estop, "
                            "clearFaults, run, abort, statement, watch, logExport, lease)"));
    return;
  }

  if (command_class == CommandClass::kLease) {
    Reply reply;
    reply.set_id(id);
    switch (request.lease().action()) {
      case snaked::v1::Lease::ACQUIRE: {
        const auto decision = leases_.Acquire(info);
        if (!decision.allowed) {
          session.Send(ErrorReply(id, snaked::v1::ERROR_LEASE_HELD, decision.reason));
          return;
        }
        if (decision.acquired) Log("command lease taken by " + info.name);
        break;
      }
      case snaked::v1::Lease::RELEASE:
        if (!leases_.Release(info.connection_id)) {
          const auto holder = leases_.holder();
          session.Send(ErrorReply(id, snaked::v1::ERROR_UNAVAILABLE,
                                  holder
                                      ? "you do not hold the command lease (" + LeaseManager::RefusalText(*holder) + ")"
                                      : "the command lease is not held"));
          return;
        }
        Log("command lease released by " + info.name);
        break;
      default:
        break;
    }
    reply.set_ok(true);
    *reply.mutable_lease()->mutable_lease() = leases_.Info(info.connection_id);
    session.Send(reply);
    return;
  }

  if (request.has_watch()) {
    const double rate = request.watch().rate_hz();
    if (!(rate > 0.0 && rate <= kMaxWatchRateHz)) {
      session.Send(ErrorReply(id, snaked::v1::ERROR_INVALID_ARGUMENT,
                              "watch rate " + std::to_string(rate) + " Hz is outside (0, 100] Hz"));
      return;
    }
    session.BeginWatch(id, request.watch());
    return;
  }

  const auto decision = leases_.Authorize(command_class, info);
  if (!decision.allowed) {
    session.Send(ErrorReply(id, snaked::v1::ERROR_LEASE_HELD, decision.reason));
    return;
  }
  if (decision.acquired) Log("command lease taken by " + info.name + " (" + std::string(CommandName(request)) + ")");

  Reply reply;
  try {
    reply = handler_.Handle(request, info);
  } catch (const std::exception& e) {
    reply = ErrorReply(id, snaked::v1::ERROR_INTERNAL,
                       "internal error in " + std::string(CommandName(request)) + ": " + e.what());
    Log(reply.error().message());
  } catch (...) {
    reply = ErrorReply(id, snaked::v1::ERROR_INTERNAL, "internal error in " + std::string(CommandName(request)));
    Log(reply.error().message());
  }
  reply.set_id(id);
  if (reply.has_status()) *reply.mutable_status()->mutable_lease() = leases_.Info(info.connection_id);
  session.Send(reply);
}

// ---------------------------------------------------------------------------------------------

CliServer::CliServer(CliServerOptions options, CliHandler& handler)
    : impl_(std::make_unique<Impl>(std::move(options), handler)) {}

CliServer::~CliServer() { Stop(); }

void CliServer::Start() { impl_->Start(); }
void CliServer::Stop() { impl_->Stop(); }
void CliServer::SetPermissions(mode_t mode, const std::string& group) { impl_->SetPermissions(mode, group); }
bool CliServer::running() const { return impl_->running_.load(); }
const std::string& CliServer::socket_path() const { return impl_->options_.socket_path; }
LeaseManager& CliServer::leases() { return impl_->leases_; }
std::size_t CliServer::connection_count() const { return impl_->connection_count_.load(); }

}  // namespace snake::daemon
