// The CLI server on a real Unix socket in a temporary directory, with a fake handler: round
// trips, the lease between two clients, safety commands from a non-holder, bad lines (too
// long, malformed, no command) after which the server goes on, the socket file (stale file
// replaced, a live server refused, its mode on disk, a missing group), peer credentials from a
// child that drops to uid 65534, watch streams, limits.
#include "snake/daemon/cli_server.h"

#include <fcntl.h>
#include <grp.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "snake/daemon/cli_protocol.h"

namespace snake::daemon {
namespace {

using namespace std::chrono_literals;

class FakeHandler : public CliHandler {
 public:
  Reply Handle(const Request& request, const ClientInfo& client) override {
    {
      std::lock_guard lock(mutex_);
      calls_.push_back(std::string(CommandName(request)) + " from " + client.name);
    }
    if (request.has_modules()) throw std::runtime_error("modules exploded");
    Reply reply;
    reply.set_ok(true);
    if (request.has_status())
      reply.mutable_status()->set_state(snaked::v1::STATE_IDLE);
    else
      reply.mutable_text()->set_text(std::string(CommandName(request)) + " done");
    return reply;
  }
  bool WatchSample(const snaked::v1::Watch& watch, const ClientInfo&, snaked::v1::WatchSample* sample,
                   snaked::v1::Error* error) override {
    for (const auto& f : watch.fields()) {
      if (f != "gait.amplitude") {
        error->set_code(snaked::v1::ERROR_INVALID_ARGUMENT);
        error->set_message("unknown telemetry field '" + f + "'");
        return false;
      }
    }
    sample->set_time_s(0.5);
    (*sample->mutable_values())["gait.amplitude"] = 0.6;
    return true;
  }
  void Disconnected(const ClientInfo&) override {
    std::lock_guard lock(mutex_);
    ++disconnects_;
  }
  std::vector<std::string> calls() {
    std::lock_guard lock(mutex_);
    return calls_;
  }
  int disconnects() {
    std::lock_guard lock(mutex_);
    return disconnects_;
  }

 private:
  std::mutex mutex_;
  std::vector<std::string> calls_;
  int disconnects_ = 0;
};

// A raw client: writes bytes, reads lines, with a 5 s cap on every wait.
class RawClient {
 public:
  explicit RawClient(const std::string& path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error("connect: " + std::string(std::strerror(errno)));
  }
  ~RawClient() { Close(); }
  RawClient(const RawClient&) = delete;
  RawClient& operator=(const RawClient&) = delete;
  void Close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  void Write(const std::string& bytes) {
    std::size_t sent = 0;
    while (sent < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) return;  // the server may close a connection mid-way (a too-long line)
      sent += static_cast<std::size_t>(n);
    }
  }
  void Send(const Request& r) { Write(ToJsonLine(r)); }
  // The next line, "" at end of stream or after 5 s.
  std::string ReadLine() {
    const auto deadline = std::chrono::steady_clock::now() + 5s;
    for (;;) {
      const auto nl = buffer_.find('\n');
      if (nl != std::string::npos) {
        std::string line = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        return line;
      }
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return "";
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) return "";
      char chunk[4096];
      const ssize_t n = ::recv(fd_, chunk, sizeof chunk, 0);
      if (n <= 0) return "";
      buffer_.append(chunk, static_cast<std::size_t>(n));
    }
  }
  Reply Receive() {
    Reply reply;
    std::string error;
    const std::string line = ReadLine();
    EXPECT_TRUE(ParseJsonLine(line, &reply, &error)) << error << ": '" << line << "'";
    return reply;
  }
  Reply Ask(const Request& r) {
    Send(r);
    return Receive();
  }

 private:
  int fd_ = -1;
  std::string buffer_;
};

Request Make(uint32_t id, const std::string& client, const std::string& command) {
  Request r;
  r.set_id(id);
  r.set_client(client);
  if (command == "status")
    r.mutable_status();
  else if (command == "gait")
    r.mutable_gait()->set_name("slithering");
  else if (command == "stop")
    r.mutable_stop();
  else if (command == "estop")
    r.mutable_estop();
  else if (command == "abort")
    r.mutable_abort();
  else if (command == "modules")
    r.mutable_modules();
  else if (command == "acquire")
    r.mutable_lease()->set_action(snaked::v1::Lease::ACQUIRE);
  else if (command == "release")
    r.mutable_lease()->set_action(snaked::v1::Lease::RELEASE);
  return r;
}

class CliServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char pattern[] = "/tmp/snaked-cli-test-XXXXXX";
    ASSERT_NE(mkdtemp(pattern), nullptr);
    dir_ = pattern;
    path_ = dir_ + "/snaked.sock";
  }
  void TearDown() override {
    server_.reset();
    std::filesystem::remove_all(dir_);
  }
  CliServerOptions Options() {
    CliServerOptions o;
    o.socket_path = path_;
    o.group = "";
    o.mode = 0660;
    o.log = [this](std::string_view line) {
      std::lock_guard lock(log_mutex_);
      log_.emplace_back(line);
    };
    return o;
  }
  void StartServer(CliServerOptions o) {
    server_ = std::make_unique<CliServer>(std::move(o), handler_);
    server_->Start();
  }
  void StartServer() { StartServer(Options()); }
  bool Logged(const std::string& part) {
    std::lock_guard lock(log_mutex_);
    for (const auto& l : log_)
      if (l.find(part) != std::string::npos) return true;
    return false;
  }
  // Waits (at most 5 s) until the server has `n` connections.
  bool WaitForConnections(std::size_t n) {
    for (int i = 0; i < 500; ++i) {
      if (server_->connection_count() == n) return true;
      std::this_thread::sleep_for(10ms);
    }
    return false;
  }

  std::string dir_;
  std::string path_;
  FakeHandler handler_;
  std::unique_ptr<CliServer> server_;
  std::mutex log_mutex_;
  std::vector<std::string> log_;
};

TEST_F(CliServerTest, StatusRoundTrip) {
  StartServer();
  RawClient c(path_);
  const Reply r = c.Ask(Make(1, "alice", "status"));
  EXPECT_EQ(r.id(), 1u);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.status().state(), snaked::v1::STATE_IDLE);
  EXPECT_FALSE(r.status().lease().held());  // the server fills in the lease
  EXPECT_EQ(handler_.calls(), std::vector<std::string>{"status from alice"});
}

TEST_F(CliServerTest, SecondClientIsRefusedWithTheHoldersNameWhileTheLeaseIsHeld) {
  StartServer();
  RawClient alice(path_);
  RawClient bob(path_);
  ASSERT_TRUE(alice.Ask(Make(1, "alice@bench", "gait")).ok());
  const Reply refused = bob.Ask(Make(2, "bob@lab", "gait"));
  EXPECT_FALSE(refused.ok());
  EXPECT_EQ(refused.id(), 2u);
  EXPECT_EQ(refused.error().code(), snaked::v1::ERROR_LEASE_HELD);
  const std::string expected = "command lease held by alice@bench (pid " + std::to_string(getpid()) + ", uid " +
                               std::to_string(getuid()) + ") since ";
  EXPECT_EQ(refused.error().message().rfind(expected, 0), 0u) << refused.error().message();
  EXPECT_EQ(handler_.calls(), std::vector<std::string>{"gait from alice@bench"});

  // The holder sees it as theirs in status, the other as someone else's.
  EXPECT_TRUE(alice.Ask(Make(3, "alice@bench", "status")).status().lease().yours());
  const Reply bob_status = bob.Ask(Make(4, "bob@lab", "status"));
  EXPECT_TRUE(bob_status.status().lease().held());
  EXPECT_FALSE(bob_status.status().lease().yours());
  EXPECT_EQ(bob_status.status().lease().holder(), "alice@bench");
}

TEST_F(CliServerTest, StopEstopAndAbortAreAcceptedFromTheNonHolder) {
  StartServer();
  RawClient alice(path_);
  RawClient bob(path_);
  ASSERT_TRUE(alice.Ask(Make(1, "alice", "gait")).ok());
  EXPECT_TRUE(bob.Ask(Make(2, "bob", "stop")).ok());
  EXPECT_TRUE(bob.Ask(Make(3, "bob", "estop")).ok());
  EXPECT_TRUE(bob.Ask(Make(4, "bob", "abort")).ok());
  EXPECT_EQ(handler_.calls(),
            (std::vector<std::string>{"gait from alice", "stop from bob", "estop from bob", "abort from bob"}));
  EXPECT_EQ(server_->leases().holder()->name, "alice");  // the lease stays where it was
}

