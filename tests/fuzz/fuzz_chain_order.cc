// OrderChain on arbitrary neighbour reports (what any module, or a bad actor on the network,
// can claim). Records of 11 bytes: serial (1 byte, from a small space so that duplicates and
// real links happen), type, proximal flags/serial/port, distal flags/serial/port, padding.
// Properties: never crashes; a complete order is a permutation of the reported serials in
// which every consecutive pair is linked distal-to-proximal by both or one side's report.
#include <cstddef>
#include <cstdint>
#include <set>
#include <vector>

#include "fuzz_check.h"
#include "snake/drivers/chain_order.h"

using snake::drivers::ModuleReport;
using snake::drivers::NeighborReport;
using snake::drivers::PortName;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<ModuleReport> reports;
  for (size_t pos = 0; pos + 8 <= size && reports.size() < 64; pos += 8) {
    const uint8_t* r = data + pos;
    ModuleReport m;
    m.serial = r[0] % 24;
    m.type = static_cast<uint8_t>(r[1] % 4);
    m.address = "m" + std::to_string(pos / 8);
    if (r[2] & 1) m.proximal = NeighborReport{r[3] % 24u, (r[4] & 1) ? PortName::kDistal : PortName::kProximal, (r[2] & 2) != 0};
    if (r[5] & 1) m.distal = NeighborReport{r[6] % 24u, (r[7] & 1) ? PortName::kDistal : PortName::kProximal, (r[5] & 2) != 0};
    reports.push_back(m);
  }
  const int expected = size > 0 ? data[size - 1] % 8 : 0;
  const snake::drivers::ChainOrder o = snake::drivers::OrderChain(reports, expected);
  (void)o.Summary();
  if (o.complete()) {
    std::set<uint32_t> reported, ordered(o.order.begin(), o.order.end());
    for (const ModuleReport& m : reports) reported.insert(m.serial);
    FUZZ_CHECK(ordered == reported);
    FUZZ_CHECK(o.order.size() == reports.size());
    FUZZ_CHECK(o.segments.size() == 1);
    for (size_t i = 0; i + 1 < o.order.size(); ++i) {
      bool linked = false;
      for (const ModuleReport& m : reports) {
        if (m.serial == o.order[i] && m.distal && m.distal->serial == o.order[i + 1]) linked = true;
        if (m.serial == o.order[i + 1] && m.proximal && m.proximal->serial == o.order[i]) linked = true;
      }
      FUZZ_CHECK(linked);
    }
  }
  return 0;
}
