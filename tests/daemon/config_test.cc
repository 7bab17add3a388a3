#include "snake/daemon/config.h"

#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <google/protobuf/descriptor.h>
#include <google/protobuf/util/message_differencer.h>

#include "snake/common/random.h"
#include "snake/daemon/control_cycle.h"

namespace snake::daemon {
namespace {

namespace pb = google::protobuf;

const ConfigEnvironment kEnv{"run-dir", "state-dir"};
const std::filesystem::path kConfigDir = SNAKE_DAEMON_CONFIG_DIR;

/// The exception's message, or "" when `text` parses and validates.
std::string ErrorOf(std::string_view text) {
  try {
    ParseConfig(text, "snaked.conf", kEnv);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

std::vector<std::string> Lines(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

bool Equal(const pb::Message& a, const pb::Message& b) { return pb::util::MessageDifferencer::Equals(a, b); }

// A valid configuration with one hardware chain of each transport, for the semantic tests to
// break one field at a time.
constexpr std::string_view kHardware = R"(
chains { name: "body" udp { addresses: "192.168.10.10-25" } expected_modules: 16 }
chains { name: "tail" can { interface: "can0" cycle_divider: 5 } expected_modules: 16 }
chains { name: "arm" serial { device: "/dev/ttyUSB0" } expected_modules: 4 }
chains { name: "lab" tcp { addresses: "10.0.0.5" } expected_modules: 1 }
)";

// ---------------------------------------------------------------------------------------------
// The files in the repository.

TEST(ConfigTest, ExampleConfigParsesWithEverySection) {
  const DaemonConfig c = LoadConfig(kConfigDir / "snaked.example.conf", kEnv);
  ASSERT_EQ(c.chains_size(), 3);
  EXPECT_EQ(c.chains(0).name(), "body");
  EXPECT_TRUE(c.chains(0).has_udp());
  EXPECT_EQ(c.chains(0).udp().addresses(0), "192.168.10.10-25");
  EXPECT_EQ(c.chains(0).udp().multicast_groups_size(), 0);  // addresses given: no multicast default
  EXPECT_EQ(c.chains(1).can().interface(), "can0");
  EXPECT_EQ(c.chains(1).expected_modules(), 8u);
  EXPECT_EQ(c.chains(2).serial().device(), "/dev/ttyUSB0");
  EXPECT_EQ(c.control().rate_hz(), 500u);
  EXPECT_EQ(c.control().cpu_affinity_size(), 1);
  EXPECT_EQ(c.estimator().filter(), snaked::v1::Estimator::SSUKF);
  EXPECT_EQ(c.safety().estop_overrides(0).action(), snaked::v1::ESTOP_RELEASE);
  EXPECT_EQ(c.safety().temperature().strategy(), snaked::v1::STOP);
  EXPECT_EQ(c.log().max_size_mb(), 4096u);
  EXPECT_EQ(c.cli().socket_path(), "/run/snaked/snaked.sock");
  // Every section is present in the file itself, not only by default.
  std::ifstream in(kConfigDir / "snaked.example.conf");
  std::stringstream text;
  text << in.rdbuf();
  for (const char* section : {"chains {", "udp {", "can {", "serial {", "tcp {", "sim {", "control {", "estimator {",
                              "gaits {", "safety {", "log {", "cli {"}) {
    EXPECT_NE(text.str().find(section), std::string::npos) << section;
  }
}

TEST(ConfigTest, SimConfIsTheDefaultSimConfig) {
  const DaemonConfig c = LoadConfig(kConfigDir / "sim.conf", kEnv);
  EXPECT_TRUE(Equal(c, DefaultSimConfig(kEnv))) << ToText(c);
}

TEST(ConfigTest, EmptyFileRunsTheEmulator) {
  const DaemonConfig c = ParseConfig("", "empty.conf", kEnv);
  EXPECT_TRUE(Equal(c, DefaultSimConfig(kEnv)));
  ASSERT_EQ(c.chains_size(), 1);
  EXPECT_EQ(c.chains(0).name(), "sim");
  EXPECT_EQ(c.chains(0).sim().modules(), 16u);
  // UDP: the in-process CAN bus carries 16 modules at about 110 Hz, under the default 500 Hz.
  EXPECT_EQ(c.chains(0).sim().link(), snaked::v1::SimTransport::UDP);
}

TEST(ConfigTest, MissingFileIsNamed) {
  try {
    LoadConfig("no/such/snaked.conf", kEnv);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "no/such/snaked.conf: cannot be read");
  }
}

// ---------------------------------------------------------------------------------------------
// Syntax: file:line:col (1-based) and protobuf's message.

TEST(ConfigTest, SyntaxErrorNamesFileLineAndColumn) {
  EXPECT_EQ(ErrorOf("# comment\ncontrol {\n  rate_hz: = 250\n}\n"), "snaked.conf:3:12: Expected integer, got: =");
  // The block is never closed: the place is the end of the text.
  EXPECT_EQ(ErrorOf("control {\n  rate_hz: 500\n"), "snaked.conf:3:1: Expected identifier, got: ");
}

TEST(ConfigTest, UnknownFieldIsNamed) {
  EXPECT_EQ(ErrorOf("control {\n  rate_hz: 500\n  rate: 250\n}\n"),
            "snaked.conf:3:7: Message type \"snaked.v1.Control\" has no field named \"rate\".");
  EXPECT_EQ(ErrorOf("telemetry { }\n"),
            "snaked.conf:1:11: Message type \"snaked.v1.DaemonConfig\" has no field named \"telemetry\".");
}

TEST(ConfigTest, UnknownEnumValueAndRepeatedScalarAreNamed) {
  EXPECT_EQ(ErrorOf("estimator { filter: KALMAN }"),
            "snaked.conf:1:28: Unknown enumeration value of \"KALMAN\" for field \"filter\".");
  EXPECT_EQ(ErrorOf("control { rate_hz: 500 rate_hz: 400 }"),
            "snaked.conf:1:31: Non-repeated field \"rate_hz\" is specified multiple times.");
}

TEST(ConfigTest, EnumNumbersMustNameAValue) {
  EXPECT_EQ(ErrorOf("estimator { filter: 7 }"), "snaked.conf:1:13: estimator.filter: 7 is not one of EKF, UKF, SSUKF");
  EXPECT_EQ(ErrorOf("chains { sim { link: 5 } }"),
            "snaked.conf:1:16: chains[0].sim.link: 5 is not one of IN_PROCESS, UDP, TCP");
  EXPECT_EQ(ErrorOf("safety { joint_torque { strategy: 9 } }"),
            "snaked.conf:1:25: safety.joint_torque.strategy: 9 is not one of CLAMP, HOLD, STOP, RELEASE");
  EXPECT_EQ(ErrorOf("safety { estop_overrides { chain: \"sim\" module: 1 action: 4 } }"),
            "snaked.conf:1:51: safety.estop_overrides[0].action: 4 is not one of ESTOP_HOLD, ESTOP_RELEASE");
  // A number that names a value is that value.
  EXPECT_EQ(ParseConfig("estimator { filter: 2 }", "x", kEnv).estimator().filter(), snaked::v1::Estimator::UKF);
}

TEST(ConfigTest, NegativeIntegerIsASyntaxError) {
  EXPECT_EQ(ErrorOf("control { rate_hz: -5 }"),
            "snaked.conf:1:20: Expected integer, got: -");
}

// ---------------------------------------------------------------------------------------------
// Semantic checks: place, field path, what is wrong.

TEST(ConfigTest, RateOutsideRangeNamesPlaceAndField) {
  EXPECT_EQ(ErrorOf("# a comment\ncontrol {\n  rate_hz: 5000\n}\n"),
            "snaked.conf:3:3: control.rate_hz = 5000 is outside [100, 1000]");
  EXPECT_EQ(ErrorOf("control { rate_hz: 50 }"), "snaked.conf:1:11: control.rate_hz = 50 is outside [100, 1000]");
}

TEST(ConfigTest, ValidateWithoutTextNamesTheSourceOnly) {
  DaemonConfig c = DefaultSimConfig(kEnv);
  c.mutable_control()->set_rate_hz(5000);
  try {
    ValidateConfig(c, "snaked.conf");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "snaked.conf: control.rate_hz = 5000 is outside [100, 1000]");
  }
}

TEST(ConfigTest, CanInterfaceEmptyOrMissing) {
  // Given empty: the place is the value's.
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1\" } expected_modules: 1 }\n"
                    "chains {\n  name: \"b\"\n  can {\n    interface: \"\"\n    cycle_divider: 2\n  }\n  expected_modules: 4\n}\n"),
            "snaked.conf:5:5: chains[1].can.interface: empty; name the SocketCAN interface (e.g. can0), or a vcan_sim hub_socket");
  // Missing: the place is the enclosing block's.
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1\" } expected_modules: 1 }\n"
                    "chains {\n  name: \"b\"\n  can { bitrate_bps: 500000 cycle_divider: 3 }\n  expected_modules: 4\n}\n"),
            "snaked.conf:4:3: chains[1].can.interface: empty; name the SocketCAN interface (e.g. can0), or a vcan_sim hub_socket");
  EXPECT_EQ(ErrorOf("chains { can { interface: \"can_interface_10\" cycle_divider: 2 } expected_modules: 4 }"),
            "snaked.conf:1:16: chains[0].can.interface: 'can_interface_10' is not a network interface name (at most "
            "15 characters, no '/', ':' or spaces)");
}

