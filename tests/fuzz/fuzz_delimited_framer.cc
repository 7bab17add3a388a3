// The TCP delimiter: arbitrary bytes in arbitrary chunks; payloads stay within the limit and
// the parser always makes progress.
#include <cstddef>
#include <cstdint>
#include <span>

#include "fuzz_check.h"
#include "snake/protocol/framing.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  DelimitedParser parser(512);
  FeedInChunks(parser, data, size,
               [](std::span<const uint8_t> payload) { FUZZ_CHECK(payload.size() <= 512); });
  return 0;
}
