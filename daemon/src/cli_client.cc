#include "snake/daemon/cli_client.h"

#include <pwd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>
#include <utility>

#include "snake/daemon/cli_protocol.h"
#include "snake/scripting/parser.h"

namespace snake::daemon::cli {
namespace {

using snaked::v1::ErrorCode;

[[noreturn]] void Usage(const std::string& message) { throw CommandError(kExitUsage, message); }

std::string Dimension(const scripting::Dim& dim) {
  return dim.dimensionless() ? std::string("plain number") : "number in " + scripting::ToString(dim);
}

// A value for a parameter of dimension `want`: a plain number takes the parameter's unit.
double ValueFor(std::string_view what, std::string_view text, const scripting::Dim& want) {
  std::string error;
  const auto q = ParseQuantity(text, &error);
  if (!q) Usage(std::string(what) + ": " + error);
  if (q->dim == want || q->dim.dimensionless()) return q->value;
  Usage(std::string(what) + " needs a " + Dimension(want) + ", got a " + Dimension(q->dim) + " ('" + std::string(text) +
        "')");
}

const scripting::GaitSpec* FindGait(const scripting::Schema& schema, std::string_view name) {
  for (const auto& g : schema.gaits)
    if (g.name == name) return &g;
  return nullptr;
}

std::string GaitNames(const scripting::Schema& schema) {
  std::string out;
  for (const auto& g : schema.gaits) out += (out.empty() ? "" : ", ") + g.name;
  return out;
}

uint32_t ParseCount(std::string_view what, const std::string& text) {
  char* end = nullptr;
  errno = 0;
  const unsigned long v = std::strtoul(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno != 0 || v > 0xffffffffUL || text[0] == '-')
    Usage(std::string(what) + ": '" + text + "' is not a whole number");
  return static_cast<uint32_t>(v);
}

double ParseSeconds(std::string_view what, const std::string& text) {
  return ValueFor(what, text, scripting::dims::kTime);
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CommandError(kExitNoInput, "cannot read '" + path + "'");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

std::string FormatNumber(double v) {
  std::ostringstream s;
  s << std::setprecision(6) << v;
  return s.str();
}

std::string LeaseText(const snaked::v1::LeaseInfo& lease) {
  if (!lease.held()) return "free";
  return "held by " + lease.holder() + " (pid " + std::to_string(lease.pid()) + ", uid " + std::to_string(lease.uid()) +
         ") since " + lease.since() + (lease.yours() ? " (yours)" : "");
}

std::string StateName(snaked::v1::DaemonState s) {
  std::string name = snaked::v1::DaemonState_Name(s);
  if (name.rfind("STATE_", 0) == 0) name = name.substr(6);
  std::transform(name.begin(), name.end(), name.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return name;
}

template <typename Map>
std::string SortedValues(const Map& map) {
  std::map<std::string, double> sorted(map.begin(), map.end());
  std::string out;
  for (const auto& [k, v] : sorted) out += (out.empty() ? "" : " ") + k + "=" + FormatNumber(v);
  return out;
}

}  // namespace

std::string DefaultSocketPath(const ConfigEnvironment& env) { return env.runtime_directory + "/snaked.sock"; }

std::string DefaultClientName() {
  std::string user;
  if (const char* u = std::getenv("USER"); u != nullptr && *u != '\0') user = u;
  if (user.empty()) {
    std::vector<char> buffer(4096);
    passwd entry{};
    passwd* result = nullptr;
    if (getpwuid_r(getuid(), &entry, buffer.data(), buffer.size(), &result) == 0 && result != nullptr)
      user = entry.pw_name;
    else
      user = "uid " + std::to_string(getuid());
  }
  char host[256] = {};
  if (gethostname(host, sizeof host - 1) != 0) std::strcpy(host, "localhost");
  return user + "@" + host;
}

std::optional<Quantity> ParseQuantity(std::string_view text, std::string* error) {
  std::string_view body = text;
  double sign = 1.0;
  if (!body.empty() && (body[0] == '-' || body[0] == '+')) {
    if (body[0] == '-') sign = -1.0;
    body.remove_prefix(1);
  }
  scripting::Lexer lexer(body);
  const scripting::Token number = lexer.Next();
  const scripting::Token after = lexer.Next();
  if (number.kind != scripting::TokenKind::kNumber || after.kind != scripting::TokenKind::kEof) {
    *error = "'" + std::string(text) + "' is not a number with an optional unit (e.g. 0.6rad, 20deg, 0.5Hz, 2s)";
    return std::nullopt;
  }
  Quantity q;
  q.value = sign * number.number;
  if (!number.unit.empty()) {
    std::string unit_error;
    const auto unit = scripting::ParseUnit(number.unit, &unit_error);
    if (!unit) {
      *error = "'" + std::string(text) + "': " + unit_error;
      return std::nullopt;
    }
    q.value *= unit->scale;
    q.dim = unit->dim;
  }
  if (!std::isfinite(q.value)) {
    *error = "'" + std::string(text) + "' is not finite";
    return std::nullopt;
  }
  return q;
}

Command BuildCommand(const std::vector<std::string>& args, const scripting::Schema& schema) {
  if (args.empty()) return {.kind = CommandKind::kShell, .request = {}};
  const std::string& c = args[0];
  const std::vector<std::string> rest(args.begin() + 1, args.end());
  Command command;
  Request& r = command.request;
  auto no_args = [&] {
    if (!rest.empty()) Usage(c + ": takes no arguments (got '" + rest[0] + "')");
  };
  if (c == "shell") {
    no_args();
    command.kind = CommandKind::kShell;
  } else if (c == "status") {
    no_args();
    r.mutable_status();
  } else if (c == "modules") {
    if (rest.size() > 1) Usage("modules: at most one argument, the chain");
    r.mutable_modules()->set_chain(rest.empty() ? "" : rest[0]);
  } else if (c == "chain") {
    if (rest.size() > 1 || (rest.size() == 1 && rest[0] != "accept")) Usage("chain: no argument, or 'accept'");
    r.mutable_chain()->set_accept(rest.size() == 1);
  } else if (c == "gait") {
    if (rest.empty()) Usage("gait: name a gait (" + GaitNames(schema) + ")");
    const auto* gait = FindGait(schema, rest[0]);
    if (gait == nullptr) Usage("gait: unknown gait '" + rest[0] + "' (gaits: " + GaitNames(schema) + ")");
    auto* g = r.mutable_gait();
    g->set_name(rest[0]);
    for (std::size_t i = 1; i < rest.size(); ++i) {
      const auto eq = rest[i].find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == rest[i].size())
        Usage("gait: '" + rest[i] + "' is not NAME=VALUE (e.g. amplitude=0.6rad)");
      const std::string name = rest[i].substr(0, eq);
      const auto p = std::find_if(gait->parameters.begin(), gait->parameters.end(),
                                  [&](const scripting::ParameterSpec& s) { return s.name == name; });
      if (p == gait->parameters.end()) {
        std::string names;
        for (const auto& s : gait->parameters) names += (names.empty() ? "" : ", ") + s.name;
        Usage("gait " + gait->name + " has no parameter '" + name + "' (parameters: " + names + ")");
      }
      (*g->mutable_parameters())[name] = ValueFor("gait " + gait->name + " " + name, rest[i].substr(eq + 1), p->dim);
    }
  } else if (c == "set") {
    if (rest.size() != 2 && !(rest.size() == 4 && rest[2] == "over"))
      Usage("set: usage: set PARAMETER VALUE [over DURATION]");
    // The running gait is the daemon's to know; the unit must fit the parameter in some gait.
    const scripting::ParameterSpec* spec = nullptr;
    for (const auto& g : schema.gaits)
      for (const auto& p : g.parameters)
        if (p.name == rest[0] && spec == nullptr) spec = &p;
    if (spec == nullptr) Usage("set: no gait has a parameter '" + rest[0] + "'");
    auto* s = r.mutable_set();
    s->set_parameter(rest[0]);
    s->set_value(ValueFor("set " + rest[0], rest[1], spec->dim));
    if (rest.size() == 4) s->set_over_s(ParseSeconds("set ... over", rest[3]));
    if (s->over_s() < 0) Usage("set: 'over' needs a duration of 0 s or more");
  } else if (c == "stop") {
    no_args();
    r.mutable_stop();
  } else if (c == "estop") {
    no_args();
    r.mutable_estop();
  } else if (c == "clear") {
    if (rest.size() > 1) Usage("clear: at most one argument, the module index");
    auto* cl = r.mutable_clear_faults();
    if (!rest.empty()) cl->set_module(ParseCount("clear", rest[0]));
  } else if (c == "run") {
    if (rest.size() != 1) Usage("run: usage: run FILE");
    auto* run = r.mutable_run();
    run->set_text(ReadFile(rest[0]));
    run->set_name(rest[0]);
  } else if (c == "abort") {
    no_args();
    r.mutable_abort();
  } else if (c == "watch") {
    command.kind = CommandKind::kWatch;
    auto* w = r.mutable_watch();
    w->set_rate_hz(10.0);
    for (std::size_t i = 0; i < rest.size(); ++i) {
      if (rest[i] == "--rate" || rest[i] == "--count") {
        if (i + 1 >= rest.size()) Usage("watch: " + rest[i] + " needs a value");
        const std::string& v = rest[++i];
        if (rest[i - 1] == "--count") {
          w->set_count(ParseCount("watch --count", v));
        } else {
          std::string error;
          const auto q = ParseQuantity(v, &error);
          // A rate is a plain number of samples per second ("10"); "10Hz" would mean gait
          // cycles (2 pi rad/s) in the mission language, so it is not accepted here.
          if (!q || !q->dim.dimensionless() || !(q->value > 0.0 && q->value <= 100.0))
            Usage("watch --rate: '" + v + "' is not a rate in (0, 100] samples per second");
          w->set_rate_hz(q->value);
        }
      } else if (!rest[i].empty() && rest[i][0] == '-') {
        Usage("watch: unknown option '" + rest[i] + "'");
      } else {
        w->add_fields(rest[i]);
      }
    }
  } else if (c == "log") {
    if (rest.empty() || rest[0] != "export") Usage("log: usage: log export TABLE [--since S] [--until S]");
    auto* e = r.mutable_log_export();
    for (std::size_t i = 1; i < rest.size(); ++i) {
      if (rest[i] == "--csv") continue;  // CSV is the only format
      if (rest[i] == "--since" || rest[i] == "--until") {
        if (i + 1 >= rest.size()) Usage("log export: " + rest[i] + " needs a time in seconds");
        const double t = ParseSeconds("log export " + rest[i], rest[i + 1]);
        if (rest[i] == "--since")
          e->set_since_s(t);
        else
          e->set_until_s(t);
        ++i;
      } else if (!rest[i].empty() && rest[i][0] == '-') {
        Usage("log export: unknown option '" + rest[i] + "'");
      } else if (e->table().empty()) {
        e->set_table(rest[i]);
      } else {
        Usage("log export: one table only (got '" + e->table() + "' and '" + rest[i] + "')");
      }
    }
    if (e->table().empty()) Usage("log export: name a table");
  } else if (c == "lease") {
    if (rest.size() > 1) Usage("lease: usage: lease [acquire|release]");
    auto* l = r.mutable_lease();
    if (rest.empty())
      l->set_action(snaked::v1::Lease::ACTION_UNSPECIFIED);
    else if (rest[0] == "acquire")
      l->set_action(snaked::v1::Lease::ACQUIRE);
    else if (rest[0] == "release")
      l->set_action(snaked::v1::Lease::RELEASE);
    else
      Usage("lease: '" + rest[0] + "' is neither acquire nor release");
  } else {
    Usage("unknown command '" + c + "'");
  }
  return command;
}

int ExitCode(const Reply& reply) {
  if (reply.ok()) return kExitOk;
  switch (reply.error().code()) {
    case snaked::v1::ERROR_LEASE_HELD:
      return kExitTempFail;
    case snaked::v1::ERROR_BAD_MISSION:
      return kExitDataError;
    case snaked::v1::ERROR_PERMISSION_DENIED:
      return kExitNoPerm;
    case snaked::v1::ERROR_TOO_MANY_CLIENTS:
      return kExitUnavailable;
    default:
      return kExitFailure;
  }
}

void PrintReply(const Reply& reply, std::ostream& out, std::ostream& err) {
  if (!reply.ok()) {
    std::string code = snaked::v1::ErrorCode_Name(reply.error().code());
    err << "snakectl: " << (reply.error().message().empty() ? code : reply.error().message()) << "\n";
    if (!reply.error().diagnostics().empty()) {
      err << reply.error().diagnostics();
      if (reply.error().diagnostics().back() != '\n') err << "\n";
    }
    return;
  }
  switch (reply.payload_case()) {
    case Reply::kStatus: {
      const auto& s = reply.status();
      out << "state: " << StateName(s.state()) << "\n";
      for (const auto& c : s.chains()) {
        out << "chain " << c.name() << ": " << c.modules() << "/" << c.expected_modules() << " modules, "
            << c.transport() << (c.gait().empty() ? ", no gait" : ", gait " + c.gait()) << "\n";
      }
      if (s.has_loop()) {
        const auto& l = s.loop();
        out << "loop: " << FormatNumber(l.rate_hz()) << " Hz, " << l.cycles() << " cycles, " << l.overruns()
            << " overruns, max cycle " << FormatNumber(l.max_cycle_us()) << " us, period error p99 "
            << FormatNumber(l.period_error_p99_us()) << " us" << (l.realtime() ? ", real time" : ", not real time")
            << "\n";
      }
      if (s.has_estimator()) {
        out << "estimator: " << (s.estimator().healthy() ? "healthy" : "NOT healthy") << " (" << s.estimator().filter()
            << ")" << (s.estimator().detail().empty() ? "" : ": " + s.estimator().detail());
        char nis[32];
        std::snprintf(nis, sizeof nis, "%.2f", s.estimator().nis_per_row());
        out << "; NIS per row " << nis << ", " << s.estimator().resets() << " resets"
            << (s.estimator().last_reset().empty() ? "" : " (last: " + s.estimator().last_reset() + ")") << "\n";
      }
      if (s.has_mission()) {
        const auto& m = s.mission();
        switch (m.state()) {
          case snaked::v1::StatusReply::MissionState::RUNNING:
            out << "mission: running " << m.name() << " (" << FormatNumber(m.elapsed_s()) << " s)\n";
            break;
          case snaked::v1::StatusReply::MissionState::ABORTING:
            out << "mission: aborting " << m.name() << "\n";
            break;
          default:
            out << "mission: none" << (m.last_result().empty() ? "" : " (last: " + m.last_result() + ")") << "\n";
        }
      }
      if (!s.log_path().empty()) out << "log: " << s.log_path() << "\n";
      out << "command lease: " << LeaseText(s.lease()) << "\n";
      break;
    }
    case Reply::kModules: {
      out << "chain  index  serial            type          position_rad  temperature_c  faults\n";
      for (const auto& m : reply.modules().modules()) {
        std::string faults;
        for (const auto& f : m.faults()) faults += (faults.empty() ? "" : ",") + f;
        out << std::left << std::setw(7) << m.chain() << std::setw(7) << m.index() << std::setw(18) << m.serial()
            << std::setw(14) << m.type() << std::setw(14) << FormatNumber(m.position_rad()) << std::setw(15)
            << FormatNumber(m.temperature_c()) << (faults.empty() ? "-" : faults) << std::right << "\n";
      }
      break;
    }
    case Reply::kChain:
      for (const auto& c : reply.chain().chains()) {
        out << "chain " << c.name() << " (" << c.transport() << "), " << c.serials_size() << " modules, manifest "
            << (c.manifest_ok() ? "ok" : "NOT ok") << "\n";
        // The snake's index (the chains before this one's modules first), as `modules` shows.
        for (int i = 0; i < c.serials_size(); ++i) {
          out << "  " << c.first_module() + static_cast<uint32_t>(i) << "  " << c.serials(i) << "\n";
        }
        if (!c.gait().empty()) out << "  gait " << c.gait() << " " << SortedValues(c.gait_parameters()) << "\n";
      }
      if (reply.chain().chains_size() > 1) {
        out << (reply.chain().joins().empty() ? "the chains join into one snake in this order\n"
                                              : "the chains do NOT join in this order: " + reply.chain().joins() + "\n");
      }
      break;
    case Reply::kText:
      out << reply.text().text();
      if (reply.text().text().empty() || reply.text().text().back() != '\n') out << "\n";
      break;
    case Reply::kSample:
      out << reply.sample().seq() << " t=" << FormatNumber(reply.sample().time_s()) << " "
          << SortedValues(reply.sample().values()) << "\n";
      break;
    case Reply::kLease:
      out << "command lease: " << LeaseText(reply.lease().lease()) << "\n";
      break;
    case Reply::PAYLOAD_NOT_SET:
      out << "ok\n";
      break;
  }
}

// ---------------------------------------------------------------------------------------------

Connection::Connection(const std::string& socket_path) : path_(socket_path) {
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  if (socket_path.size() >= sizeof address.sun_path)
    throw CommandError(kExitUsage, "socket path '" + socket_path + "' is too long");
  std::memcpy(address.sun_path, socket_path.c_str(), socket_path.size() + 1);
  fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw CommandError(kExitFailure, std::string("socket: ") + std::strerror(errno));
  if (::connect(fd_, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0) {
    const int e = errno;
    ::close(fd_);
    fd_ = -1;
    const std::string why = "cannot connect to snaked at '" + socket_path + "': " + std::strerror(e);
    if (e == EACCES || e == EPERM)
      throw CommandError(kExitNoPerm, why + " (the socket admits root, the daemon's user and its group)");
    throw CommandError(kExitUnavailable,
                       why + " (every command but check needs a running snaked; --socket PATH names another socket)");
  }
}

Connection::~Connection() {
  if (fd_ >= 0) ::close(fd_);
}

void Connection::Send(const Request& request) {
  const std::string line = ToJsonLine(request);
  std::size_t sent = 0;
  while (sent < line.size()) {
    const ssize_t n = ::send(fd_, line.data() + sent, line.size() - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      throw CommandError(kExitUnavailable, "snaked closed the connection: " + std::string(std::strerror(errno)));
    sent += static_cast<std::size_t>(n);
  }
}

bool Connection::Receive(Reply* reply, std::string* line) {
  for (;;) {
    const auto newline = buffer_.find('\n');
    if (newline != std::string::npos) {
      std::string text = buffer_.substr(0, newline);
      buffer_.erase(0, newline + 1);
      std::string error;
      if (!ParseJsonLine(text, reply, &error))
        throw CommandError(kExitFailure, "snaked sent a line that is not a reply (" + error + "): " + text);
      if (line != nullptr) *line = std::move(text);
      return true;
    }
    char chunk[65536];
    const ssize_t n = ::recv(fd_, chunk, sizeof chunk, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && errno != ECONNRESET)
      throw CommandError(kExitUnavailable, std::string("reading from snaked: ") + std::strerror(errno));
    if (n <= 0) return false;
    buffer_.append(chunk, static_cast<std::size_t>(n));
  }
}

// ---------------------------------------------------------------------------------------------

namespace {

// Prints one reply as asked; returns its exit code.
int Show(const ClientOptions& options, const Reply& reply, const std::string& line, std::ostream& out,
         std::ostream& err) {
  if (options.json)
    out << line << "\n";
  else
    PrintReply(reply, out, err);
  if (options.json && !reply.ok() && !reply.error().diagnostics().empty()) err << reply.error().diagnostics();
  return ExitCode(reply);
}

int Exchange(const ClientOptions& options, Connection& connection, Request& request, uint32_t id, std::ostream& out,
             std::ostream& err) {
  request.set_id(id);
  request.set_client(options.name);
  connection.Send(request);
  Reply reply;
  std::string line;
  if (!connection.Receive(&reply, &line))
    throw CommandError(kExitUnavailable, "snaked closed the connection before replying");
  return Show(options, reply, line, out, err);
}

}  // namespace

int RunOneShot(const ClientOptions& options, Request request, std::ostream& out, std::ostream& err) {
  Connection connection(options.socket_path);
  return Exchange(options, connection, request, 1, out, err);
}

int RunWatch(const ClientOptions& options, Request request, std::ostream& out, std::ostream& err) {
  Connection connection(options.socket_path);
  request.set_id(1);
  request.set_client(options.name);
  connection.Send(request);
  const uint32_t count = request.watch().count();
  uint32_t received = 0;
  Reply reply;
  std::string line;
  while (connection.Receive(&reply, &line)) {
    const int code = Show(options, reply, line, out, err);
    out.flush();
    if (code != kExitOk) return code;
    ++received;
    if (reply.sample().last() || (count != 0 && received >= count)) return kExitOk;
  }
  err << "snakectl: snaked closed the watch\n";
  return kExitUnavailable;
}

int RunShell(const ClientOptions& options, std::istream& in, std::ostream& out, std::ostream& err,
             const std::string& prompt) {
  Connection connection(options.socket_path);
  uint32_t id = 0;
  int status = kExitOk;
  std::string line;
  for (;;) {
    if (!prompt.empty()) out << prompt << std::flush;
    if (!std::getline(in, line)) break;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos) continue;
    std::string text = line.substr(first);
    while (!text.empty() && (text.back() == '\r' || text.back() == ' ' || text.back() == '\t')) text.pop_back();
    if (text.rfind("//", 0) == 0) continue;
    Request request;
    if (text[0] == '.') {
      if (text == ".quit" || text == ".exit") break;
      if (text == ".help") {
        out << "each line is a mission-language statement (a mission of its own); the prompt's own:\n"
               "  .status  .lease  .lease acquire  .lease release  .help  .quit\n";
        continue;
      }
      if (text == ".status")
        request.mutable_status();
      else if (text == ".lease")
        request.mutable_lease();
      else if (text == ".lease acquire")
        request.mutable_lease()->set_action(snaked::v1::Lease::ACQUIRE);
      else if (text == ".lease release")
        request.mutable_lease()->set_action(snaked::v1::Lease::RELEASE);
      else {
        err << "snakectl: unknown prompt command '" << text << "' (.help lists them)\n";
        status = kExitUsage;
        continue;
      }
    } else {
      request.mutable_statement()->set_text(text);
    }
    const int code = Exchange(options, connection, request, ++id, out, err);
    if (code != kExitOk) status = code;
    out.flush();
  }
  return status;
}

std::string_view DaemonUsage() {
  return "usage: snakectl [--socket PATH] [--json] [--name NAME] COMMAND [ARGS]\n"
         "  status                       daemon state, chains, loop, estimator, mission, lease\n"
         "  modules [CHAIN]              the modules in physical order\n"
         "  chain [accept]               the chains, their order and gait; accept: save the chain\n"
         "                               as discovered as its manifest (then it may be armed)\n"
         "  gait NAME [P=VALUE ...]      start a gait (values with units: amplitude=0.6rad)\n"
         "  set P VALUE [over DURATION]  set a parameter of the running gait\n"
         "  stop | estop | abort         stop the gait / emergency stop / abort the mission\n"
         "                               (always accepted, lease or not)\n"
         "  clear [MODULE]               clear latched faults and the e-stop\n"
         "  run FILE                     check and run a mission\n"
         "  watch [--rate N] [--count N] [FIELD ...]    live telemetry, N samples/s (default 10)\n"
         "  log export TABLE [--since S] [--until S]    a telemetry-log table as CSV\n"
         "  lease [acquire|release]      the command lease (held while this connection lasts)\n"
         "  shell                        the prompt (also: no command): mission-language statements\n"
         "  --socket PATH   default $RUNTIME_DIRECTORY/snaked.sock, else ./snaked-run/snaked.sock\n"
         "  --json          print the daemon's JSON reply lines\n"
         "  --name NAME     client name for the lease (default user@host)\n"
         "exit codes: 0 ok, 1 other daemon-side error, 64 usage, 65 bad mission or statement,\n"
         "  66 no input file, 69 daemon unavailable, 75 another client holds the command lease,\n"
         "  77 permission denied\n";
}

}  // namespace snake::daemon::cli
