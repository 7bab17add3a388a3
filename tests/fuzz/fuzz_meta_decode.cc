// The protobuf decode path: decode + validate arbitrary bytes; whatever decodes cleanly must
// re-encode, decode again and re-encode to the same bytes. (Bytes, not MessageDifferencer:
// NaN, "not commanded", never compares equal to itself.)
#include <cstddef>
#include <cstdint>
#include <vector>

#include <algorithm>

#include "fuzz_check.h"
#include "snake/protocol/meta_codec.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace snake::protocol;
  static snake::v1::MetaMessage message;  // reused, as on the cyclic path
  const MetaResult r = DecodeMeta({data, size}, &message);
  if (!r.ok()) return 0;
  std::vector<uint8_t> out(kMaxMetaBytes + 64);
  const MetaResult e = EncodeMeta(message, out, kMaxMetaBytes + 64);
  FUZZ_CHECK(e.ok());
  snake::v1::MetaMessage again;
  FUZZ_CHECK(DecodeMeta({out.data(), e.size}, &again, kMaxMetaBytes + 64).ok());
  std::vector<uint8_t> out2(kMaxMetaBytes + 64);
  const MetaResult e2 = EncodeMeta(again, out2, kMaxMetaBytes + 64);
  FUZZ_CHECK(e2.ok() && e2.size == e.size);
  FUZZ_CHECK(std::equal(out.begin(), out.begin() + static_cast<ptrdiff_t>(e.size), out2.begin()));
  (void)FormatMetaText(message);
  return 0;
}
