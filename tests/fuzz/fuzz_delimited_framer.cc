// The TCP delimiter: arbitrary bytes in arbitrary chunks; payloads stay within the limit and
// the parser always makes progress.
#include <cstddef>
#include <cstdint>

#include "fuzz_check.h"
#include "snake/protocol/framing.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  if (size == 0) return 0;
  const size_t chunk = 1 + data[0] % 32;
  DelimitedParser parser(512);
  size_t pos = 1;
  while (pos < size) {
    const size_t n = std::min(chunk, size - pos);
    const uint8_t* p = data + pos;
    const uint8_t* end = p + n;
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      FUZZ_CHECK(next > p && next <= end);
      p = next;
      if (result == FrameResult::kComplete) FUZZ_CHECK(parser.payload().size() <= 512);
    }
    pos += n;
  }
  FUZZ_CHECK(parser.stats().bytes == size - 1);
  return 0;
}