TEST_F(CliServerTest, StatementsNeedTheLeaseOnlyWhenTheyMove) {
  StartServer();
  RawClient alice(path_);
  RawClient bob(path_);
  ASSERT_TRUE(alice.Ask(Make(1, "alice", "gait")).ok());
  Request read = Make(2, "bob", "");
  read.mutable_statement()->set_text("log chain.count");
  EXPECT_TRUE(bob.Ask(read).ok());
  Request move = Make(3, "bob", "");
  move.mutable_statement()->set_text("set amplitude = 0.9rad over 2s");
  EXPECT_EQ(bob.Ask(move).error().code(), snaked::v1::ERROR_LEASE_HELD);
}

TEST_F(CliServerTest, DisconnectReleasesTheLease) {
  StartServer();
  auto alice = std::make_unique<RawClient>(path_);
  RawClient bob(path_);
  ASSERT_TRUE(alice->Ask(Make(1, "alice", "gait")).ok());
  ASSERT_TRUE(WaitForConnections(2));
  alice.reset();
  ASSERT_TRUE(WaitForConnections(1));
  EXPECT_FALSE(server_->leases().holder());
  EXPECT_TRUE(bob.Ask(Make(2, "bob", "gait")).ok());
  EXPECT_TRUE(Logged("command lease of alice released: disconnected"));
  EXPECT_EQ(handler_.disconnects(), 1);
}

TEST_F(CliServerTest, ExplicitLeaseAcquireAndRelease) {
  StartServer();
  RawClient alice(path_);
  RawClient bob(path_);
  const Reply got = alice.Ask(Make(1, "alice", "acquire"));
  ASSERT_TRUE(got.ok());
  EXPECT_TRUE(got.lease().lease().yours());
  EXPECT_EQ(bob.Ask(Make(2, "bob", "acquire")).error().code(), snaked::v1::ERROR_LEASE_HELD);
  const Reply not_yours = bob.Ask(Make(3, "bob", "release"));
  EXPECT_EQ(not_yours.error().code(), snaked::v1::ERROR_UNAVAILABLE);
  EXPECT_NE(not_yours.error().message().find("you do not hold the command lease (command lease held by alice"),
            std::string::npos);
  EXPECT_TRUE(alice.Ask(Make(4, "alice", "release")).ok());
  EXPECT_TRUE(bob.Ask(Make(5, "bob", "acquire")).ok());
  EXPECT_TRUE(handler_.calls().empty());  // lease requests are the server's own
}

TEST_F(CliServerTest, TooLongLineIsAnsweredAndClosedAndTheServerGoesOn) {
  auto o = Options();
  o.max_line_bytes = 64;
  StartServer(o);
  {
    RawClient c(path_);
    c.Write(std::string(100, 'x') + "\n");
    const Reply r = c.Receive();
    EXPECT_EQ(r.error().code(), snaked::v1::ERROR_LINE_TOO_LONG);
    EXPECT_EQ(r.error().message(), "request line longer than 64 bytes; connection closed");
    EXPECT_EQ(c.ReadLine(), "");  // closed
  }
  {
    RawClient c(path_);  // exactly 64 bytes before the newline is allowed
    std::string line = "{\"id\":1,\"client\":\"c\",\"status\":{}}";
    line.append(64 - line.size(), ' ');
    c.Write(line + "\n");
    EXPECT_TRUE(c.Receive().ok());
  }
}

TEST_F(CliServerTest, MalformedJsonGetsAReasonAndTheConnectionStaysUsable) {
  StartServer();
  RawClient c(path_);
  c.Write("{not json\n");
  Reply r = c.Receive();
  EXPECT_EQ(r.id(), 0u);
  EXPECT_EQ(r.error().code(), snaked::v1::ERROR_BAD_REQUEST);
  EXPECT_EQ(r.error().message().rfind("malformed request: ", 0), 0u) << r.error().message();
  c.Write("{\"id\":2,\"reboot\":{}}\n");
  r = c.Receive();
  EXPECT_EQ(r.id(), 2u);  // recovered from the line
  EXPECT_EQ(r.error().code(), snaked::v1::ERROR_BAD_REQUEST);
  EXPECT_EQ(r.error().message(), "malformed request: reboot: Cannot find field.");
  c.Write("{\"id\":3}\n");
  r = c.Receive();
  EXPECT_EQ(r.id(), 3u);
  EXPECT_EQ(r.error().message().rfind("request has no command", 0), 0u) << r.error().message();
  EXPECT_TRUE(c.Ask(Make(4, "c", "status")).ok());
}