TEST(ConfigTest, EveryProblemIsReportedOnItsOwnLineInFileOrder) {
  const std::string e = ErrorOf(
      "control { rate_hz: 5000 realtime_priority: 0 }\n"
      "estimator { outlier_threshold: -1 }\n"
      "log { max_age_days: 5000 directory: \"\" }\n");
  const auto lines = Lines(e);
  ASSERT_EQ(lines.size(), 5u) << e;
  EXPECT_EQ(lines[0], "snaked.conf:1:11: control.rate_hz = 5000 is outside [100, 1000]");
  EXPECT_EQ(lines[1], "snaked.conf:1:25: control.realtime_priority = 0 is outside [1, 99]");
  EXPECT_EQ(lines[2], "snaked.conf:2:13: estimator.outlier_threshold = -1 is outside (0, 1000]");
  EXPECT_EQ(lines[3], "snaked.conf:3:7: log.max_age_days = 5000 is outside [0, 3650]");
  EXPECT_EQ(lines[4], "snaked.conf:3:26: log.directory: empty");
}

TEST(ConfigTest, HardwareChainsParse) {
  const DaemonConfig c = ParseConfig(kHardware, "hw.conf", kEnv);
  ASSERT_EQ(c.chains_size(), 4);
  EXPECT_EQ(c.chains(1).can().bitrate_bps(), 1000000u);
  EXPECT_EQ(c.chains(3).tcp().port(), 7102u);
}

TEST(ConfigTest, HardwareChainNeedsExpectedModules) {
  EXPECT_EQ(ErrorOf("chains { name: \"body\" serial { device: \"/dev/ttyS0\" } }"),
            "snaked.conf:1:1: chains[0].expected_modules: unset; give the number of modules in the chain (1..64)");
  EXPECT_EQ(ErrorOf("chains { name: \"body\" serial { device: \"/dev/ttyS0\" } expected_modules: 65 }"),
            "snaked.conf:1:55: chains[0].expected_modules = 65 is outside [1, 64]");
}

TEST(ConfigTest, EmulatedChainModuleCountsMustAgree) {
  EXPECT_EQ(ErrorOf("chains { sim { modules: 8 } expected_modules: 12 }"),
            "snaked.conf:1:29: chains[0].expected_modules: 12 but sim.modules = 8 (leave it out for an emulated "
            "chain)");
  const DaemonConfig c = ParseConfig("chains { sim { modules: 8 } }", "x", kEnv);
  EXPECT_EQ(c.chains(0).expected_modules(), 8u);
  EXPECT_EQ(c.chains(0).name(), "chain0");
}

