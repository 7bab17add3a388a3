#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "snake/protocol/framing.h"

// A property violated on fuzz input is a bug: print it and abort so libFuzzer saves the input.
#define FUZZ_CHECK(cond)                                                          \
  do {                                                                            \
    if (!(cond)) {                                                                \
      std::fprintf(stderr, "FUZZ_CHECK failed: %s (%s:%d)\n", #cond, __FILE__, __LINE__); \
      std::abort();                                                               \
    }                                                                             \
  } while (false)

// Feeds data[1..size) to a push parser in chunks of 1 + data[0] % 32 bytes, checking that every
// Consume() makes progress and stays in bounds; calls on_frame() for each complete frame.
template <typename Parser, typename OnFrame>
void FeedInChunks(Parser& parser, const uint8_t* data, size_t size, OnFrame on_frame) {
  using snake::protocol::FrameResult;
  if (size == 0) return;
  const size_t chunk = 1 + data[0] % 32;
  for (size_t pos = 1; pos < size;) {
    const size_t n = std::min(chunk, size - pos);
    const uint8_t* p = data + pos;
    const uint8_t* end = p + n;
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      FUZZ_CHECK(next > p && next <= end);
      p = next;
      if (result == FrameResult::kComplete) on_frame(parser.payload());
    }
    pos += n;
  }
  FUZZ_CHECK(parser.stats().bytes == size - 1);
}