TEST_F(CliServerTest, HandlerExceptionIsAnInternalErrorAndTheServerGoesOn) {
  StartServer();
  RawClient c(path_);
  const Reply r = c.Ask(Make(1, "c", "modules"));
  EXPECT_EQ(r.error().code(), snaked::v1::ERROR_INTERNAL);
  EXPECT_EQ(r.error().message(), "internal error in modules: modules exploded");
  EXPECT_TRUE(c.Ask(Make(2, "c", "status")).ok());
}

TEST_F(CliServerTest, WatchStreamsCountSamplesAndRejectsBadRatesAndFields) {
  StartServer();
  RawClient c(path_);
  Request w = Make(7, "c", "");
  w.mutable_watch()->set_rate_hz(50);
  w.mutable_watch()->add_fields("gait.amplitude");
  w.mutable_watch()->set_count(3);
  c.Send(w);
  for (uint64_t seq = 1; seq <= 3; ++seq) {
    const Reply s = c.Receive();
    EXPECT_EQ(s.id(), 7u);
    EXPECT_TRUE(s.ok());
    EXPECT_EQ(s.sample().seq(), seq);
    EXPECT_EQ(s.sample().last(), seq == 3);
    EXPECT_EQ(s.sample().values().at("gait.amplitude"), 0.6);
  }
  // The stream ended: the next line answers the next request.
  EXPECT_EQ(c.Ask(Make(8, "c", "status")).id(), 8u);

  w.mutable_watch()->set_rate_hz(0);
  EXPECT_EQ(c.Ask(w).error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);
  w.mutable_watch()->set_rate_hz(1000);
  EXPECT_EQ(c.Ask(w).error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);
  w.mutable_watch()->set_rate_hz(10);
  w.mutable_watch()->add_fields("no.such");
  const Reply bad = c.Ask(w);
  EXPECT_EQ(bad.error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(bad.error().message(), "unknown telemetry field 'no.such'");
}

TEST_F(CliServerTest, StopClosesEveryConnectionEvenWithAWatchRunning) {
  StartServer();
  RawClient watcher(path_);
  RawClient holder(path_);
  ASSERT_TRUE(holder.Ask(Make(1, "holder", "gait")).ok());
  Request w = Make(2, "watcher", "");
  w.mutable_watch()->set_rate_hz(100);  // count 0: until the connection ends
  watcher.Send(w);
  EXPECT_TRUE(watcher.Receive().ok());
  server_->Stop();
  EXPECT_FALSE(server_->leases().holder());  // the holder's connection ended
  EXPECT_FALSE(std::filesystem::exists(path_));
  // Both see the end of the stream (after any samples already sent).
  for (int i = 0; i < 1000 && !watcher.ReadLine().empty(); ++i) {
  }
  EXPECT_EQ(watcher.ReadLine(), "");
  EXPECT_EQ(holder.ReadLine(), "");
  server_->Stop();  // idempotent
}

TEST_F(CliServerTest, StaleSocketFileIsReplaced) {
  {
    // A socket file nobody listens on, as a killed daemon leaves it.
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path_.c_str(), sizeof a.sun_path - 1);
    ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    ::close(fd);
  }
  ASSERT_TRUE(std::filesystem::is_socket(path_));
  StartServer();
  EXPECT_TRUE(Logged("removed the stale socket " + path_));
  RawClient c(path_);
  EXPECT_TRUE(c.Ask(Make(1, "c", "status")).ok());
}

TEST_F(CliServerTest, RefusesToStartWhileAnotherServerAnswers) {
  StartServer();
  FakeHandler other;
  CliServer second(Options(), other);
  try {
    second.Start();
    FAIL() << "started over a live server";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("another server answers on '" + path_ + "'"), std::string::npos) << e.what();
  }
  RawClient c(path_);  // the first still serves
  EXPECT_TRUE(c.Ask(Make(1, "c", "status")).ok());
}

TEST_F(CliServerTest, RefusesAPathThatIsNotASocket) {
  std::ofstream(path_) << "not a socket";
  CliServer dut(Options(), handler_);
  EXPECT_THROW(dut.Start(), std::runtime_error);
  EXPECT_TRUE(std::filesystem::is_regular_file(path_));  // left alone
}

TEST_F(CliServerTest, SocketModeOnDiskAndRemovedAtStop) {
  auto o = Options();
  o.mode = 0660;
  StartServer(o);
  struct stat st {};
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  EXPECT_TRUE(S_ISSOCK(st.st_mode));
  EXPECT_EQ(st.st_mode & 07777, 0660u);
  EXPECT_EQ(st.st_gid, getegid());
  server_->Stop();
  EXPECT_FALSE(std::filesystem::exists(path_));
  EXPECT_FALSE(server_->running());

  o.mode = 0600;
  StartServer(o);
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);
}