TEST(ConfigTest, ChainNamesAndSharedResources) {
  EXPECT_EQ(ErrorOf("chains { name: \"a b\" }"),
            "snaked.conf:1:10: chains[0].name: 'a b' is not a chain name (1 to 32 letters, digits, '_' or '-')");
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1\" } expected_modules: 1 }\n"
                    "chains { name: \"a\" udp { addresses: \"10.0.0.2\" } expected_modules: 1 }"),
            "snaked.conf:2:10: chains[1].name: 'a' names two chains");
  // Several chains are the segments of one snake: an emulated chain, a whole snake of its
  // own, is not one of them, and the segments together are at most 64 modules.
  EXPECT_EQ(ErrorOf("chains { name: \"a\" }\nchains { name: \"b\" sim { udp_first_address: \"127.0.1.10\" } }"),
            "snaked.conf:1:1: chains[0].sim: an emulated chain is a whole snake of its own, and several chains are the "
            "segments of one snake; run one snake-sim with --address-blocks and give each segment as a udp or tcp "
            "chain\n"
            "snaked.conf:2:20: chains[1].sim: an emulated chain is a whole snake of its own, and several chains are the "
            "segments of one snake; run one snake-sim with --address-blocks and give each segment as a udp or tcp "
            "chain");
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1-40\" } expected_modules: 40 }\n"
                    "chains { name: \"b\" udp { addresses: \"10.0.1.1-40\" } expected_modules: 40 }"),
            "snaked.conf:2:1: chains[1]: the chains have 80 modules in all; they make one snake of at most 64");
  EXPECT_EQ(ErrorOf("chains { name: \"a\" can { interface: \"can0\" } expected_modules: 2 }\n"
                    "chains { name: \"b\" can { interface: \"can0\" } expected_modules: 2 }"),
            "snaked.conf:2:26: chains[1].can.interface: 'can0' is already chains[0]'s bus");
  EXPECT_EQ(ErrorOf("chains { name: \"a\" serial { device: \"/dev/ttyUSB0\" } expected_modules: 2 }\n"
                    "chains { name: \"b\" serial { device: \"/dev/ttyUSB0\" } expected_modules: 2 }"),
            "snaked.conf:2:29: chains[1].serial.device: '/dev/ttyUSB0' is already chains[0]'s device");
  EXPECT_EQ(ErrorOf("chains { name: \"a\" serial { device: \"ttyUSB0\" } expected_modules: 2 }"),
            "snaked.conf:1:29: chains[0].serial.device: 'ttyUSB0' is not an absolute path");
}

TEST(ConfigTest, UdpAddressesParseAndDoNotOverlap) {
  const std::string bad = ErrorOf("chains { udp { addresses: \"10.0.0.300\" } expected_modules: 2 }");
  EXPECT_EQ(bad.rfind("snaked.conf:1:16: chains[0].udp.addresses[0]: ", 0), 0u) << bad;
  EXPECT_NE(bad.find("10.0.0.300"), std::string::npos) << bad;
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1-20\" } expected_modules: 2 }\n"
                    "chains { name: \"b\" udp { addresses: \"10.0.0.15-30\" } expected_modules: 2 }"),
            "snaked.conf:2:20: chains[1].udp: addresses overlap chains[0].udp's (10.0.0.15:7100 is in both)");
  // The same addresses on another port do not overlap.
  EXPECT_EQ(ErrorOf("chains { name: \"a\" udp { addresses: \"10.0.0.1-20\" } expected_modules: 2 }\n"
                    "chains { name: \"b\" udp { addresses: \"10.0.0.1-20:7200\" } expected_modules: 2 }"),
            "");
  // An emulated chain on UDP occupies its modules' addresses too.
  EXPECT_EQ(ErrorOf("chains { name: \"s\" sim { modules: 16 link: UDP } }\n"
                    "chains { name: \"b\" udp { addresses: \"127.0.0.25\" } expected_modules: 1 }"),
            "snaked.conf:1:20: chains[0].sim: an emulated chain is a whole snake of its own, and several chains are the "
            "segments of one snake; run one snake-sim with --address-blocks and give each segment as a udp or tcp "
            "chain\n"
            "snaked.conf:2:20: chains[1].udp: addresses overlap chains[0].sim's (127.0.0.25:7100 is in both)");
  EXPECT_EQ(ErrorOf("chains { tcp { } expected_modules: 1 }"),
            "snaked.conf:1:10: chains[0].tcp.addresses: none; give the modules' addresses (e.g. \"192.168.1.10-25\")");
}

TEST(ConfigTest, TcpChainsGetTheirDefaultsAndTimesAreChecked) {
  const DaemonConfig c = ParseConfig("chains { tcp { addresses: \"10.0.0.5-8\" } expected_modules: 4 }", "x", kEnv);
  EXPECT_EQ(c.chains(0).tcp().port(), 7102u);
  EXPECT_DOUBLE_EQ(c.chains(0).tcp().connect_timeout_s(), 1.0);
  EXPECT_DOUBLE_EQ(c.chains(0).tcp().reconnect_period_s(), 0.2);
  const DaemonConfig s = ParseConfig("chains { name: \"s\" sim { link: TCP udp_first_address: \"127.0.1.10\" } }", "x", kEnv);
  EXPECT_EQ(s.chains(0).sim().link(), snaked::v1::SimTransport::TCP);
  EXPECT_EQ(s.chains(0).sim().tcp_port(), 7102u);
  EXPECT_EQ(ErrorOf("chains { tcp { addresses: \"10.0.0.5\" connect_timeout_s: 0 reconnect_period_s: 11 } "
                    "expected_modules: 1 }"),
            "snaked.conf:1:38: chains[0].tcp.connect_timeout_s = 0 is outside (0, 10]\n"
            "snaked.conf:1:59: chains[0].tcp.reconnect_period_s = 11 is outside (0, 10]");
  EXPECT_EQ(ErrorOf("chains { sim { link: TCP tcp_port: 70000 } }"),
            "snaked.conf:1:26: chains[0].sim.tcp_port = 70000 is outside [1, 65535]");
}

