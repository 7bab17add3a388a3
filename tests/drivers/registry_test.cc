#include "snake/drivers/registry.h"

#include <cstdio>
#include <fstream>
#include <random>

#include <gtest/gtest.h>

namespace snake::drivers {
namespace {

// Records of a chain wired head to tail in the order of `serials`.
// `typed`: head and tail types at the ends; false: all body modules, so that a module keeps its
// identity wherever it is plugged in.
std::vector<ModuleRecord> Chain(const std::vector<uint32_t>& serials, bool typed = true) {
  std::vector<ModuleRecord> out(serials.size());
  for (size_t i = 0; i < serials.size(); ++i) {
    ModuleRecord& r = out[i];
    r.identity.serial = serials[i];
    r.identity.mac = 0x0200000000ull + serials[i];
    r.identity.vendor_id = 0x53454153;
    r.identity.product_code = 1;
    r.identity.type = !typed ? 2 : (i == 0 ? 1 : (i + 1 == serials.size() ? 3 : 2));
    r.address.ipv4 = 0x7f00000a + static_cast<uint32_t>(i);
    r.address_text = "127.0.0." + std::to_string(10 + i) + ":7100";
    r.boot_count = 1;
    r.last_seen_ns = 1000;
    if (i > 0) r.proximal = NeighborReport{serials[i - 1], PortName::kDistal, false};
    if (i + 1 < serials.size()) r.distal = NeighborReport{serials[i + 1], PortName::kProximal, false};
  }
  return out;
}

Registry Numbered(const std::vector<uint32_t>& serials, bool typed = true) {
  Registry reg;
  for (const ModuleRecord& r : Chain(serials, typed)) EXPECT_FALSE(reg.Update(r).has_value());
  EXPECT_TRUE(reg.Number(static_cast<int>(serials.size())).complete());
  return reg;
}

std::string TempPath(const std::string& name) { return ::testing::TempDir() + name + std::to_string(::getpid()); }

TEST(RegistryTest, NumbersInPhysicalOrderWhateverTheDiscoveryOrder) {
  const std::vector<uint32_t> wiring = {0x30, 0x10, 0x50, 0x20};
  auto records = Chain(wiring);
  std::mt19937 rng(4);
  std::shuffle(records.begin(), records.end(), rng);
  Registry reg;
  for (const auto& r : records) reg.Update(r);
  const ChainOrder o = reg.Number(4);
  ASSERT_TRUE(o.complete()) << o.Summary();
  const auto ordered = reg.Ordered();
  ASSERT_EQ(ordered.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(ordered[i]->identity.serial, wiring[i]);
    EXPECT_EQ(ordered[i]->chain_index, static_cast<int>(i));
  }
}

TEST(RegistryTest, UpdateReportsMovesIdentityChangesRebootsAndRejoins) {
  Registry reg = Numbered({1, 2, 3});
  ModuleRecord r = *reg.Find(2);
  r.address_text = "127.0.0.99:7100";
  auto p = reg.Update(r);
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(*p, "module 00000002 moved from 127.0.0.11:7100 to 127.0.0.99:7100");
  EXPECT_EQ(reg.Find(2)->chain_index, 1);  // an update never renumbers

  r.identity.mac ^= 1;
  p = reg.Update(r);
  ASSERT_TRUE(p.has_value());
  EXPECT_NE(p->find("came back with another identity"), std::string::npos);

  r = *reg.Find(3);
  r.boot_count = 2;
  p = reg.Update(r);
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(*p, "module 00000003 rebooted (boot count 1 -> 2)");

  EXPECT_EQ(reg.MarkStale(500), std::vector<uint32_t>{});
  EXPECT_EQ(reg.MarkStale(2000), (std::vector<uint32_t>{1, 2, 3}));
  EXPECT_TRUE(reg.Find(1)->stale);
  r = *reg.Find(1);
  r.last_seen_ns = 3000;
  p = reg.Update(r);
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(*p, "module 00000001 (127.0.0.10:7100) rejoined");
  EXPECT_FALSE(reg.Find(1)->stale);
}

TEST(RegistryTest, ArmedChainIsNeverRenumbered) {
  Registry reg = Numbered({1, 2, 3, 4});
  reg.Arm();
  // Modules 2 and 3 swapped places while armed (a re-plug): the order changes, indices do not.
  for (const ModuleRecord& r : Chain({1, 3, 2, 4})) reg.Update(r);
  const ChainOrder o = reg.Number(4);
  EXPECT_FALSE(o.complete());
  EXPECT_NE(o.Summary().find("chain is armed: module 00000003 would move from index 2 to 1; renumbering refused"),
            std::string::npos)
      << o.Summary();
  EXPECT_EQ(reg.Find(2)->chain_index, 1);
  EXPECT_EQ(reg.Find(3)->chain_index, 2);
  // Disarmed, the same reports renumber.
  reg.Disarm();
  ASSERT_TRUE(reg.Number(4).complete());
  EXPECT_EQ(reg.Find(3)->chain_index, 1);
}

TEST(RegistryTest, ManifestRoundTripsAndReportsEveryDifference) {
  Registry reg = Numbered({0xa1, 0xb2, 0xc3, 0xd4}, false);
  const std::string path = TempPath("manifest");
  Registry::SaveManifest(reg.ToManifest("main", "udp"), path);
  const v1::Manifest m = Registry::LoadManifest(path);
  EXPECT_EQ(m.chain(), "main");
  ASSERT_EQ(m.module_size(), 4);
  EXPECT_EQ(m.module(2).serial(), 0xc3u);
  EXPECT_TRUE(reg.Compare(m).matches()) << reg.Compare(m).Summary();

  // Another chain: 0xb2 replaced by 0xe5, 0xc3 and 0xd4 swapped.
  Registry other = Numbered({0xa1, 0xe5, 0xd4, 0xc3}, false);
  const ManifestDiff d = other.Compare(m);
  EXPECT_FALSE(d.matches());
  const std::string s = d.Summary();
  EXPECT_NE(s.find("new module 000000e5 at index 1 (127.0.0.11:7100) is not in the manifest"), std::string::npos) << s;
  EXPECT_NE(s.find("module 000000d4 moved from index 3 to 2"), std::string::npos) << s;
  EXPECT_NE(s.find("module 000000c3 moved from index 2 to 3"), std::string::npos) << s;
  EXPECT_NE(s.find("module 000000b2 (manifest index 1) is missing"), std::string::npos) << s;
  EXPECT_EQ(d.items.size(), 4u);
  std::remove(path.c_str());
}

TEST(RegistryTest, BadManifestsAreRejectedWithFileLineAndColumn) {
  const std::string path = TempPath("bad-manifest");
  const auto load_error = [&](const std::string& text) {
    std::ofstream(path) << text;
    try {
      Registry::LoadManifest(path);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(load_error("version: 1\nmodule { index: 0 serial: }\n"),
            path + ":2:27: Expected integer, got: }");
  EXPECT_EQ(load_error("version: 2\n"), path + ": version: 2 is not 1");
  EXPECT_EQ(load_error("version: 1\nmodule { index: 0 serial: 5 }\nmodule { index: 1 serial: 5 }\n"),
            path + ": module[1]: serial 00000005 appears twice");
  EXPECT_EQ(load_error("version: 1\nmodule { index: 0 serial: 5 }\nmodule { index: 0 serial: 6 }\n"),
            path + ": module[1]: index 0 appears twice");
  std::remove(path.c_str());
  EXPECT_THROW(Registry::LoadManifest(path), std::invalid_argument);
}

}  // namespace
}  // namespace snake::drivers

namespace snake::drivers {
namespace {

TEST(ManifestCheckTest, CreatedThenMatchesThenDiffersUntilAccepted) {
  const std::string path = TempPath("gate");
  std::remove(path.c_str());
  Registry reg = Numbered({7, 8, 9}, false);
  ManifestCheck c = CheckManifest(reg, path, "main", "udp");
  EXPECT_EQ(c.status, ManifestCheck::Status::kCreated) << c.message;
  EXPECT_TRUE(c.may_arm());
  c = CheckManifest(reg, path, "main", "udp");
  EXPECT_EQ(c.status, ManifestCheck::Status::kMatches) << c.message;

  Registry swapped = Numbered({7, 9, 8}, false);
  c = CheckManifest(swapped, path, "main", "udp");
  EXPECT_EQ(c.status, ManifestCheck::Status::kDiffers);
  EXPECT_FALSE(c.may_arm());
  EXPECT_NE(c.message.find("2 difference(s)"), std::string::npos) << c.message;
  // Checking again changes nothing: differences are never accepted implicitly.
  EXPECT_EQ(CheckManifest(swapped, path, "main", "udp").status, ManifestCheck::Status::kDiffers);
  AcceptManifest(swapped, path, "main", "udp");
  EXPECT_EQ(CheckManifest(swapped, path, "main", "udp").status, ManifestCheck::Status::kMatches);
  EXPECT_EQ(CheckManifest(Registry{}, path, "main", "udp").status, ManifestCheck::Status::kIncomplete);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace snake::drivers