TEST_F(CliServerTest, SetPermissionsChangesTheFileInPlace) {
  StartServer();
  server_->SetPermissions(0600, "");
  struct stat st {};
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);
  EXPECT_TRUE(Logged("socket mode now 0600, group the daemon's"));
  EXPECT_THROW(server_->SetPermissions(0660, "no-such-group-snaked-test"), std::runtime_error);
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);  // a missing group changes nothing
  RawClient c(path_);
  EXPECT_TRUE(c.Ask(Make(1, "c", "status")).ok());
}

TEST_F(CliServerTest, AMissingGroupIsAClearError) {
  auto o = Options();
  o.group = "no-such-group-snaked-test";
  CliServer dut(o, handler_);
  try {
    dut.Start();
    FAIL() << "started with a missing group";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("CLI socket group 'no-such-group-snaked-test' does not exist"),
              std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(path_));
}

TEST_F(CliServerTest, ModeParsing) {
  EXPECT_EQ(ParseSocketMode("0660"), 0660u);
  EXPECT_EQ(ParseSocketMode("600"), 0600u);
  EXPECT_THROW(ParseSocketMode("0668"), std::invalid_argument);
  EXPECT_THROW(ParseSocketMode(""), std::invalid_argument);
  EXPECT_THROW(ParseSocketMode("17777"), std::invalid_argument);
  snaked::v1::Cli cli;
  cli.set_socket_path("/run/snaked/snaked.sock");
  cli.set_mode("0640");
  cli.set_group("");
  const auto o = CliServerOptions::FromConfig(cli);
  EXPECT_EQ(o.socket_path, "/run/snaked/snaked.sock");
  EXPECT_EQ(o.mode, 0640u);
  EXPECT_EQ(o.group, "");
}

TEST_F(CliServerTest, TooManyClients) {
  auto o = Options();
  o.max_clients = 1;
  StartServer(o);
  RawClient first(path_);
  ASSERT_TRUE(first.Ask(Make(1, "a", "status")).ok());
  RawClient second(path_);
  const Reply r = second.Receive();
  EXPECT_EQ(r.error().code(), snaked::v1::ERROR_TOO_MANY_CLIENTS);
  EXPECT_EQ(second.ReadLine(), "");
  EXPECT_TRUE(first.Ask(Make(2, "a", "status")).ok());
}

TEST_F(CliServerTest, IdleConnectionIsClosed) {
  auto o = Options();
  o.idle_timeout = 100ms;
  StartServer(o);
  RawClient c(path_);
  const Reply r = c.Receive();  // waits up to 5 s
  EXPECT_EQ(r.error().code(), snaked::v1::ERROR_IDLE_TIMEOUT);
  EXPECT_EQ(c.ReadLine(), "");
}

// Peer credentials: a forked child drops to uid/gid 65534 and connects. Needs root.
struct ChildResult {
  int connect_errno = 0;
  std::string line;
};

ChildResult ConnectAs(const std::string& path, gid_t gid, uid_t uid) {
  int pipe_fds[2];
  EXPECT_EQ(pipe(pipe_fds), 0);
  const pid_t pid = fork();
  if (pid == 0) {
    // Child: only system calls from here on.
    ::close(pipe_fds[0]);
    const gid_t groups[1] = {gid};
    if (setgroups(1, groups) != 0 || setgid(gid) != 0 || setuid(uid) != 0) _exit(2);
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
    char out[4096];
    std::size_t n = 0;
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      const int e = errno;
      out[0] = 'E';
      std::memcpy(out + 1, &e, sizeof e);
      n = 1 + sizeof e;
    } else {
      const char request[] = "{\"id\":1,\"status\":{}}\n";
      // The server may refuse and close before this is sent: no SIGPIPE, the reply is still read.
      (void)!::send(fd, request, sizeof request - 1, MSG_NOSIGNAL);
      out[0] = 'L';
      n = 1;
      for (;;) {
        const ssize_t got = ::read(fd, out + n, sizeof out - n);
        if (got <= 0) break;
        n += static_cast<std::size_t>(got);
        if (n >= sizeof out || std::memchr(out + 1, '\n', n - 1) != nullptr) break;  // one reply line
      }
    }
    (void)!::write(pipe_fds[1], out, n);
    _exit(0);
  }
  ::close(pipe_fds[1]);
  std::string data;
  char chunk[4096];
  for (;;) {
    const ssize_t got = ::read(pipe_fds[0], chunk, sizeof chunk);
    if (got <= 0) break;
    data.append(chunk, static_cast<std::size_t>(got));
  }
  ::close(pipe_fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
      << "child: "
      << (WIFEXITED(status) ? "exit " + std::to_string(WEXITSTATUS(status)) + " (2: could not drop privileges)"
                            : "signal " + std::to_string(WTERMSIG(status)));
  ChildResult result;
  if (!data.empty() && data[0] == 'E' && data.size() == 1 + sizeof(int))
    std::memcpy(&result.connect_errno, data.data() + 1, sizeof(int));
  else if (!data.empty())
    result.line = data.substr(1, data.find('\n') == std::string::npos ? std::string::npos : data.find('\n') - 1);
  return result;
}

