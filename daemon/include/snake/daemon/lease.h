#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>

#include "snaked/v1/cli.pb.h"

// The command lease of the safety supervisor (issue 8): one client at a time may command the
// robot. Motion commands need the lease and take it when it is free; another client's motion
// command is refused with the holder's name. Stop, e-stop and abort are always accepted from
// every allowed client, and reads need no lease. A lease belongs to one connection: it ends
// when that connection closes or releases it (daemon/CLI.md, "Leases").
namespace snake::daemon {

/// Who is connected: the peer's credentials (SO_PEERCRED) and the name it gave.
struct ClientInfo {
  uint64_t connection_id = 0;  // unique per connection for the server's lifetime
  std::string name;            // Request.client, or "uid U pid P" when it gave none
  uid_t uid = 0;
  gid_t gid = 0;
  pid_t pid = 0;
};

/// What a request does, for the lease.
enum class CommandClass : uint8_t {
  kRead,    // status, modules, chain, watch, log export, a statement that does not move
  kMotion,  // gait, set, run, clear, a statement that moves: needs the lease
  kSafety,  // stop, estop, abort: always accepted
  kLease,   // lease acquire/release/query
  kNone,    // no command set
};

/// A statement moves when any of its tokens is a motion keyword of the mission language
/// (gait, set, compliance, motion, hold, release, gains, lifetime). `stop` alone does not
/// (it is a safety command); `log`, `mark`, `let`, `wait` do not.
bool StatementMoves(std::string_view text);

/// The class of a request's command.
CommandClass Classify(const snaked::v1::Request& request);

/// Formats a time as UTC RFC 3339 with seconds ("2026-12-18T09:16:06Z").
std::string FormatUtc(std::chrono::system_clock::time_point t);

class LeaseManager {
 public:
  using Clock = std::function<std::chrono::system_clock::time_point()>;

  struct Holder {
    uint64_t connection_id = 0;
    std::string name;
    pid_t pid = 0;
    uid_t uid = 0;
    std::chrono::system_clock::time_point since;
  };

  struct Decision {
    bool allowed = false;
    bool acquired = false;  // this call took the lease
    std::string reason;     // when refused: RefusalText of the holder
  };

  /// `clock` gives the time a lease is taken (tests pass a fixed one).
  explicit LeaseManager(Clock clock = [] { return std::chrono::system_clock::now(); });

  /// Whether `client` may run a command of class `c`: reads, safety and lease requests always;
  /// motion when the client holds the lease or it is free (it then takes it).
  Decision Authorize(CommandClass c, const ClientInfo& client);
  /// Takes the lease (allowed when free or already held by this connection).
  Decision Acquire(const ClientInfo& client);
  /// Gives it back. False when this connection did not hold it.
  bool Release(uint64_t connection_id);
  /// The connection closed: its lease, if any, is released. True when it held one.
  bool Disconnected(uint64_t connection_id);

  std::optional<Holder> holder() const;
  /// The lease as the wire reports it, from `asking_connection`'s point of view.
  snaked::v1::LeaseInfo Info(uint64_t asking_connection) const;

  /// "command lease held by alice@bench (pid 42, uid 1000) since 2026-12-18T09:16:06Z".
  static std::string RefusalText(const Holder& holder);

 private:
  Clock clock_;
  mutable std::mutex mutex_;
  std::optional<Holder> holder_;
};

}  // namespace snake::daemon