TEST(ConfigTest, CanChainMustFitTheBusBudget) {
  // 16 modules at 1 Mbit/s carry at most 110 Hz within 75 % of the bus (protocol/CAN.md).
  EXPECT_EQ(ErrorOf("chains { can { interface: \"can0\" } expected_modules: 16 }"),
            "snaked.conf:1:10: chains[0].can: 500 Hz (control.rate_hz / cycle_divider) is more than 16 modules at "
            "1000000 bit/s carry within 75 % of the bus (at most 110 Hz); set cycle_divider to 5 or more");
  EXPECT_EQ(ErrorOf("chains { can { interface: \"can0\" cycle_divider: 5 } expected_modules: 16 }"), "");
  EXPECT_EQ(ErrorOf("chains { can { interface: \"can0\" } expected_modules: 16 }\ncontrol { rate_hz: 100 }"), "");
  EXPECT_EQ(ErrorOf("chains { can { interface: \"can0\" bitrate_bps: 300000 cycle_divider: 20 } expected_modules: 2 }"),
            "snaked.conf:1:34: chains[0].can.bitrate_bps: 300000 is not one of 125000, 250000, 500000, 800000, 1000000");
}

TEST(ConfigTest, SafetyChecks) {
  EXPECT_EQ(ErrorOf("safety { joint_position { min_rad: 1 max_rad: 0.5 } }"),
            "snaked.conf:1:10: safety.joint_position: min_rad = 1 is not below max_rad = 0.5");
  EXPECT_EQ(ErrorOf("safety { joint_position { max_rad: 4 } }"),
            "snaked.conf:1:27: safety.joint_position.max_rad = 4 is outside [-3.14159, 3.14159]");
  EXPECT_EQ(ErrorOf("safety { joint_torque { max_nm: 20 } }"),
            "snaked.conf:1:25: safety.joint_torque.max_nm = 20 is outside (0, 12]");
  EXPECT_EQ(ErrorOf("safety { temperature { strategy: CLAMP } }"),
            "snaked.conf:1:24: safety.temperature.strategy: CLAMP does not apply to a temperature; use HOLD, STOP or "
            "RELEASE");
  EXPECT_EQ(ErrorOf("safety { temperature { warn_c: 96 } }"),
            "snaked.conf:1:10: safety.temperature: warn_c = 96 is not below max_c = 95");
  EXPECT_EQ(ErrorOf("safety { command_lifetime_ms: 20 }\ncontrol { rate_hz: 100 }"),
            "snaked.conf:1:10: safety.command_lifetime_ms: 20 ms is shorter than 3 control periods (30 ms at 100 Hz)");
  EXPECT_EQ(ErrorOf("safety { command_lifetime_ms: 20 }\ncontrol { rate_hz: 200 }"), "");
  EXPECT_EQ(ErrorOf("safety { command_lifetime_ms: 5 }"),
            "snaked.conf:1:10: safety.command_lifetime_ms = 5 is outside [10, 60000]");
  EXPECT_EQ(ErrorOf("safety { module_loss_cycles: 0 }"),
            "snaked.conf:1:10: safety.module_loss_cycles = 0 is outside [1, 1000]");
}

TEST(ConfigTest, NonFiniteNumbersAreOutOfRange) {
  EXPECT_EQ(ErrorOf("estimator { outlier_threshold: nan }"),
            "snaked.conf:1:13: estimator.outlier_threshold = nan is outside (0, 1000]");
  EXPECT_EQ(ErrorOf("gaits { blend_time_s: inf }"), "snaked.conf:1:9: gaits.blend_time_s = inf is outside [0, 60]");
  EXPECT_EQ(ErrorOf("safety { temperature { warn_c: -inf max_c: nan } }"),
            "snaked.conf:1:24: safety.temperature.warn_c = -inf is outside [0, 100]\n"
            "snaked.conf:1:37: safety.temperature.max_c = nan is outside [0, 100]");
}

TEST(ConfigTest, EStopOverridesNameAChainAndAModule) {
  EXPECT_EQ(ErrorOf("safety { estop_overrides { chain: \"arm\" module: 1 action: ESTOP_RELEASE } }"),
            "snaked.conf:1:28: safety.estop_overrides[0].chain: 'arm' is not a chain (chains: sim)");
  EXPECT_EQ(ErrorOf("safety { estop_overrides { chain: \"sim\" module: 16 action: ESTOP_RELEASE } }"),
            "snaked.conf:1:41: safety.estop_overrides[0].module: 16 is not a module of chain 'sim' (0..15)");
  EXPECT_EQ(ErrorOf("safety { estop_overrides { chain: \"sim\" module: 3 } }"),
            "snaked.conf:1:10: safety.estop_overrides[0].action: unset; ESTOP_HOLD or ESTOP_RELEASE");
  EXPECT_EQ(ErrorOf("safety {\n estop_overrides { chain: \"sim\" module: 3 action: ESTOP_HOLD }\n"
                    " estop_overrides { chain: \"sim\" module: 3 action: ESTOP_RELEASE }\n}"),
            "snaked.conf:3:2: safety.estop_overrides[1]: module 3 of chain 'sim' is overridden twice");
}

TEST(ConfigTest, GaitChecks) {
  EXPECT_EQ(ErrorOf("gaits { default_gait: \"moonwalk\" }"),
            "snaked.conf:1:9: gaits.default_gait: 'moonwalk' is not a gait (serpenoid, slithering, sidewinding, "
            "rolling, turn_in_place, rolling_helix, pole_climbing, pipe_crawl, pipe_crawl_bend)");
  EXPECT_EQ(ErrorOf("gaits { max_joint_velocity_rad_s: 3 }\nsafety { joint_velocity { max_rad_s: 2 } }"),
            "snaked.conf:1:9: gaits.max_joint_velocity_rad_s = 3 is outside (0, 2]");
}

TEST(ConfigTest, EstimatorRateDivider) {
  EXPECT_EQ(ErrorOf("estimator { rate_divider: 20 }\ncontrol { rate_hz: 100 }"),
            "snaked.conf:1:13: estimator.rate_divider: 20 runs the filter at 5 Hz; at least 10 Hz is needed");
  EXPECT_EQ(ErrorOf("control { cpu_affinity: 1 cpu_affinity: 1 }"),
            "snaked.conf:1:27: control.cpu_affinity[1]: CPU 1 is listed twice");
}

