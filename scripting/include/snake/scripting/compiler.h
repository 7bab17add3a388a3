#pragma once

#include <memory>
#include <vector>

#include "snake/scripting/diagnostics.h"
#include "snake/scripting/program.h"
#include "snake/scripting/schema.h"

namespace snake::scripting {

struct CompileOptions {
  /// The largest `repeat` count and `while ... max` cap a mission may ask for.
  int64_t max_loop_iterations = 1'000'000;
  /// A live command typed at the prompt: `require` and the header are not allowed.
  bool interactive = false;
};

struct CompileResult {
  std::unique_ptr<Program> program;  // null when there is any error
  std::vector<Diagnostic> diagnostics;  // every syntax error; or, when there is none, the checker's
};

/// Parses, checks and compiles a mission (the static checker: unknown names, wrong units,
/// wrong argument types, bad loop caps, unreachable code after abort/return/resume, handlers
/// and requires out of place). Never throws on any source; `snakectl check` and the daemon
/// both call it before anything moves.
CompileResult Compile(const SourceFile& file, const Schema& schema, const CompileOptions& options = {});

}  // namespace snake::scripting
