// The drivers' text parsers: address ranges (discovery configuration) and chain manifests.
// data[0] picks the parser; the rest is the text. A parser either returns a value that meets
// its documented bounds or throws std::invalid_argument; nothing else.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "fuzz_check.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/registry.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  if (data[0] % 2 == 0) {
    try {
      const snake::drivers::AddressRange r = snake::drivers::ParseAddressRange(text);
      FUZZ_CHECK(r.last_ipv4 >= r.first_ipv4);
      FUZZ_CHECK(r.last_ipv4 - r.first_ipv4 < 4096);
    } catch (const std::invalid_argument& e) {
      FUZZ_CHECK(std::string(e.what()).rfind("address '", 0) == 0);
    }
  } else {
    try {
      const auto m = snake::drivers::Registry::ParseManifest(text, "fuzz");
      // Serials and indices are unique in any manifest that parses.
      for (int i = 0; i < m.module_size(); ++i) {
        for (int j = i + 1; j < m.module_size(); ++j) {
          FUZZ_CHECK(m.module(i).serial() != m.module(j).serial());
          FUZZ_CHECK(m.module(i).index() != m.module(j).index());
        }
      }
    } catch (const std::invalid_argument& e) {
      FUZZ_CHECK(std::string(e.what()).rfind("fuzz", 0) == 0);
    }
  }
  return 0;
}
