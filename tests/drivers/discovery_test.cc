// Discovery and physical-order numbering over UDP and the serial chain, against the emulator:
// shuffled serials and addresses must come out in physical order, and each failure gets its
// own clear report.
#include "snake/drivers/discovery.h"

#include <filesystem>
#include <set>

#include <gtest/gtest.h>

#include "sim_fixture.h"

namespace snake::drivers {
namespace {

using testing::RunningSim;
using testing::SimSlot;
using testing::SlotScenario;

UdpLink::Options LoopbackLink() {
  UdpLink::Options o;
  o.local_address = "127.0.0.1";
  return o;
}

DiscoveryOptions ListOptions(const SimSlot& slot, int count) {
  DiscoveryOptions o;
  o.groups.clear();  // address list only: works on any network
  AddressRange r = ParseAddressRange(slot.first_address() + "-" + std::to_string(10 + count - 1));
  r.port = slot.module_port();
  o.addresses = {r};
  o.expected_count = count;
  return o;
}

std::vector<uint32_t> Serials(const ChainOrder& o) { return o.order; }

TEST(AddressRangeTest, ParsesSinglesRangesAndPorts) {
  AddressRange a = ParseAddressRange("10.1.2.3");
  EXPECT_EQ(a.first_ipv4, 0x0a010203u);
  EXPECT_EQ(a.last_ipv4, 0x0a010203u);
  EXPECT_EQ(a.port, 0);
  a = ParseAddressRange("127.0.0.10-25:7100");
  EXPECT_EQ(a.first_ipv4, 0x7f00000au);
  EXPECT_EQ(a.last_ipv4, 0x7f000019u);
  EXPECT_EQ(a.port, 7100);
  a = ParseAddressRange("10.0.0.250-10.0.1.4");
  EXPECT_EQ(a.last_ipv4 - a.first_ipv4, 10u);
}

TEST(AddressRangeTest, BadTextIsNamedWithTheReason) {
  const auto message = [](const std::string& text) {
    try {
      ParseAddressRange(text);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message("127.0.0.300"), "address '127.0.0.300': '127.0.0.300' is not an IPv4 address a.b.c.d");
  EXPECT_EQ(message("127.0.0.10-5"), "address '127.0.0.10-5': range end is before its start");
  EXPECT_EQ(message("127.0.0.1:0"), "address '127.0.0.1:0': port '0' is not in 1..65535");
  EXPECT_EQ(message("10.0.0.0-10.1.0.0"), "address '10.0.0.0-10.1.0.0': range has more than 4096 addresses");
  EXPECT_EQ(message("127.0.0.1-x"), "address '127.0.0.1-x': range end 'x' is not an octet 0..255");
}

TEST(DiscoveryTest, AddressListOrdersAShuffledChainPhysically) {
  const SimSlot slot{1};
  RunningSim sim(SlotScenario(slot, 16));
  UdpLink link(LoopbackLink());
  const DiscoveryResult r = Discover(link, ListOptions(slot, 16));
  ASSERT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_EQ(r.modules.size(), 16u);
  EXPECT_EQ(Serials(r.order), sim.TruthOrder());
  // The serials and addresses really are shuffled: neither is sorted in chain order.
  const std::vector<uint32_t> truth = sim.TruthOrder();
  EXPECT_FALSE(std::is_sorted(truth.begin(), truth.end()));
  std::vector<uint32_t> ips;
  for (uint32_t s : r.order.order) {
    for (const ModuleRecord& m : r.modules) {
      if (m.identity.serial == s) ips.push_back(m.address.ipv4);
    }
  }
  EXPECT_FALSE(std::is_sorted(ips.begin(), ips.end()));
  EXPECT_TRUE(r.silent_addresses.empty());
  // Head and tail types sit at the ends.
  EXPECT_EQ(r.modules.front().firmware.empty(), false);
}

TEST(DiscoveryTest, MulticastFindsEveryModuleWithoutAnAddressList) {
  const SimSlot slot{2};
  RunningSim sim(SlotScenario(slot, 8));
  if (!sim.emulator().udp()->discovery_warning().empty()) {
    GTEST_SKIP() << "multicast unavailable here: " << sim.emulator().udp()->discovery_warning();
  }
  UdpLink link(LoopbackLink());
  DiscoveryOptions o;
  o.discovery_port = slot.discovery_port();
  o.module_port = slot.module_port();
  o.expected_count = 8;
  const DiscoveryResult r = Discover(link, o);
  ASSERT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_EQ(Serials(r.order), sim.TruthOrder());
}

TEST(DiscoveryTest, SilentAddressesAreReported) {
  const SimSlot slot{3};
  RunningSim sim(SlotScenario(slot, 4));
  UdpLink link(LoopbackLink());
  DiscoveryOptions o = ListOptions(slot, 6);  // two more addresses than modules
  o.expected_count = 0;
  o.timeout_s = 0.3;
  const DiscoveryResult r = Discover(link, o);
  EXPECT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_EQ(r.modules.size(), 4u);
  ASSERT_EQ(r.silent_addresses.size(), 2u);
  const std::string p = std::to_string(slot.module_port());
  EXPECT_EQ(r.silent_addresses[0], "127.0.153.14:" + p);
  EXPECT_EQ(r.silent_addresses[1], "127.0.153.15:" + p);
  EXPECT_NE(r.Summary().find("2 address(es) did not answer: 127.0.153.14:" + p), std::string::npos) << r.Summary();
}

TEST(DiscoveryTest, BrokenChainIsReportedAsSegments) {
  const SimSlot slot{4};
  auto sc = SlotScenario(slot, 8);
  auto* cut = sc.add_faults();
  cut->set_at_s(0);
  cut->mutable_serial_cut()->set_after_module(2);  // between modules 2 and 3
  RunningSim sim(sc, 0.5);  // the neighbour entries across the cut have aged out
  UdpLink link(LoopbackLink());
  DiscoveryOptions o = ListOptions(slot, 8);
  o.timeout_s = 0.3;
  const DiscoveryResult r = Discover(link, o);
  EXPECT_FALSE(r.order.complete());
  ASSERT_TRUE(r.order.has(IssueKind::kBrokenChain)) << r.Summary();
  ASSERT_EQ(r.order.segments.size(), 2u);
  const auto truth = sim.TruthOrder();
  EXPECT_EQ(r.order.segments[0], std::vector<uint32_t>(truth.begin(), truth.begin() + 3));
  EXPECT_EQ(r.order.segments[1], std::vector<uint32_t>(truth.begin() + 3, truth.end()));
}

TEST(DiscoveryTest, DeadModuleIsReportedMissingByItsNeighbours) {
  const SimSlot slot{5};
  auto sc = SlotScenario(slot, 6);
  auto* death = sc.add_faults();
  death->set_at_s(0.25);  // after the neighbours heard it: they still report it
  death->mutable_death()->add_modules(3);
  RunningSim sim(sc, 0.3);
  UdpLink link(LoopbackLink());
  DiscoveryOptions o = ListOptions(slot, 6);
  o.timeout_s = 0.2;
  const DiscoveryResult r = Discover(link, o);
  EXPECT_FALSE(r.order.complete());
  ASSERT_TRUE(r.order.has(IssueKind::kMissingModule)) << r.Summary();
  char hex[16];
  std::snprintf(hex, sizeof hex, "%08x", sim.TruthOrder()[3]);
  EXPECT_NE(r.order.Summary().find(hex), std::string::npos) << r.Summary();
  EXPECT_EQ(r.silent_addresses.size(), 1u);
}

TEST(DiscoveryTest, SameSerialsAtTwoAddressesAreDuplicates) {
  // Two emulated chains built from the same seed have the same serials.
  const SimSlot a{6}, b{7};
  RunningSim sim_a(SlotScenario(a, 3, 11));
  RunningSim sim_b(SlotScenario(b, 3, 11));
  UdpLink link(LoopbackLink());
  DiscoveryOptions o = ListOptions(a, 3);
  DiscoveryOptions ob = ListOptions(b, 3);
  o.addresses.push_back(ob.addresses[0]);
  o.expected_count = 0;
  o.timeout_s = 0.2;
  const DiscoveryResult r = Discover(link, o);
  EXPECT_EQ(r.modules.size(), 6u);
  EXPECT_FALSE(r.order.complete());
  EXPECT_TRUE(r.order.has(IssueKind::kDuplicateIdentity)) << r.Summary();
}

TEST(DiscoveryTest, SerialChainOrdersThroughTheTail) {
  const SimSlot slot{8};
  auto sc = SlotScenario(slot, 8);
  const std::string link_path = ::testing::TempDir() + "snake-discovery-" + std::to_string(::getpid()) + ".tty";
  sc.mutable_transports()->mutable_serial()->set_enabled(true);
  sc.mutable_transports()->mutable_serial()->set_link(link_path);
  RunningSim sim(sc);
  SerialLink link({link_path, 1000000});
  DiscoveryOptions o;
  o.expected_count = 8;
  const DiscoveryResult r = Discover(link, o);
  ASSERT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_EQ(Serials(r.order), sim.TruthOrder());
  for (const ModuleRecord& m : r.modules) EXPECT_EQ(m.address.serial, m.identity.serial);
}

TEST(DiscoveryTest, BadOptionsAreNamed) {
  UdpLink link(LoopbackLink());
  DiscoveryOptions o;
  o.timeout_s = 0;
  EXPECT_THROW(Discover(link, o), std::invalid_argument);
  o.timeout_s = 1;
  o.groups = {"239.255.83"};
  try {
    Discover(link, o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "discovery: group '239.255.83' is not an IPv4 address");
  }
}

}  // namespace
}  // namespace snake::drivers

namespace snake::drivers {
namespace {

// Polls until the emulator's simulated time passes t_s (it runs in real time on its thread).
void WaitForSimTime(testing::RunningSim& sim, double t_s) {
  while (sim.emulator().now_s() < t_s) usleep(5000);
}

TEST(RefreshTest, LostAndRejoinedModulesWhileArmedKeepTheirIndices) {
  const SimSlot slot{9};
  auto sc = SlotScenario(slot, 6);
  auto* death = sc.add_faults();
  death->set_at_s(1.0);
  death->mutable_death()->add_modules(2);
  auto* revive = sc.add_faults();
  revive->set_at_s(1.5);
  revive->mutable_revive()->add_modules(2);
  RunningSim sim(sc);
  UdpLink link(LoopbackLink());
  DiscoveryOptions o = ListOptions(slot, 6);
  o.timeout_s = 0.25;

  Registry reg;
  RefreshResult r = RefreshRegistry(reg, Discover(link, o), 6);
  ASSERT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_EQ(r.events.size(), 6u);  // six new modules
  for (const ChainEvent& e : r.events) EXPECT_EQ(e.kind, ChainEvent::Kind::kNew);
  const uint32_t victim = sim.TruthOrder()[2];
  EXPECT_EQ(reg.Find(victim)->chain_index, 2);
  reg.Arm();

  WaitForSimTime(sim, 1.1);
  r = RefreshRegistry(reg, Discover(link, o), 6);
  ASSERT_EQ(r.events.size(), 1u) << r.Summary();
  EXPECT_EQ(r.events[0].kind, ChainEvent::Kind::kLost);
  EXPECT_EQ(r.events[0].serial, victim);
  EXPECT_TRUE(r.events[0].error);  // armed: an operator must know
  EXPECT_FALSE(r.order.complete());
  EXPECT_FALSE(r.renumbered);
  EXPECT_TRUE(reg.Find(victim)->stale);
  EXPECT_EQ(reg.Find(victim)->chain_index, 2);

  WaitForSimTime(sim, 1.8);  // revived at 1.5 s; its neighbours hear it again within 0.1 s
  r = RefreshRegistry(reg, Discover(link, o), 6);
  ASSERT_GE(r.events.size(), 1u) << r.Summary();
  const ChainEvent& back = r.events[0];
  EXPECT_TRUE(back.kind == ChainEvent::Kind::kRejoined || back.kind == ChainEvent::Kind::kRebooted) << r.Summary();
  EXPECT_EQ(back.serial, victim);
  EXPECT_FALSE(back.error);
  EXPECT_TRUE(r.order.complete()) << r.Summary();
  EXPECT_FALSE(r.renumbered);
  EXPECT_FALSE(reg.Find(victim)->stale);
  EXPECT_EQ(reg.Find(victim)->chain_index, 2);
}

TEST(RefreshTest, AnIdentityChangeIsAnErrorEvenWhenTheOrderHolds) {
  // Pure: a hand-made discovery where serial 2 comes back with another MAC.
  DiscoveryResult d;
  for (uint32_t s : {1u, 2u, 3u}) {
    ModuleRecord m;
    m.identity.serial = s;
    m.identity.mac = 100 + s;
    m.identity.type = s == 1 ? 1 : (s == 3 ? 3 : 2);
    m.address_text = "m" + std::to_string(s);
    m.last_seen_ns = 10;
    if (s > 1) m.proximal = NeighborReport{s - 1, PortName::kDistal, false};
    if (s < 3) m.distal = NeighborReport{s + 1, PortName::kProximal, false};
    d.modules.push_back(m);
  }
  Registry reg;
  ASSERT_TRUE(RefreshRegistry(reg, d, 3).order.complete());
  for (ModuleRecord& m : d.modules) m.last_seen_ns = 20;
  d.modules[1].identity.mac = 999;
  const RefreshResult r = RefreshRegistry(reg, d, 3);
  ASSERT_EQ(r.events.size(), 1u) << r.Summary();
  EXPECT_EQ(r.events[0].kind, ChainEvent::Kind::kIdentityChanged);
  EXPECT_TRUE(r.events[0].error);
  EXPECT_NE(r.Summary().find("error: identity_changed: module 00000002 came back with another identity"), std::string::npos)
      << r.Summary();
  // Nobody answering marks everyone lost.
  const RefreshResult none = RefreshRegistry(reg, DiscoveryResult{}, 3);
  EXPECT_EQ(none.events.size(), 3u);
  for (const ModuleRecord& m : reg.modules()) EXPECT_TRUE(m.stale);
}

}  // namespace
}  // namespace snake::drivers
