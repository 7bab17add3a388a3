// COBS: decode never overruns; encode then decode is the identity.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fuzz_check.h"
#include "snake/protocol/framing.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  std::vector<uint8_t> decoded(size);
  const ptrdiff_t n = CobsDecode({data, size}, decoded);
  FUZZ_CHECK(n <= static_cast<ptrdiff_t>(size));
  std::vector<uint8_t> encoded(CobsMaxEncodedSize(size));
  const size_t e = CobsEncode({data, size}, encoded);
  FUZZ_CHECK(e > 0 && e <= encoded.size());
  for (size_t i = 0; i < e; ++i) FUZZ_CHECK(encoded[i] != 0);
  std::vector<uint8_t> back(size);
  FUZZ_CHECK(CobsDecode({encoded.data(), e}, back) == static_cast<ptrdiff_t>(size));
  FUZZ_CHECK(std::equal(back.begin(), back.end(), data, data + size));
  return 0;
}
