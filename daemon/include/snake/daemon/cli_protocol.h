#pragma once

#include <string>
#include <string_view>

#include "snaked/v1/cli.pb.h"

// The CLI socket's wire format (daemon/CLI.md): one JSON object per line, protobuf's canonical
// JSON mapping of snaked.v1.Request and snaked.v1.Reply (daemon/proto/snaked/v1/cli.proto),
// produced and parsed by protobuf's own util::MessageToJsonString / JsonStringToMessage, so
// the JSON needs no other library. Setup-free; never throws.
namespace snake::daemon {

using snaked::v1::Reply;
using snaked::v1::Request;

/// One message as a JSON line: compact, lowerCamelCase names, default values omitted,
/// ended by '\n'.
std::string ToJsonLine(const google::protobuf::Message& message);

/// Parses one line (a trailing "\n" or "\r\n" is allowed) into `message` (cleared first).
/// Unknown fields are errors. On failure returns false and sets *error to a one-line reason
/// (protobuf's parser message, e.g. "malformed request: Unexpected token.\n{\"id\": }\n ^").
bool ParseJsonLine(std::string_view line, google::protobuf::Message* message, std::string* error);

/// The id of a request line that ParseJsonLine refused, when the line is JSON a lenient parse
/// (unknown fields ignored) can read; 0 otherwise. The error reply then names the request.
uint32_t RecoverRequestId(std::string_view line);

/// A reply with ok = false and the error set.
Reply ErrorReply(uint32_t id, snaked::v1::ErrorCode code, std::string message, std::string diagnostics = {});

/// "status", "gait", "log_export", ... ("none" when no command is set): for logs and messages.
std::string_view CommandName(const Request& request);

}  // namespace snake::daemon
