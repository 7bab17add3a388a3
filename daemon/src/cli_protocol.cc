#include "snake/daemon/cli_protocol.h"

#include <google/protobuf/util/json_util.h>

#include <utility>

namespace snake::daemon {

std::string ToJsonLine(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = false;
  options.always_print_primitive_fields = false;
  options.preserve_proto_field_names = false;
  std::string out;
  const auto status = google::protobuf::util::MessageToJsonString(message, &out, options);
  if (!status.ok()) {
    // Only a message with invalid UTF-8 in a string can fail to print; say so in valid JSON.
    Reply reply;
    reply.mutable_error()->set_code(snaked::v1::ERROR_INTERNAL);
    reply.mutable_error()->set_message("reply could not be printed as JSON (invalid UTF-8 in a string?)");
    out.clear();
    (void)google::protobuf::util::MessageToJsonString(reply, &out, options);
  }
  out += '\n';
  return out;
}

bool ParseJsonLine(std::string_view line, google::protobuf::Message* message, std::string* error) {
  if (!line.empty() && line.back() == '\n') line.remove_suffix(1);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  message->Clear();
  if (line.find_first_not_of(" \t") == std::string_view::npos) {
    *error = "empty line: expected one JSON object";
    return false;
  }
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = google::protobuf::util::JsonStringToMessage(
      google::protobuf::StringPiece(line.data(), line.size()), message, options);
  if (status.ok()) return true;
  std::string reason(status.message().data(), status.message().size());
  // protobuf's messages may span lines (the text and a caret); a reply's message is one line.
  for (char& c : reason)
    if (c == '\n') c = ' ';
  while (!reason.empty() && reason.back() == ' ') reason.pop_back();
  *error = std::move(reason);
  message->Clear();
  return false;
}

uint32_t RecoverRequestId(std::string_view line) {
  if (!line.empty() && line.back() == '\n') line.remove_suffix(1);
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = true;
  Request request;
  const auto status = google::protobuf::util::JsonStringToMessage(
      google::protobuf::StringPiece(line.data(), line.size()), &request, options);
  return status.ok() ? request.id() : 0;
}

Reply ErrorReply(uint32_t id, snaked::v1::ErrorCode code, std::string message, std::string diagnostics) {
  Reply reply;
  reply.set_id(id);
  reply.set_ok(false);
  reply.mutable_error()->set_code(code);
  reply.mutable_error()->set_message(std::move(message));
  if (!diagnostics.empty()) reply.mutable_error()->set_diagnostics(std::move(diagnostics));
  return reply;
}

std::string_view CommandName(const Request& request) {
  switch (request.command_case()) {
    case Request::kStatus:
      return "status";
    case Request::kModules:
      return "modules";
    case Request::kChain:
      return "chain";
    case Request::kGait:
      return "gait";
    case Request::kSet:
      return "set";
    case Request::kStop:
      return "stop";
    case Request::kEstop:
      return "estop";
    case Request::kClearFaults:
      return "clear";
    case Request::kRun:
      return "run";
    case Request::kAbort:
      return "abort";
    case Request::kStatement:
      return "statement";
    case Request::kWatch:
      return "watch";
    case Request::kLogExport:
      return "log export";
    case Request::kLease:
      return "lease";
    case Request::COMMAND_NOT_SET:
      break;
  }
  return "none";
}

}  // namespace snake::daemon
