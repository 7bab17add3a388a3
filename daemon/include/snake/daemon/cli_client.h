#pragma once

#include <iosfwd>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "snake/daemon/config.h"
#include "snake/scripting/schema.h"
#include "snake/scripting/units.h"
#include "snaked/v1/cli.pb.h"

// snakectl's side of the CLI socket (daemon/CLI.md): the command line turned into a Request,
// a blocking connection, and a Reply printed for people or as JSON. main() stays thin so
// this is tested on its own.
namespace snake::daemon::cli {

using snaked::v1::Reply;
using snaked::v1::Request;

// Exit codes (sysexits.h), documented in daemon/CLI.md and `snakectl --help`.
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;       // any other error the daemon reported
inline constexpr int kExitUsage = 64;        // bad command line (EX_USAGE)
inline constexpr int kExitDataError = 65;    // a mission or statement has errors (EX_DATAERR)
inline constexpr int kExitNoInput = 66;      // a file cannot be read (EX_NOINPUT)
inline constexpr int kExitUnavailable = 69;  // no daemon answers on the socket (EX_UNAVAILABLE)
inline constexpr int kExitTempFail = 75;     // another client holds the command lease (EX_TEMPFAIL)
inline constexpr int kExitNoPerm = 77;       // the socket or the daemon refused this user (EX_NOPERM)

/// A command that cannot be sent or completed, with the exit code it ends snakectl with.
class CommandError : public std::runtime_error {
 public:
  CommandError(int exit_code, const std::string& message) : std::runtime_error(message), exit_code_(exit_code) {}
  int exit_code() const { return exit_code_; }

 private:
  int exit_code_;
};

/// <runtime directory>/snaked.sock, the rule of the daemon's default (config.h's
/// ConfigEnvironment: $RUNTIME_DIRECTORY, else ./snaked-run).
std::string DefaultSocketPath(const ConfigEnvironment& env);
/// "user@host" ($USER, else the passwd name, else "uid N").
std::string DefaultClientName();

/// A number with an optional unit as the mission language writes it ("0.6rad", "-20deg",
/// "0.5Hz", "2", "1e-3s"), in base units. nullopt and *error set on bad text.
struct Quantity {
  double value = 0.0;  // base units
  scripting::Dim dim;
};
std::optional<Quantity> ParseQuantity(std::string_view text, std::string* error);

enum class CommandKind : uint8_t { kOneShot, kWatch, kShell };

struct Command {
  CommandKind kind = CommandKind::kOneShot;
  Request request;  // for kOneShot and kWatch (id and client are set by the caller)
};

/// Builds the request of a daemon command (args[0] is the command: status, modules, chain,
/// gait, set, stop, estop, clear, run, abort, watch, log, lease, shell). Values are checked
/// against `schema` (a gait's parameter names and units; a unit-less number takes the
/// parameter's unit). `run FILE` reads the file.
/// @throws CommandError with kExitUsage (bad command line) or kExitNoInput (run's file).
Command BuildCommand(const std::vector<std::string>& args, const scripting::Schema& schema);

/// The exit code for a reply (0 when ok).
int ExitCode(const Reply& reply);

/// Prints a reply for people: the payload to `out`, an error's message (and diagnostics) to
/// `err`, each ending with a newline.
void PrintReply(const Reply& reply, std::ostream& out, std::ostream& err);

/// A blocking connection to the daemon's socket, one JSON line each way.
class Connection {
 public:
  /// @throws CommandError kExitUnavailable (no socket, nobody listening) or kExitNoPerm.
  explicit Connection(const std::string& socket_path);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  /// @throws CommandError kExitUnavailable when the daemon went away.
  void Send(const Request& request);
  /// The next reply; its JSON line (without '\n') in *line when given. False at end of stream
  /// (the daemon closed the connection). @throws CommandError kExitFailure on a line that is
  /// not a Reply.
  bool Receive(Reply* reply, std::string* line = nullptr);

 private:
  int fd_ = -1;
  std::string path_;
  std::string buffer_;
};

struct ClientOptions {
  std::string socket_path;
  std::string name;
  bool json = false;
};

/// Sends a one-shot command and prints its reply (JSON line as received with `json`).
/// Returns the exit code. @throws CommandError when the daemon cannot be reached.
int RunOneShot(const ClientOptions& options, Request request, std::ostream& out, std::ostream& err);

/// Sends a Watch and prints every sample until its count, an error or the end of the stream.
int RunWatch(const ClientOptions& options, Request request, std::ostream& out, std::ostream& err);

/// The prompt: every line of `in` is sent as a Statement (a mission-language statement) and
/// its reply printed; lines starting with '.' are the prompt's own (.status, .lease acquire,
/// .lease release, .help, .quit). `prompt` is printed before each line when not empty (a
/// terminal). Returns 0 when every line succeeded, else the exit code of the last failure;
/// kExitUnavailable when the daemon went away.
int RunShell(const ClientOptions& options, std::istream& in, std::ostream& out, std::ostream& err,
             const std::string& prompt);

/// snakectl's usage text for the daemon commands (with the exit codes).
std::string_view DaemonUsage();

}  // namespace snake::daemon::cli
