#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include "snake/daemon/lease.h"
#include "snaked/v1/cli.pb.h"
#include "snaked/v1/config.pb.h"

// The CLI socket (issue 8): a Unix stream socket speaking JSON lines (daemon/CLI.md), served
// by Boost.Asio on a thread of its own. The server owns the socket file, the peer-credential
// policy, the line framing and limits, the command lease and the Watch streams; what the
// commands do is the CliHandler's, which the daemon core implements.
namespace snake::daemon {

using snaked::v1::Reply;
using snaked::v1::Request;

/// What the daemon core implements for the CLI. Every call comes from the server's I/O
/// thread, one at a time (never two at once), so an implementation needs no lock of its own
/// for the calls themselves; it must not block for long (it delays every client) and should
/// hand motion to the control side through its queues. An exception thrown out of a call is
/// caught: the client gets ERROR_INTERNAL with its what() and the server goes on.
class CliHandler {
 public:
  virtual ~CliHandler() = default;

  /// Answers one request. The server has already parsed it, checked the peer, and applied
  /// the lease (a motion command arrives only from the lease holder; stop, estop and abort
  /// from anyone allowed). Lease and Watch requests never come here. Set reply.ok (or
  /// reply.error) and one payload; the server sets reply.id, and the lease in a StatusReply.
  virtual Reply Handle(const Request& request, const ClientInfo& client) = 0;

  /// One sample of a running Watch, polled by the server at the watch's rate (the first at
  /// once). Fill *sample's time_s and values (the server sets seq and last). Return false to
  /// end the watch with *error (e.g. ERROR_INVALID_ARGUMENT naming an unknown field).
  virtual bool WatchSample(const snaked::v1::Watch& watch, const ClientInfo& client, snaked::v1::WatchSample* sample,
                           snaked::v1::Error* error) = 0;

  /// A connection that passed the peer and limit checks closed (its lease, if it held one, is
  /// already released).
  virtual void Disconnected(const ClientInfo& /*client*/) {}
};

struct CliServerOptions {
  /// The socket file; shorter than 108 bytes (sockaddr_un).
  std::string socket_path = "snaked-run/snaked.sock";
  /// Permissions of the socket file (connecting needs write permission).
  mode_t mode = 0660;
  /// Group of the socket file; "" leaves the daemon's group. A name that does not exist is an
  /// error at Start().
  std::string group = "snaked";
  /// Connections beyond this get ERROR_TOO_MANY_CLIENTS and are closed.
  std::size_t max_clients = 16;
  /// Longest request line in bytes, the '\n' excluded. A longer line gets ERROR_LINE_TOO_LONG
  /// and its connection is closed (a Run carries its mission text: 1 MiB by default).
  std::size_t max_line_bytes = 1 << 20;
  /// A connection without a request for this long (and no watch running) gets
  /// ERROR_IDLE_TIMEOUT and is closed. Zero: never.
  std::chrono::milliseconds idle_timeout = std::chrono::minutes(10);
  /// Where the server's own messages go (a client refused, a handler that threw, I/O errors).
  /// Called on the I/O thread, and on the caller's by Start() and SetPermissions(): it must be
  /// thread-safe when those run while the server serves. Default: stderr.
  std::function<void(std::string_view)> log;

  /// The configuration's `cli` section (defaults applied): path, mode and group.
  /// @throws std::invalid_argument on a mode that is not an octal number up to 07777.
  static CliServerOptions FromConfig(const snaked::v1::Cli& cli);
};

/// Parses an octal mode string ("0660", "660"). @throws std::invalid_argument naming the text.
mode_t ParseSocketMode(std::string_view octal);

/// Who may connect: root, the daemon's own uid, and members of the socket's group (the peer's
/// primary gid, or its user's supplementary groups as getgrouplist(3) lists them). Returns ""
/// when allowed, otherwise the reason sent to the client ("uid 65534 (nobody) ... may not
/// ..."). `daemon_uid` is the server's euid, `socket_gid` the socket file's group.
std::string CheckPeer(uid_t peer_uid, gid_t peer_gid, uid_t daemon_uid, gid_t socket_gid);

class CliServer {
 public:
  /// `handler` must outlive the server. Nothing is opened until Start().
  CliServer(CliServerOptions options, CliHandler& handler);
  /// Stops (as Stop()).
  ~CliServer();
  CliServer(const CliServer&) = delete;
  CliServer& operator=(const CliServer&) = delete;
  CliServer(CliServer&&) = delete;
  CliServer& operator=(CliServer&&) = delete;

  /// Creates the socket file (mode and group set before it listens, so no one can connect
  /// earlier), and starts the I/O thread. A socket file nobody answers on (a previous run that
  /// died) is replaced. Setup code.
  /// @throws std::runtime_error when another server answers on the path, the path exists and
  ///   is not a socket, the group does not exist, or a system call fails (with errno's text).
  void Start();
  /// Closes every connection (their leases end), stops the thread and removes the socket
  /// file. Idempotent; safe to call from any thread except the I/O thread.
  void Stop();

  /// SIGHUP's live change of `cli.mode` / `cli.group` (config.h's PlanReload): chmod/chown of
  /// the socket file in place; the peer check uses the new group for connections accepted
  /// afterwards (open ones stay). Any thread; the server must be running.
  /// @throws std::runtime_error when the group does not exist or chmod/chown fails (nothing
  ///   changed then, except a mode set before a chown that failed).
  void SetPermissions(mode_t mode, const std::string& group);

  bool running() const;
  const std::string& socket_path() const;
  /// The command lease (the daemon may show it, or release it from its own supervisor).
  LeaseManager& leases();
  /// Connections open now (for tests and status).
  std::size_t connection_count() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace snake::daemon