// The estimator section reaches the pose filter the control cycle builds: the kind, the outlier
// threshold and the divergence check (on by default in snaked, off in the library).
TEST(ConfigTest, EstimatorSettingsReachThePoseFilter) {
  const ControlCycleOptions defaults = ControlCycleOptionsFromConfig(ParseConfig("", "snaked.conf", kEnv));
  EXPECT_EQ(defaults.pose.kind, estimators::PoseFilterKind::kSsukf);
  EXPECT_EQ(defaults.pose.divergence_nis_per_row, 10);
  EXPECT_EQ(defaults.pose.divergence_after_s, 1);
  EXPECT_EQ(estimators::PoseFilterOptions{}.divergence_nis_per_row, 0);
  const ControlCycleOptions o = ControlCycleOptionsFromConfig(ParseConfig(
      "estimator { filter: UKF outlier_threshold: 30 divergence_nis_per_row: 25 divergence_after_s: 2 }", "snaked.conf",
      kEnv));
  EXPECT_EQ(o.pose.kind, estimators::PoseFilterKind::kUkf);
  EXPECT_EQ(o.pose.outlier.threshold, 30);
  EXPECT_EQ(o.pose.divergence_nis_per_row, 25);
  EXPECT_EQ(o.pose.divergence_after_s, 2);
  EXPECT_NO_THROW(estimators::PoseFilter{o.pose});
}

// The pose filter's statistical divergence check: 0 turns it off; a negative bound, or a time
// too short to be a sustained run of updates, is refused with the field and the range.
TEST(ConfigTest, EstimatorDivergenceCheck) {
  EXPECT_EQ(ErrorOf("estimator { divergence_nis_per_row: 0 }"), "");
  EXPECT_EQ(ErrorOf("estimator { divergence_nis_per_row: -1 }"),
            "snaked.conf:1:13: estimator.divergence_nis_per_row = -1 is outside [0, 1000]");
  EXPECT_EQ(ErrorOf("estimator { divergence_after_s: 0.05 }"),
            "snaked.conf:1:13: estimator.divergence_after_s = 0.05 is outside [0.1, 60]");
  EXPECT_EQ(ErrorOf("estimator { divergence_after_s: nan }"),
            "snaked.conf:1:13: estimator.divergence_after_s = nan is outside [0.1, 60]");
}

TEST(ConfigTest, CliSocketChecks) {
  EXPECT_EQ(ErrorOf("cli { mode: \"0666\" }"),
            "snaked.conf:1:7: cli.mode: '0666' lets every local user connect and command the robot; use group access "
            "(\"0660\")");
  EXPECT_EQ(ErrorOf("cli { mode: \"rw-rw----\" }"),
            "snaked.conf:1:7: cli.mode: 'rw-rw----' is not an octal mode such as \"0660\"");
  EXPECT_EQ(ErrorOf("cli { mode: \"0460\" }"),
            "snaked.conf:1:7: cli.mode: '0460' lacks owner read and write (0600): the daemon could not use its own "
            "socket");
  EXPECT_EQ(ErrorOf("cli { mode: \"770\" group: \"\" }"), "");
  EXPECT_EQ(ErrorOf("cli { group: \"Robot Users\" }"), "snaked.conf:1:7: cli.group: 'Robot Users' is not a group name");
  const std::string long_path(108, 'x');
  EXPECT_EQ(ErrorOf("cli { socket_path: \"" + long_path + "\" }"),
            "snaked.conf:1:7: cli.socket_path: 108 bytes; a Unix socket path must be shorter than 108");
}

// ---------------------------------------------------------------------------------------------
// Defaults and the environment.

TEST(ConfigTest, DefaultsAreFilledIn) {
  const DaemonConfig c =
      ParseConfig("chains { name: \"x\" can { interface: \"can0\" } expected_modules: 2 }", "x", {"/run/snaked", "/var/lib/snaked"});
  const auto& ch = c.chains(0);
  EXPECT_EQ(ch.can().bitrate_bps(), 1000000u);
  EXPECT_EQ(ch.can().cycle_divider(), 1u);
  EXPECT_FALSE(ch.can().fd());
  EXPECT_EQ(ch.manifest_file(), "/var/lib/snaked/manifests/x.manifest");
  EXPECT_DOUBLE_EQ(ch.discovery_timeout_s(), 2.0);
  EXPECT_EQ(c.control().rate_hz(), 500u);
  EXPECT_EQ(c.control().require_realtime_above_hz(), 0u);
  EXPECT_EQ(c.control().realtime_priority(), 80u);
  EXPECT_EQ(c.control().cpu_affinity_size(), 0);
  EXPECT_EQ(c.estimator().filter(), snaked::v1::Estimator::SSUKF);
  EXPECT_TRUE(c.estimator().outlier_detection());
  EXPECT_DOUBLE_EQ(c.estimator().outlier_threshold(), 50);
  EXPECT_DOUBLE_EQ(c.estimator().divergence_nis_per_row(), 10);
  EXPECT_DOUBLE_EQ(c.estimator().divergence_after_s(), 1);
  EXPECT_EQ(c.estimator().rate_divider(), 10u);  // 50 Hz at the default 500 Hz
  EXPECT_EQ(c.gaits().default_gait(), "serpenoid");
  EXPECT_NEAR(c.gaits().max_joint_velocity_rad_s(), 3.456, 1e-3);
  EXPECT_DOUBLE_EQ(c.gaits().blend_time_s(), 1);
  EXPECT_DOUBLE_EQ(c.safety().joint_position().min_rad(), -std::numbers::pi / 2);
  EXPECT_DOUBLE_EQ(c.safety().joint_position().max_rad(), std::numbers::pi / 2);
  EXPECT_EQ(c.safety().joint_position().strategy(), snaked::v1::CLAMP);
  EXPECT_NEAR(c.safety().joint_velocity().max_rad_s(), 3.456, 1e-3);
  EXPECT_DOUBLE_EQ(c.safety().joint_torque().max_nm(), 7);
  EXPECT_DOUBLE_EQ(c.safety().temperature().warn_c(), 85);
  EXPECT_DOUBLE_EQ(c.safety().temperature().max_c(), 95);
  EXPECT_EQ(c.safety().temperature().strategy(), snaked::v1::STOP);
  EXPECT_EQ(c.safety().estop_action(), snaked::v1::ESTOP_HOLD);
  EXPECT_EQ(c.safety().command_lifetime_ms(), 250u);
  EXPECT_EQ(c.safety().module_loss(), snaked::v1::STOP_CHAIN);
  EXPECT_EQ(c.safety().module_loss_cycles(), 10u);
  EXPECT_EQ(c.log().directory(), "/var/lib/snaked/log");
  EXPECT_EQ(c.log().max_age_days(), 30u);
  EXPECT_EQ(c.log().max_size_mb(), 1024u);
  EXPECT_FALSE(c.log().raw_can());
  EXPECT_EQ(c.cli().socket_path(), "/run/snaked/snaked.sock");
  EXPECT_EQ(c.cli().mode(), "0660");
  EXPECT_EQ(c.cli().group(), "snaked");
  // Idempotent.
  DaemonConfig again = c;
  ApplyDefaults(&again, {"/elsewhere", "/elsewhere"});
  EXPECT_TRUE(Equal(again, c));
}

