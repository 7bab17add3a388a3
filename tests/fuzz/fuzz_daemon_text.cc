// The daemon's text parsers: the configuration (protobuf text format plus the semantic checks),
// the CLI's JSON lines, candump -l lines, socket modes and snakectl's quantities. data[0] picks
// the parser; the rest is the text. Each either returns a value within its documented bounds or
// reports the problem in its documented way (std::invalid_argument, false with a reason, a
// result with ok = false); nothing else escapes.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "fuzz_check.h"
#include "snake/daemon/candump_log.h"
#include "snake/daemon/cli_client.h"
#include "snake/daemon/cli_protocol.h"
#include "snake/daemon/cli_server.h"
#include "snake/daemon/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  switch (data[0] % 5) {
    case 0: {
      snake::daemon::ConfigEnvironment env;
      try {
        const snake::daemon::DaemonConfig c = snake::daemon::ParseConfig(text, "fuzz.conf", env);
        // A configuration that parses is complete and within its ranges.
        FUZZ_CHECK(c.chains_size() >= 1);
        FUZZ_CHECK(c.control().rate_hz() >= 100 && c.control().rate_hz() <= 1000);
        FUZZ_CHECK(c.estimator().rate_divider() >= 1 && c.estimator().rate_divider() <= 100);
        for (const auto& ch : c.chains()) FUZZ_CHECK(ch.expected_modules() >= 1 && ch.expected_modules() <= 64);
      } catch (const std::invalid_argument& e) {
        FUZZ_CHECK(std::string(e.what()).rfind("fuzz.conf", 0) == 0);
      }
      break;
    }
    case 1: {
      snaked::v1::Request r;
      std::string error;
      if (!snake::daemon::ParseJsonLine(text, &r, &error)) FUZZ_CHECK(!error.empty());
      (void)snake::daemon::RecoverRequestId(text);
      break;
    }
    case 2: {
      const snake::daemon::CandumpParse p = snake::daemon::ParseCandumpLine(text);
      if (p.ok) {
        FUZZ_CHECK(p.frame.len <= 8);
        FUZZ_CHECK(p.frame.extended ? p.frame.id <= 0x1fffffffu : p.frame.id <= 0x7ffu);
        // What parses formats back to a line that parses to the same frame.
        const snake::daemon::CandumpParse q =
            snake::daemon::ParseCandumpLine(snake::daemon::FormatCandumpLine(p.frame, p.interface));
        FUZZ_CHECK(q.ok && q.frame.id == p.frame.id && q.frame.len == p.frame.len && q.frame.data == p.frame.data);
      } else {
        FUZZ_CHECK(!p.error.empty());
      }
      break;
    }
    case 3:
      try {
        const mode_t m = snake::daemon::ParseSocketMode(text);
        FUZZ_CHECK(m <= 07777);
      } catch (const std::invalid_argument&) {
      }
      break;
    case 4: {
      std::string error;
      const auto q = snake::daemon::cli::ParseQuantity(text, &error);
      if (!q) FUZZ_CHECK(!error.empty());
      break;
    }
  }
  return 0;
}
