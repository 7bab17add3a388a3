#pragma once

#include <cstdlib>
#include <string>

#include <gtest/gtest.h>

#include "snake/drivers/socketcan_bus.h"

// Tests of label vcan need a real SocketCAN interface. Run by hand on a kernel without one,
// they skip with the reason; run by the vcan suite (tests/vcan/run sets SNAKE_REQUIRE_VCAN=1),
// a missing interface is a failure, so the suite cannot pass by skipping.
namespace snake::testing {

/// $var, or `fallback` when unset or empty.
inline std::string VcanInterface(const char* var, const char* fallback) {
  const char* v = std::getenv(var);
  return v != nullptr && *v != '\0' ? v : fallback;
}

inline bool VcanRequired() {
  const char* v = std::getenv("SNAKE_REQUIRE_VCAN");
  return v != nullptr && std::string(v) == "1";
}

}  // namespace snake::testing

#define SNAKE_REQUIRE_VCAN_INTERFACE(name)                                                      \
  do {                                                                                          \
    std::string snake_vcan_why_;                                                                \
    if (!::snake::drivers::SocketCanBus::InterfaceExists(name, &snake_vcan_why_)) {             \
      if (::snake::testing::VcanRequired()) FAIL() << "SNAKE_REQUIRE_VCAN=1: " << snake_vcan_why_; \
      GTEST_SKIP() << "skipped: " << snake_vcan_why_;                                           \
    }                                                                                           \
  } while (0)