TEST(ConfigTest, UdpMulticastDefaultsOnlyWithoutAddresses) {
  const DaemonConfig c = ParseConfig("chains { udp {} expected_modules: 3 }", "x", kEnv);
  ASSERT_EQ(c.chains(0).udp().multicast_groups_size(), 1);
  EXPECT_EQ(c.chains(0).udp().multicast_groups(0), "239.255.83.78");
  EXPECT_EQ(c.chains(0).udp().port(), 7100u);
  EXPECT_EQ(c.chains(0).udp().discovery_port(), 7101u);
}

TEST(ConfigTest, EnvironmentComesFromSystemdOrIsRelative) {
  ::setenv("RUNTIME_DIRECTORY", "/run/snaked:/run/other", 1);
  ::setenv("STATE_DIRECTORY", "/var/lib/snaked", 1);
  ConfigEnvironment env = ConfigEnvironment::FromProcess();
  EXPECT_EQ(env.runtime_directory, "/run/snaked");
  EXPECT_EQ(env.state_directory, "/var/lib/snaked");
  ::unsetenv("RUNTIME_DIRECTORY");
  ::setenv("STATE_DIRECTORY", "", 1);
  env = ConfigEnvironment::FromProcess();
  EXPECT_EQ(env.runtime_directory, "snaked-run");
  EXPECT_EQ(env.state_directory, "snaked-state");
  ::unsetenv("STATE_DIRECTORY");
}

TEST(ConfigTest, DefaultSimConfigIsValidAndHasNoAbsolutePaths) {
  ::unsetenv("RUNTIME_DIRECTORY");
  ::unsetenv("STATE_DIRECTORY");
  const DaemonConfig c = DefaultSimConfig();
  EXPECT_NO_THROW(ValidateConfig(c, "default"));
  ASSERT_EQ(c.chains_size(), 1);
  EXPECT_EQ(c.chains(0).sim().modules(), 16u);
  EXPECT_EQ(c.chains(0).expected_modules(), 16u);
  EXPECT_EQ(c.control().rate_hz(), 500u);
  EXPECT_EQ(c.log().directory(), "snaked-state/log");
  EXPECT_EQ(c.cli().socket_path(), "snaked-run/snaked.sock");
  EXPECT_EQ(c.chains(0).manifest_file(), "snaked-state/manifests/sim.manifest");
}

TEST(ConfigTest, WithEmulatedChainReplacesTheChains) {
  const DaemonConfig hw = LoadConfig(kConfigDir / "snaked.example.conf", kEnv);
  const DaemonConfig sim = WithEmulatedChain(hw, kEnv);
  ASSERT_EQ(sim.chains_size(), 1);
  EXPECT_EQ(sim.chains(0).name(), "sim");
  EXPECT_EQ(sim.safety().estop_overrides_size(), 0);  // the override named chain "tip"
  EXPECT_EQ(sim.log().directory(), hw.log().directory());
  EXPECT_NO_THROW(ValidateConfig(sim, "sim"));
}

TEST(ConfigTest, TextRoundTrip) {
  const DaemonConfig c = LoadConfig(kConfigDir / "snaked.example.conf", kEnv);
  EXPECT_TRUE(Equal(ParseConfig(ToText(c), "round-trip", kEnv), c));
}

TEST(ConfigTest, CheckConfigFileReportsAndReturnsTheExitStatus) {
  std::ostringstream out, err;
  EXPECT_EQ(CheckConfigFile(kConfigDir / "sim.conf", kEnv, out, err), 0);
  EXPECT_EQ(out.str(), (kConfigDir / "sim.conf").string() +
                           ": OK: 1 chain (sim: sim, 16 modules), 500 Hz, log state-dir/log, socket run-dir/snaked.sock\n");
  EXPECT_EQ(err.str(), "");

  const std::filesystem::path bad = std::filesystem::temp_directory_path() /
                                    ("snaked_config_test_" + std::to_string(::getpid()) + ".conf");
  {
    std::ofstream f(bad);
    f << "control {\n  rate_hz: 5000\n}\n";
  }
  std::ostringstream out2, err2;
  EXPECT_EQ(CheckConfigFile(bad, kEnv, out2, err2), 1);
  EXPECT_EQ(out2.str(), "");
  EXPECT_EQ(err2.str(), bad.string() + ":2:3: control.rate_hz = 5000 is outside [100, 1000]\n");
  std::filesystem::remove(bad);
}

TEST(ConfigTest, MutatedExampleEitherParsesValidOrThrowsANamedError) {
  std::ifstream in(kConfigDir / "snaked.example.conf");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string original = ss.str();
  static constexpr char kAlphabet[] = "{}:\"#-.0123456789 \nabcxyz_";
  Rng rng(20261218);
  int parsed = 0;
  for (int round = 0; round < 1500; ++round) {
    std::string text = original;
    const int edits = 1 + static_cast<int>(rng.Below(4));
    for (int e = 0; e < edits; ++e) {
      const size_t at = static_cast<size_t>(rng.Below(text.size()));
      const char c = kAlphabet[rng.Below(sizeof(kAlphabet) - 1)];
      switch (rng.Below(3)) {
        case 0: text[at] = c; break;
        case 1: text.insert(at, 1, c); break;
        default: text.erase(at, 1); break;
      }
    }
    try {
      const DaemonConfig c = ParseConfig(text, "fuzz.conf", kEnv);
      ++parsed;
      // What parses is complete and valid, and survives the text round trip.
      EXPECT_NO_THROW(ValidateConfig(c, "fuzz.conf")) << text;
      EXPECT_TRUE(Equal(ParseConfig(ToText(c), "again", kEnv), c)) << text;
    } catch (const std::invalid_argument& e) {
      for (const auto& line : Lines(e.what())) {
        ASSERT_EQ(line.rfind("fuzz.conf", 0), 0u) << "round " << round << ": " << line;
      }
    }
  }
  // Comments and whitespace absorb many edits: some inputs must still parse.
  EXPECT_GT(parsed, 100);
}

