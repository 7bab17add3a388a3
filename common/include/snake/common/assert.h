#pragma once

#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

/// Broken invariant: abort, in every build type (Drake's DRAKE_DEMAND). For conditions that can
/// only be false through a programming error, never for bad input.
#define SNAKE_DEMAND(condition)                                                            \
  do {                                                                                     \
    if (!(condition)) {                                                                    \
      std::fprintf(stderr, "%s:%d: SNAKE_DEMAND(%s) failed\n", __FILE__, __LINE__, #condition); \
      std::abort();                                                                        \
    }                                                                                      \
  } while (false)

namespace snake {

/// Setup, configuration and CLI code reports bad input by throwing with context.
[[noreturn]] inline void ThrowInvalidArgument(const std::string& what) {
  throw std::invalid_argument(what);
}

/// Throws std::invalid_argument(message) when `condition` is false.
inline void ThrowUnless(bool condition, const std::string& message) {
  if (!condition) ThrowInvalidArgument(message);
}

}  // namespace snake
