#include "snake/daemon/lease.h"

#include <ctime>
#include <utility>

#include "snake/scripting/parser.h"

namespace snake::daemon {

bool StatementMoves(std::string_view text) {
  using scripting::TokenKind;
  scripting::Lexer lexer(text);
  // Bounded: the lexer makes progress on every token; the cap only guards a bug.
  for (std::size_t i = 0; i <= text.size() + 1; ++i) {
    const scripting::Token token = lexer.Next();
    switch (token.kind) {
      case TokenKind::kGait:
      case TokenKind::kSet:
      case TokenKind::kCompliance:
      case TokenKind::kMotion:
      case TokenKind::kHold:
      case TokenKind::kRelease:
      case TokenKind::kGains:
      case TokenKind::kLifetime:
        return true;
      case TokenKind::kEof:
        return false;
      default:
        break;
    }
  }
  return true;  // not reached; a lexer that never ends is treated as moving
}

CommandClass Classify(const snaked::v1::Request& request) {
  using R = snaked::v1::Request;
  switch (request.command_case()) {
    case R::kChain:
      return request.chain().accept() ? CommandClass::kMotion : CommandClass::kRead;
    case R::kStatus:
    case R::kModules:
    case R::kWatch:
    case R::kLogExport:
      return CommandClass::kRead;
    case R::kGait:
    case R::kSet:
    case R::kRun:
    case R::kClearFaults:
      return CommandClass::kMotion;
    case R::kStatement:
      return StatementMoves(request.statement().text()) ? CommandClass::kMotion : CommandClass::kRead;
    case R::kStop:
    case R::kEstop:
    case R::kAbort:
      return CommandClass::kSafety;
    case R::kLease:
      return CommandClass::kLease;
    case R::COMMAND_NOT_SET:
      break;
  }
  return CommandClass::kNone;
}

std::string FormatUtc(std::chrono::system_clock::time_point t) {
  const std::time_t seconds = std::chrono::system_clock::to_time_t(t);
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char buffer[32];
  const std::size_t n = std::strftime(buffer, sizeof buffer, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return std::string(buffer, n);
}

LeaseManager::LeaseManager(Clock clock) : clock_(std::move(clock)) {}

LeaseManager::Decision LeaseManager::Authorize(CommandClass c, const ClientInfo& client) {
  if (c != CommandClass::kMotion) return {.allowed = true, .acquired = false, .reason = {}};
  return Acquire(client);
}

LeaseManager::Decision LeaseManager::Acquire(const ClientInfo& client) {
  std::lock_guard lock(mutex_);
  if (holder_ && holder_->connection_id == client.connection_id)
    return {.allowed = true, .acquired = false, .reason = {}};
  if (holder_) return {.allowed = false, .acquired = false, .reason = RefusalText(*holder_)};
  holder_ = Holder{.connection_id = client.connection_id,
                   .name = client.name,
                   .pid = client.pid,
                   .uid = client.uid,
                   .since = clock_()};
  return {.allowed = true, .acquired = true, .reason = {}};
}

bool LeaseManager::Release(uint64_t connection_id) {
  std::lock_guard lock(mutex_);
  if (!holder_ || holder_->connection_id != connection_id) return false;
  holder_.reset();
  return true;
}

bool LeaseManager::Disconnected(uint64_t connection_id) { return Release(connection_id); }

std::optional<LeaseManager::Holder> LeaseManager::holder() const {
  std::lock_guard lock(mutex_);
  return holder_;
}

snaked::v1::LeaseInfo LeaseManager::Info(uint64_t asking_connection) const {
  snaked::v1::LeaseInfo info;
  std::lock_guard lock(mutex_);
  if (!holder_) return info;
  info.set_held(true);
  info.set_holder(holder_->name);
  info.set_pid(static_cast<int32_t>(holder_->pid));
  info.set_uid(static_cast<uint32_t>(holder_->uid));
  info.set_since(FormatUtc(holder_->since));
  info.set_yours(holder_->connection_id == asking_connection);
  return info;
}

std::string LeaseManager::RefusalText(const Holder& holder) {
  std::string text = "command lease held by ";
  text += holder.name;
  text += " (pid ";
  text += std::to_string(holder.pid);
  text += ", uid ";
  text += std::to_string(holder.uid);
  text += ") since ";
  text += FormatUtc(holder.since);
  return text;
}

}  // namespace snake::daemon