// ---------------------------------------------------------------------------------------------
// SIGHUP: PlanReload.

DaemonConfig Parse(std::string_view text) { return ParseConfig(text, "x", kEnv); }

std::vector<std::string> Fields(const std::vector<ConfigChange>& changes) {
  std::vector<std::string> out;
  for (const auto& c : changes) out.push_back(c.field);
  return out;
}

TEST(ReloadTest, NoChanges) {
  const DaemonConfig c = Parse(kHardware);
  const ReloadPlan plan = PlanReload(c, c);
  EXPECT_FALSE(plan.changed());
  EXPECT_EQ(plan.Describe(), "no changes");
  EXPECT_TRUE(Equal(plan.result, c));
}

TEST(ReloadTest, LiveSafeChangesApply) {
  const DaemonConfig running = Parse("");
  const DaemonConfig next = Parse(
      "log { max_age_days: 7 max_size_mb: 64 }\n"
      "estimator { rate_divider: 2 }\n"
      "cli { mode: \"0600\" group: \"robot\" }\n");
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_TRUE(plan.refused.empty()) << plan.Describe();
  EXPECT_EQ(Fields(plan.applied), (std::vector<std::string>{"estimator.rate_divider", "log.max_age_days",
                                                             "log.max_size_mb", "cli.mode", "cli.group"}));
  EXPECT_TRUE(Equal(plan.result, next));
  EXPECT_EQ(Lines(plan.Describe())[0], "applied estimator.rate_divider: 10 -> 2");
  EXPECT_EQ(Lines(plan.Describe())[1], "applied log.max_age_days: 30 -> 7");
}

// What the running daemon cannot change in place is refused with the reason, never reported
// as applied and left for later.
TEST(ReloadTest, FieldsBuiltIntoTheRunningPartsNeedARestart) {
  const DaemonConfig running = Parse("");
  const DaemonConfig next = Parse(
      "log { raw_can: true }\n"
      "estimator { outlier_threshold: 30 outlier_detection: false }\n"
      "gaits { default_gait: \"rolling\" blend_time_s: 2 }\n");
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_TRUE(plan.applied.empty()) << plan.Describe();
  EXPECT_EQ(Fields(plan.refused),
            (std::vector<std::string>{"estimator.outlier_detection", "estimator.outlier_threshold", "gaits.default_gait",
                                      "gaits.blend_time_s", "log.raw_can"}));
  EXPECT_EQ(plan.refused[0].reason, "needs a restart: the pose filter is configured at start, on its own thread");
  EXPECT_EQ(plan.refused[3].reason, "needs a restart: the gait generator is built with it at start");
  EXPECT_EQ(plan.refused[4].reason, "needs a restart: the CAN buses are wrapped for recording at start");
  EXPECT_TRUE(Equal(plan.result, running));
}

// A file that changes the control rate without a divider would change the estimator's default
// divider with it; the rate needs a restart, so the divider waits for it too.
TEST(ReloadTest, TheDefaultDividerFollowsARefusedRate) {
  const DaemonConfig running = Parse("");  // 500 Hz, divider 10
  ReloadPlan plan = PlanReload(running, Parse("control { rate_hz: 250 }"));
  EXPECT_TRUE(plan.applied.empty()) << plan.Describe();
  EXPECT_EQ(Fields(plan.refused), (std::vector<std::string>{"control.rate_hz", "estimator.rate_divider"}));
  EXPECT_EQ(plan.refused[1].reason, "needs a restart: it is the default for control.rate_hz 250, which changes only at a restart");
  EXPECT_EQ(plan.result.estimator().rate_divider(), 10u);
  // Given explicitly (not the new rate's default), it applies.
  plan = PlanReload(running, Parse("control { rate_hz: 250 } estimator { rate_divider: 2 }"));
  EXPECT_EQ(Fields(plan.applied), (std::vector<std::string>{"estimator.rate_divider"}));
}

TEST(ReloadTest, RestartOnlyChangesAreRefusedWithReasons) {
  const DaemonConfig running = Parse(kHardware);
  DaemonConfig next = running;
  next.mutable_control()->set_rate_hz(250);
  next.mutable_chains(1)->mutable_can()->set_interface("can1");
  next.mutable_cli()->set_socket_path("other.sock");
  next.mutable_estimator()->set_filter(snaked::v1::Estimator::EKF);
  next.mutable_log()->set_max_age_days(10);  // live: applies despite the refusals
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_EQ(Fields(plan.applied), (std::vector<std::string>{"log.max_age_days"}));
  EXPECT_EQ(Fields(plan.refused),
            (std::vector<std::string>{"chains[1].can.interface", "control.rate_hz", "estimator.filter",
                                      "cli.socket_path"}));
  EXPECT_EQ(plan.refused[1].reason,
            "needs a restart: the control loop's period, the gains and the buses' schedules are set at start");
  EXPECT_EQ(plan.refused[0].reason, "needs a restart: the chains are opened and discovered at start");
  EXPECT_EQ(plan.result.control().rate_hz(), 500u);
  EXPECT_EQ(plan.result.chains(1).can().interface(), "can0");
  EXPECT_EQ(plan.result.log().max_age_days(), 10u);
  const auto lines = Lines(plan.Describe());
  ASSERT_EQ(lines.size(), 5u);
  EXPECT_EQ(lines[1], "refused chains[1].can.interface: \"can0\" -> \"can1\" (needs a restart: the chains are opened "
                      "and discovered at start)");
  EXPECT_EQ(lines[2], "refused control.rate_hz: 500 -> 250 (needs a restart: the control loop's period, the gains and "
                      "the buses' schedules are set at start)");
}