class CliServerPeerTest : public CliServerTest {
 protected:
  void SetUp() override {
    if (geteuid() != 0) GTEST_SKIP() << "needs root to run a client as another user";
    CliServerTest::SetUp();
    ASSERT_EQ(chmod(dir_.c_str(), 0755), 0);  // the other user may reach the socket
  }
};

TEST_F(CliServerPeerTest, OtherUserIsRefusedWithTheReason) {
  auto o = Options();
  o.mode = 0666;  // the file system lets everyone in: the credential check must refuse
  StartServer(o);
  const ChildResult r = ConnectAs(path_, 65534, 65534);
  ASSERT_EQ(r.connect_errno, 0) << std::strerror(r.connect_errno);
  Reply reply;
  std::string error;
  ASSERT_TRUE(ParseJsonLine(r.line, &reply, &error)) << error << ": " << r.line;
  EXPECT_EQ(reply.error().code(), snaked::v1::ERROR_PERMISSION_DENIED);
  EXPECT_NE(reply.error().message().find("uid 65534"), std::string::npos) << reply.error().message();
  EXPECT_NE(reply.error().message().find("may not use snaked's socket: only root, uid 0 (the daemon's user) and "
                                         "members of group"),
            std::string::npos)
      << reply.error().message();
  EXPECT_TRUE(handler_.calls().empty());
  EXPECT_TRUE(Logged("refused pid "));
  EXPECT_EQ(handler_.disconnects(), 0);  // a refused peer never reached the handler
  RawClient c(path_);                    // the server goes on
  EXPECT_TRUE(c.Ask(Make(1, "root", "status")).ok());
}

TEST_F(CliServerPeerTest, MemberOfTheSocketsGroupIsAllowed) {
  auto o = Options();
  o.mode = 0666;
  StartServer(o);
  // The socket's group is the daemon's (group ""), gid 0 here: a uid 65534 process in gid 0.
  const ChildResult r = ConnectAs(path_, getegid(), 65534);
  ASSERT_EQ(r.connect_errno, 0);
  Reply reply;
  std::string error;
  ASSERT_TRUE(ParseJsonLine(r.line, &reply, &error)) << error << ": " << r.line;
  EXPECT_TRUE(reply.ok()) << r.line;
  const auto calls = handler_.calls();
  ASSERT_EQ(calls.size(), 1u);
  EXPECT_EQ(calls[0].rfind("status from uid 65534 pid ", 0), 0u) << calls[0];  // no name given
}

TEST_F(CliServerPeerTest, Mode0660KeepsOtherUsersOutAtTheFileSystem) {
  StartServer();  // 0660, root's group
  const ChildResult r = ConnectAs(path_, 65534, 65534);
  EXPECT_EQ(r.connect_errno, EACCES);
}

TEST(CliPeerPolicyTest, CheckPeer) {
  EXPECT_EQ(CheckPeer(0, 0, 1000, 990), "");        // root
  EXPECT_EQ(CheckPeer(1000, 1000, 1000, 990), "");  // the daemon's user
  EXPECT_EQ(CheckPeer(1234, 990, 1000, 990), "");   // primary group is the socket's
  const std::string r = CheckPeer(65534, 65534, 1000, 990);
  EXPECT_EQ(r.rfind("uid 65534", 0), 0u) << r;
  EXPECT_NE(r.find("(gid 990) may"), std::string::npos) << r;
}

}  // namespace
}  // namespace snake::daemon
