// A test server for tests/tools/snakectl_cli_test.sh, not part of the product: the real
// CliServer with a scripted handler that answers like a small idle daemon. Statements and
// missions go through the real mission compiler (against the real schema), so bad input gets
// the parser's own diagnostics; nothing moves.
//   fake_cli_daemon --socket PATH      prints "ready" once listening; SIGTERM/SIGINT stop it
#include <csignal>
#include <cstring>
#include <iostream>
#include <string>

#include "snake/daemon/cli_protocol.h"
#include "snake/daemon/cli_server.h"
#include "snake/daemon/mission_schema.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/diagnostics.h"

namespace {

using snake::daemon::ClientInfo;
using snake::daemon::ErrorReply;
using snake::daemon::Reply;
using snake::daemon::Request;

class ScriptedHandler : public snake::daemon::CliHandler {
 public:
  Reply Handle(const Request& request, const ClientInfo& client) override {
    Reply reply;
    reply.set_ok(true);
    switch (request.command_case()) {
      case Request::kStatus: {
        auto* s = reply.mutable_status();
        s->set_state(state_);
        auto* c = s->add_chains();
        c->set_name("sim");
        c->set_transport("can-inproc");
        c->set_modules(16);
        c->set_expected_modules(16);
        c->set_gait(gait_);
        s->mutable_loop()->set_rate_hz(500);
        s->mutable_loop()->set_cycles(1000);
        s->mutable_estimator()->set_healthy(true);
        s->mutable_estimator()->set_filter("SSUKF");
        s->mutable_mission()->set_state(snaked::v1::StatusReply::MissionState::IDLE);
        s->set_log_path("snaked-state/log/telemetry.db");
        break;
      }
      case Request::kModules:
        for (uint32_t i = 0; i < 16; ++i) {
          auto* m = reply.mutable_modules()->add_modules();
          m->set_chain("sim");
          m->set_index(i);
          m->set_serial("SEA-" + std::to_string(1000 + i));
          m->set_type("sea-snake");
          m->set_temperature_c(35.0);
        }
        break;
      case Request::kChain: {
        auto* c = reply.mutable_chain()->add_chains();
        c->set_name("sim");
        c->set_transport("can-inproc");
        for (uint32_t i = 0; i < 16; ++i) c->add_serials("SEA-" + std::to_string(1000 + i));
        c->set_manifest_ok(true);
        break;
      }
      case Request::kGait: {
        if (!snake::daemon::GaitKindFromName(request.gait().name()))
          return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "unknown gait '" + request.gait().name() + "'");
        gait_ = request.gait().name();
        state_ = snaked::v1::STATE_MOVING;
        std::string text = "gait " + gait_ + " started for " + client.name;
        for (const auto& [k, v] : request.gait().parameters()) text += " " + k + "=" + std::to_string(v);
        reply.mutable_text()->set_text(text);
        break;
      }
      case Request::kSet:
        reply.mutable_text()->set_text("set " + request.set().parameter() + " = " +
                                       std::to_string(request.set().value()));
        break;
      case Request::kStop:
        state_ = snaked::v1::STATE_STOPPED;
        gait_.clear();
        reply.mutable_text()->set_text("stopped");
        break;
      case Request::kEstop:
        state_ = snaked::v1::STATE_ESTOP;
        gait_.clear();
        reply.mutable_text()->set_text("e-stop latched");
        break;
      case Request::kClearFaults:
        state_ = snaked::v1::STATE_IDLE;
        reply.mutable_text()->set_text("cleared");
        break;
      case Request::kAbort:
        return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, "no mission is running");
      case Request::kRun:
        return Compile(request.run().name().empty() ? "<mission>" : request.run().name(), request.run().text(), false,
                       "mission " + request.run().name() + " checked and started");
      case Request::kStatement:
        return Compile("<prompt>", request.statement().text(), true, "ok: " + request.statement().text());
      case Request::kLogExport:
        if (request.log_export().table() != "feedback")
          return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT,
                            "unknown table '" + request.log_export().table() + "' (tables: feedback)");
        reply.mutable_text()->set_text("time_s,module,position_rad\n0,1,0.1\n0.002,1,0.11\n");
        break;
      default:
        return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "not scripted");
    }
    return reply;
  }

  bool WatchSample(const snaked::v1::Watch& watch, const ClientInfo&, snaked::v1::WatchSample* sample,
                   snaked::v1::Error* error) override {
    time_s_ += 0.1;
    sample->set_time_s(time_s_);
    if (watch.fields().empty()) {
      (*sample->mutable_values())["gait.amplitude"] = 0.6;
      return true;
    }
    for (const auto& f : watch.fields()) {
      if (f != "gait.amplitude" && f != "chain.count") {
        error->set_code(snaked::v1::ERROR_INVALID_ARGUMENT);
        error->set_message("unknown telemetry field '" + f + "'");
        return false;
      }
      (*sample->mutable_values())[f] = f == "chain.count" ? 16.0 : 0.6;
    }
    return true;
  }

 private:
  Reply Compile(const std::string& name, const std::string& text, bool interactive, const std::string& ok_text) {
    const snake::scripting::SourceFile file{name, text};
    snake::scripting::CompileOptions options;
    options.interactive = interactive;
    const auto result = snake::scripting::Compile(file, schema_, options);
    if (!result.diagnostics.empty()) {
      const std::size_t n = result.diagnostics.size();
      return ErrorReply(0, snaked::v1::ERROR_BAD_MISSION,
                        name + ": " + std::to_string(n) + (n == 1 ? " error" : " errors"),
                        snake::scripting::Format(file, result.diagnostics));
    }
    Reply reply;
    reply.set_ok(true);
    reply.mutable_text()->set_text(ok_text);
    return reply;
  }

  snake::scripting::Schema schema_ = snake::daemon::MissionSchema();
  snaked::v1::DaemonState state_ = snaked::v1::STATE_IDLE;
  std::string gait_;
  double time_s_ = 0.0;
};

}  // namespace

int main(int argc, char** argv) {
  std::string socket_path;
  for (int i = 1; i + 1 < argc; ++i)
    if (std::strcmp(argv[i], "--socket") == 0) socket_path = argv[i + 1];
  if (socket_path.empty()) {
    std::cerr << "usage: fake_cli_daemon --socket PATH\n";
    return 64;
  }
  // Block the stop signals before the server's thread starts, then wait for one here.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

  ScriptedHandler handler;
  snake::daemon::CliServerOptions options;
  options.socket_path = socket_path;
  options.group = "";
  options.log = [](std::string_view line) { std::cerr << "fake_cli_daemon: " << line << "\n"; };
  snake::daemon::CliServer server(options, handler);
  try {
    server.Start();
  } catch (const std::exception& e) {
    std::cerr << "fake_cli_daemon: " << e.what() << "\n";
    return 1;
  }
  std::cout << "ready" << std::endl;
  int signal = 0;
  sigwait(&stop_signals, &signal);
  server.Stop();
  return 0;
}