TEST(ReloadTest, AddedAndRemovedChainsAreRefused) {
  const DaemonConfig running = Parse(kHardware);
  DaemonConfig next = running;
  next.mutable_chains()->RemoveLast();
  const ReloadPlan plan = PlanReload(running, next);
  ASSERT_EQ(plan.refused.size(), 1u);
  EXPECT_EQ(plan.refused[0].field, "chains[3]");
  EXPECT_EQ(plan.refused[0].after, "");
  EXPECT_NE(plan.refused[0].before.find("lab"), std::string::npos);
  EXPECT_EQ(plan.result.chains_size(), 4);
}

TEST(ReloadTest, AnotherTransportIsReportedAsAWhole) {
  const DaemonConfig running = Parse("chains { name: \"c\" sim { modules: 4 } }");
  const DaemonConfig next = Parse("chains { name: \"c\" serial { device: \"/dev/ttyS1\" } expected_modules: 4 }");
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_TRUE(plan.applied.empty());
  EXPECT_EQ(Fields(plan.refused), (std::vector<std::string>{"chains[0].sim", "chains[0].serial"}));
  EXPECT_EQ(plan.refused[0].after, "");
  EXPECT_EQ(plan.refused[1].before, "");
  EXPECT_EQ(plan.refused[1].after, "device: \"/dev/ttyS1\" baud: 1000000");
  EXPECT_TRUE(Equal(plan.result, running));
}

TEST(ReloadTest, SafetyLimitsApplyOnlyWhenTighter) {
  const DaemonConfig running = Parse("");
  const DaemonConfig tighter = Parse(
      "safety { joint_position { min_rad: -1 max_rad: 1 } joint_velocity { max_rad_s: 3.0 }\n"
      "         joint_torque { max_nm: 5 } temperature { warn_c: 70 max_c: 80 }\n"
      "         module_loss_cycles: 5 }\n"
      "gaits { max_joint_velocity_rad_s: 2.5 }");
  ReloadPlan plan = PlanReload(running, tighter);
  EXPECT_TRUE(plan.refused.empty()) << plan.Describe();
  EXPECT_EQ(plan.applied.size(), 8u);
  EXPECT_TRUE(Equal(plan.result, tighter));

  // The way back loosens every one of them: all refused.
  plan = PlanReload(tighter, running);
  EXPECT_TRUE(plan.applied.empty()) << plan.Describe();
  ASSERT_EQ(plan.refused.size(), 8u);
  for (const auto& c : plan.refused) {
    EXPECT_EQ(c.reason, "needs a restart: it loosens a safety limit (only tightening applies live)") << c.field;
  }
  EXPECT_TRUE(Equal(plan.result, tighter));
}

TEST(ReloadTest, StrategiesEStopAndLifetimeNeedARestart) {
  const DaemonConfig running = Parse("");
  const DaemonConfig next = Parse(
      "safety { joint_torque { strategy: HOLD } estop_action: ESTOP_RELEASE command_lifetime_ms: 100 }");
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_TRUE(plan.applied.empty());
  EXPECT_EQ(Fields(plan.refused), (std::vector<std::string>{"safety.joint_torque.strategy", "safety.estop_action",
                                                            "safety.command_lifetime_ms"}));
  EXPECT_EQ(plan.refused[1].reason,
            "needs a restart: e-stop actions change only at a restart, never while one may be under way");
}

TEST(ReloadTest, ModuleLossPolicyMayOnlyBecomeStricter) {
  const DaemonConfig degrade = Parse("safety { module_loss: DEGRADE }");
  const DaemonConfig stop = Parse("safety { module_loss: STOP_CHAIN }");
  EXPECT_EQ(Fields(PlanReload(degrade, stop).applied), (std::vector<std::string>{"safety.module_loss"}));
  EXPECT_EQ(Fields(PlanReload(stop, degrade).refused), (std::vector<std::string>{"safety.module_loss"}));
}

TEST(ReloadTest, InconsistentPartialReloadRefusesEverything) {
  // min_rad loosens (refused) while max_rad tightens below the running min_rad (live): the two
  // live-safe changes alone would leave min > max.
  const DaemonConfig running = Parse("log { max_age_days: 30 }");
  const DaemonConfig next = Parse("safety { joint_position { min_rad: -2 max_rad: -1.6 } }\nlog { max_age_days: 5 }");
  const ReloadPlan plan = PlanReload(running, next);
  EXPECT_TRUE(plan.applied.empty()) << plan.Describe();
  ASSERT_EQ(plan.refused.size(), 3u);
  EXPECT_TRUE(Equal(plan.result, running));
  const auto it = std::find_if(plan.refused.begin(), plan.refused.end(),
                               [](const ConfigChange& c) { return c.field == "log.max_age_days"; });
  ASSERT_NE(it, plan.refused.end());
  EXPECT_EQ(it->reason,
            "refused with the rest: the live-safe changes alone would leave an inconsistent configuration (reloaded "
            "configuration: safety.joint_position: min_rad = -1.5708 is not below max_rad = -1.6)");
}

void SchemaLeaves(const pb::Descriptor* d, const std::string& prefix, std::set<std::string>* out) {
  for (int i = 0; i < d->field_count(); ++i) {
    const pb::FieldDescriptor* fd = d->field(i);
    const std::string path = prefix.empty() ? fd->name() : prefix + "." + fd->name();
    if (!fd->is_repeated() && fd->message_type() != nullptr) {
      SchemaLeaves(fd->message_type(), path, out);
    } else {
      out->insert(path);
    }
  }
}

TEST(ReloadTest, EveryFieldOfTheSchemaHasAReloadRule) {
  std::set<std::string> leaves;
  SchemaLeaves(DaemonConfig::descriptor(), "", &leaves);
  const auto rules = ReloadRuleFields();
  const std::set<std::string> ruled(rules.begin(), rules.end());
  EXPECT_EQ(leaves, ruled);
}

}  // namespace
}  // namespace snake::daemon
