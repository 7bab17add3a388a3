// COBS/CRC serial framing: arbitrary bytes in arbitrary chunks. Every delivered payload is
// within the limit and re-frames to bytes that parse back to the same payload.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "fuzz_check.h"
#include "snake/protocol/framing.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  SerialFrameParser parser(256);
  FeedInChunks(parser, data, size, [](std::span<const uint8_t> payload) {
    FUZZ_CHECK(payload.size() <= 256);
    std::vector<uint8_t> frame(SerialFrameMaxSize(payload.size()));
    frame.resize(EncodeSerialFrame(payload, frame));
    SerialFrameParser check(256);
    FUZZ_CHECK(check.Consume(frame.data(), frame.data() + frame.size()).first ==
               FrameResult::kComplete);
    FUZZ_CHECK(std::equal(payload.begin(), payload.end(), check.payload().begin(),
                          check.payload().end()));
  });
  return 0;
}
