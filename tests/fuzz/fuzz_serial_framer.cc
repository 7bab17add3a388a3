// COBS/CRC serial framing: arbitrary bytes in arbitrary chunks. Every delivered payload is
// within the limit and re-frames to bytes that parse back to the same payload.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fuzz_check.h"
#include "snake/protocol/framing.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  if (size == 0) return 0;
  const size_t chunk = 1 + data[0] % 32;  // first byte picks the chunking
  SerialFrameParser parser(256);
  size_t pos = 1;
  while (pos < size) {
    const size_t n = std::min(chunk, size - pos);
    const uint8_t* p = data + pos;
    const uint8_t* end = p + n;
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      FUZZ_CHECK(next > p && next <= end);
      p = next;
      if (result == FrameResult::kComplete) {
        const auto payload = parser.payload();
        FUZZ_CHECK(payload.size() <= 256);
        std::vector<uint8_t> frame(SerialFrameMaxSize(payload.size()));
        frame.resize(EncodeSerialFrame(payload, frame));
        SerialFrameParser check(256);
        FUZZ_CHECK(check.Consume(frame.data(), frame.data() + frame.size()).first ==
                   FrameResult::kComplete);
        FUZZ_CHECK(std::equal(payload.begin(), payload.end(), check.payload().begin(),
                              check.payload().end()));
      }
    }
    pos += n;
  }
  FUZZ_CHECK(parser.stats().bytes == size - 1);
  return 0;
}
