// End to end: the snaked binary, emulator processes (snake-sim) and the CLI protocol (the
// library snakectl is built on), as issue 8 lists them:
//   - start, discover, number and arm on UDP (the emulator in the daemon, and in a separate
//     process) and on the cross-process virtual CAN bus (snake-sim's CAN hub); the demo
//     mission to its end; the log's contents in sqlite;
//   - the e-stop from the CLI and from SIGUSR1;
//   - kill -9 of snaked: the emulated modules' own lifetime watchdogs fire within their
//     command lifetime (read back from the modules by a fresh discovery), and the sqlite file
//     passes PRAGMA integrity_check;
//   - a module dies mid-gait: the loop goes on degraded, the event is logged, the mission's
//     fault handler runs;
//   - a second client is refused while a lease is held; bad CLI input and a bad configuration
//     give clear errors and the daemon keeps running; sd_notify against a fake NOTIFY_SOCKET.
// Each test uses its own loopback addresses, ports and directory, so they run in parallel.
#include <fcntl.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "fake_notify_socket.h"
#include "snaked_e2e_fixture.h"
#include "snake/daemon/candump_log.h"
#include "snake/daemon/cli_client.h"
#include "snake/drivers/canopen_master.h"
#include "snake/drivers/discovery.h"
#include "snake/drivers/meta_group.h"
#include "snake/drivers/registry.h"
#include "snake/drivers/tcp_client.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/vcan_sim/transports.h"

namespace snake::daemon {
namespace {

namespace fs = std::filesystem;
using snaked::v1::Reply;
using snaked::v1::Request;
using namespace std::chrono_literals;

// The README's demo, through the binary: the emulator in snaked's process over UDP, the pole
// world, the demo mission to its end, sd_notify to a fake NOTIFY_SOCKET, and the log.
TEST_F(SnakedE2e, TheDemoMissionRunsToItsEndAndIsInTheLog) {
  FakeNotifySocket notify;
  ASSERT_TRUE(notify.bound());
  const fs::path conf = Write("demo.conf", "chains { name: \"sim\" sim { modules: 16 seed: 1 link: UDP "
                                          "udp_first_address: \"127.0.1.10\" udp_port: 17110 scenario_file: \"" +
                                              std::string(SNAKE_SOURCE_DIR) + "/missions/demo.scenario\" } }\n" +
                                              CliSection());
  std::vector<std::string> env = Env();
  env.push_back(std::string("NOTIFY_SOCKET=") + std::getenv("NOTIFY_SOCKET"));
  Process snaked({SNAKED_BINARY, "--config", conf.string(), "--mission",
                  std::string(SNAKE_SOURCE_DIR) + "/missions/demo.mission", "--exit-after-mission"},
                 dir_, "snaked", env);
  const int status = snaked.Wait(120s);
  ASSERT_EQ(status, 0) << snaked.err();
  const std::string out = snaked.out();
  EXPECT_NE(out.find("16 modules discovered and numbered"), std::string::npos) << out;
  EXPECT_NE(out.find("demo.mission completed"), std::string::npos) << out;
  EXPECT_NE(out.find("estimator (ssukf): healthy"), std::string::npos) << out;
  // sd_notify: READY=1 after discovery, STATUS= lines, STOPPING=1 at the end.
  std::string all;
  for (std::string m = notify.TryReceive(); !m.empty(); m = notify.TryReceive()) all += m + "\n";
  EXPECT_NE(all.find("READY=1"), std::string::npos) << all;
  EXPECT_NE(all.find("STATUS=discovering chain 'sim'"), std::string::npos) << all;
  EXPECT_NE(all.find("STOPPING=1"), std::string::npos) << all;
  EXPECT_LT(all.find("STATUS=discovering"), all.find("READY=1"));
  // The log.
  const std::string db = Db();
  EXPECT_EQ(Query(db, "PRAGMA integrity_check"), "ok\n");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM manifest"), 16);
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(DISTINCT module) FROM feedback"), 15);
  // 18 s of mission at the log's 100 Hz, 16 modules.
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM feedback"), 18 * 100 * 16);
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM commands"), 18 * 100 * 16);
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM estimates WHERE healthy = 1"), 100);
  EXPECT_EQ(Query(db, "SELECT DISTINCT gait FROM gait_parameters ORDER BY gait"),
            "pole_climbing\nsidewinding\nslithering\n");
  // Curvature compliance on the 1.2 rad pole: the commanded amplitude settles at A_hat + rho,
  // about 1.2 + 0.1 (the contact holds A_hat near the pole's amplitude).
  const double a_end = QueryNumber(db, "SELECT p0 FROM gait_parameters WHERE gait = 'pole_climbing' ORDER BY id DESC LIMIT 1");
  EXPECT_GT(a_end, 1.2);
  EXPECT_LT(a_end, 1.4);
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE kind = 'mission_line' AND text LIKE '%demo.mission completed'"), 1);
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE kind = 'state_change' AND text = 'state ready -> armed'"), 1);
  // The modules' IMUs are in the log (schema version 2), and snake-estimate reads the log as a
  // sensor log: one estimate row per logged time step, every one of them a filter step that ran.
  const double rows = QueryNumber(db, "SELECT COUNT(*) FROM feedback");
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM feedback WHERE accel_z_m_s2 IS NOT NULL AND gyro_z_rad_s IS NOT "
                            "NULL"),
            0.9 * rows);
  // A unit gravity-sized accelerometer reading: the IMU columns hold the IMU, not some other field.
  // (sqlite's sqrt() is optional: the mean squared norm against (9.0 m/s^2)^2 ... (10.6 m/s^2)^2.)
  const double g2 = QueryNumber(db, "SELECT AVG(accel_x_m_s2 * accel_x_m_s2 + accel_y_m_s2 * accel_y_m_s2 + "
                                    "accel_z_m_s2 * accel_z_m_s2) FROM feedback");
  EXPECT_GT(g2, 9.0 * 9.0);
  EXPECT_LT(g2, 10.6 * 10.6);
  const fs::path est = dir_ / "estimates_from_log.csv";
  Process estimate({SNAKE_ESTIMATE_BINARY, db, "--profile", "refined", "--out", est.string()}, dir_, "snake-estimate",
                   Env());
  ASSERT_EQ(estimate.Wait(120s), 0) << estimate.err();
  std::ifstream in(est);
  std::string line;
  long estimate_rows = -1, ok_rows = 0;  // -1: the header
  while (std::getline(in, line)) {
    ++estimate_rows;
    if (line.find(",ok,") != std::string::npos) ++ok_rows;
  }
  EXPECT_EQ(estimate_rows, static_cast<long>(QueryNumber(db, "SELECT COUNT(DISTINCT time_s) FROM feedback")));
  EXPECT_GT(ok_rows, estimate_rows * 9 / 10) << estimate.err();
  EXPECT_NE(estimate.err().find("snake-estimate: ssukf over 16 modules"), std::string::npos) << estimate.err();
}

// snake-sim in its own process, snaked discovering it over UDP; the lease, bad input, the
// e-stop from the CLI and SIGUSR1; then kill -9 and the modules' watchdogs.
TEST_F(SnakedE2e, LeaseEStopBadInputAndKill9AgainstASeparateEmulator) {
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--udp", "127.0.2.10", "--udp-port", "17120", "--discovery-port",
               "17121", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(300ms);
  const fs::path conf = Write("udp.conf",
                              "chains { name: \"body\" expected_modules: 16 udp { addresses: \"127.0.2.10-25\" "
                              "port: 17120 discovery_port: 17121 local_address: \"127.0.0.1\" } }\n" +
                                  CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().chains(0).modules(), 16u);
  EXPECT_EQ(ready.status().chains(0).transport(), "udp");
  EXPECT_EQ(ready.status().state(), snaked::v1::STATE_IDLE);

  // alice starts a gait and holds the lease; bob is refused with her name.
  Request gait;
  gait.mutable_gait()->set_name("slithering");
  (*gait.mutable_gait()->mutable_parameters())["amplitude"] = 0.4;
  cli::Connection alice(Socket());
  gait.set_client("alice@bench");
  alice.Send(gait);
  Reply r;
  ASSERT_TRUE(alice.Receive(&r));
  ASSERT_TRUE(r.ok()) << r.error().message();
  const Reply refused = Ask(gait, "bob@laptop");
  EXPECT_FALSE(refused.ok());
  EXPECT_EQ(refused.error().code(), snaked::v1::ERROR_LEASE_HELD);
  EXPECT_NE(refused.error().message().find("alice@bench"), std::string::npos) << refused.error().message();

  // Bad input: the daemon says what is wrong and keeps running.
  Request bad_gait;
  bad_gait.mutable_gait()->set_name("moonwalk");
  const Reply bg = AskOn(alice, bad_gait, "alice@bench");
  EXPECT_EQ(bg.error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);
  EXPECT_NE(bg.error().message().find("unknown gait 'moonwalk'"), std::string::npos);
  Request bad_statement;
  bad_statement.mutable_statement()->set_text("log \"x\" +");
  const Reply bs = Ask(bad_statement);
  EXPECT_EQ(bs.error().code(), snaked::v1::ERROR_BAD_MISSION);
  EXPECT_NE(bs.error().diagnostics().find("<prompt>:1:"), std::string::npos) << bs.error().diagnostics();
  Request bad_run;
  bad_run.mutable_run()->set_text("gait slithering amplitude = 3s\n");
  bad_run.mutable_run()->set_name("bad.mission");
  const Reply br = AskOn(alice, bad_run, "alice@bench");
  EXPECT_EQ(br.error().code(), snaked::v1::ERROR_BAD_MISSION);
  EXPECT_NE(br.error().diagnostics().find("bad.mission:1:"), std::string::npos) << br.error().diagnostics();
  std::this_thread::sleep_for(1s);
  Reply moving = Ask(StatusRequest());
  ASSERT_TRUE(moving.ok());
  EXPECT_EQ(moving.status().state(), snaked::v1::STATE_MOVING);
  EXPECT_EQ(moving.status().chains(0).gait(), "slithering");

  // The e-stop is a safety command: bob may give it while alice holds the lease.
  Request estop;
  estop.mutable_estop();
  EXPECT_TRUE(Ask(estop, "bob@laptop").ok());
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_ESTOP);
  Request clear;
  clear.mutable_clear_faults();
  // clear needs the lease: bob is refused, alice may.
  EXPECT_EQ(Ask(clear, "bob@laptop").error().code(), snaked::v1::ERROR_LEASE_HELD);
  EXPECT_TRUE(AskOn(alice, clear, "alice@bench").ok());
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_IDLE);  // ready, not re-armed
  snaked.Signal(SIGUSR1);
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_ESTOP);
  EXPECT_TRUE(AskOn(alice, clear, "alice@bench").ok());
  std::this_thread::sleep_for(200ms);

  // Move again (alice still holds the lease), then kill -9 in the middle of the gait.
  alice.Send(gait);
  ASSERT_TRUE(alice.Receive(&r));
  ASSERT_TRUE(r.ok()) << r.error().message();
  std::this_thread::sleep_for(1500ms);
  // The telemetry time now; the log commits a batch every 50 ms, so 300 ms later everything up
  // to it is on disk when the kill comes.
  double t_before_kill = 0;
  {
    cli::Connection w(Socket());
    Request watch;
    watch.mutable_watch()->set_rate_hz(10);
    watch.mutable_watch()->set_count(1);
    watch.mutable_watch()->add_fields("chain.count");
    watch.set_client("watcher");
    w.Send(watch);
    Reply s;
    ASSERT_TRUE(w.Receive(&s));
    t_before_kill = s.sample().time_s();
  }
  std::this_thread::sleep_for(300ms);
  snaked.Signal(SIGKILL);
  EXPECT_EQ(snaked.Wait(5s), -1000 - SIGKILL);
  const auto killed = std::chrono::steady_clock::now();
  // Ask the modules: each reports its own lifetime watchdog fired (250 ms default lifetime).
  std::this_thread::sleep_for(300ms);
  drivers::UdpLink::Options lo;
  lo.local_address = "127.0.0.1";
  drivers::UdpLink link(lo);
  drivers::DiscoveryOptions d;
  d.groups.clear();
  d.addresses = {drivers::ParseAddressRange("127.0.2.10-25:17120")};
  d.discovery_port = 17121;
  d.module_port = 17120;
  d.expected_count = 16;
  drivers::Registry registry;
  const drivers::DiscoveryResult found = drivers::Discover(link, d);
  drivers::RefreshRegistry(registry, found, 16);
  drivers::MetaGroup probe(&link, drivers::MetaGroup::MembersFrom(registry));
  std::vector<drivers::JointCommand> none(16);
  std::vector<drivers::JointFeedback> fb(16);
  const int64_t now = drivers::MonotonicClock::Instance().NowNs();
  const drivers::CycleResult cr = probe.Cycle(none, now + 50'000'000, fb);
  EXPECT_EQ(cr.fresh, 16);
  for (int i = 0; i < 16; ++i) EXPECT_TRUE(fb[static_cast<std::size_t>(i)].command_expired) << "module " << i;
  EXPECT_LT(std::chrono::steady_clock::now() - killed, 2s);
  // The log survived: integrity, and only the last batch (50 ms) or the rings can be missing.
  EXPECT_EQ(Query(Db(), "PRAGMA integrity_check"), "ok\n");
  EXPECT_GT(QueryNumber(Db(), "SELECT COUNT(*) FROM feedback"), 1000);
  // At most the last batch (and what the rings held) is lost: the rows up to 300 ms before
  // the kill are there.
  EXPECT_GE(QueryNumber(Db(), "SELECT MAX(time_s) FROM feedback"), t_before_kill) << t_before_kill;
  EXPECT_GE(QueryNumber(Db(), "SELECT COUNT(*) FROM events WHERE text LIKE '%e-stop engaged%'"), 2);
  // Both e-stops (CLI and SIGUSR1) reached all 16 modules in the cycle that engaged them,
  // within two 2 ms periods of the request (the request lands anywhere in a period, then the
  // controller and supervisor run; the time is taken as that cycle's group I/O starts sending).
  const std::string estops = Query(Db(), "SELECT text FROM events WHERE text LIKE 'e-stop written to%'");
  EXPECT_EQ(QueryNumber(Db(), "SELECT COUNT(*) FROM events WHERE text LIKE 'e-stop written to 16 of 16 modules%'"), 2)
      << estops;
  for (std::size_t at = estops.find(" us after"); at != std::string::npos; at = estops.find(" us after", at + 1)) {
    const std::size_t from = estops.rfind(' ', at - 1) + 1;
    EXPECT_LT(std::stod(estops.substr(from, at - from)), 4000.0) << estops;
  }
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// The cross-process virtual CAN bus: snake-sim's hub, snaked numbering the chain by LSS and
// running the CAN group every 5th cycle of its 500 Hz loop (100 Hz within the bus budget).
TEST_F(SnakedE2e, DiscoverNumberAndArmOverTheCrossProcessCanBus) {
  const std::string hub = (dir_ / "can.hub").string();
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--can-hub", hub, "--status-period", "60"}, dir_, "sim");
  for (int i = 0; i < 50 && !fs::exists(hub); ++i) std::this_thread::sleep_for(100ms);
  ASSERT_TRUE(fs::exists(hub)) << sim.err();
  const fs::path conf = Write("can.conf", "chains { name: \"can\" expected_modules: 16 discovery_timeout_s: 10 can { hub_socket: \"" +
                                              hub + "\" cycle_divider: 5 } }\nlog { raw_can: true }\n" + CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked, 60s);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().chains(0).transport(), "can-hub");
  EXPECT_EQ(ready.status().chains(0).modules(), 16u);
  EXPECT_EQ(ready.status().state(), snaked::v1::STATE_IDLE);
  Request chain;
  chain.mutable_chain();
  const Reply c = Ask(chain);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c.chain().chains(0).serials_size(), 16);
  EXPECT_TRUE(c.chain().chains(0).manifest_ok());
  Request gait;
  gait.mutable_gait()->set_name("rolling");
  const Reply g = Ask(gait);
  ASSERT_TRUE(g.ok()) << g.error().message();
  std::this_thread::sleep_for(2s);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_MOVING);
  // Module gains go by SDO on CAN, written from the cycle while the gait runs.
  Request gains;
  gains.mutable_statement()->set_text("gains kp = 20Nm/rad, kd = 0.2Nm*s/rad");
  const Reply gr = Ask(gains);
  EXPECT_TRUE(gr.ok()) << gr.error().message() << gr.error().diagnostics();
  std::this_thread::sleep_for(1s);
  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(15s), 0) << snaked.err();
  EXPECT_EQ(QueryNumber(Db(), "SELECT COUNT(*) FROM events WHERE text = 'module gains taken by all 16 modules'"), 2)
      << Query(Db(), "SELECT text FROM events");
  {
    // The modules hold them: read back by SDO over the hub, as any CANopen tool would.
    auto bus = std::make_shared<vcan_sim::UnixCanClient>(hub);
    drivers::CanopenMaster reader(*bus, drivers::MonotonicClock::Instance());
    reader.set_sdo_timeout(0.2);
    for (uint8_t node = 1; node <= 16; ++node) {
      std::array<uint8_t, 4> kp{}, kd{};
      ASSERT_TRUE(reader.Upload(node, protocol::od::kPositionGains, 1, kp).ok()) << int{node};
      ASSERT_TRUE(reader.Upload(node, protocol::od::kPositionGains, 3, kd).ok()) << int{node};
      EXPECT_FLOAT_EQ(static_cast<float>(protocol::od::DecodeNumber(protocol::od::Type::kReal32, kp.data())), 20.0f);
      EXPECT_FLOAT_EQ(static_cast<float>(protocol::od::DecodeNumber(protocol::od::Type::kReal32, kd.data())), 0.2f);
    }
  }
  EXPECT_NE(snaked.err().find("CAN on"), std::string::npos) << snaked.err();
  // The CAN group runs every 5th cycle and its replies take 5-7 ms of the emulated 1 Mbit/s
  // bus: split phase, the 500 Hz loop keeps its period. Waiting for them inside the cycle
  // overran every group cycle (20 % of the cycles); a loaded machine costs well under 5 %.
  {
    const std::string err = snaked.out() + snaked.err();  // the summary is on stdout
    const size_t at = err.find("control loop: 500 Hz, ");
    ASSERT_NE(at, std::string::npos) << err;
    unsigned long long cycles = 0, overruns = 0;
    ASSERT_EQ(std::sscanf(err.c_str() + at, "control loop: 500 Hz, %llu cycles, %llu overruns", &cycles, &overruns), 2)
        << err.substr(at, 120);
    EXPECT_GT(cycles, 900u);
    EXPECT_LT(static_cast<double>(overruns), 0.05 * static_cast<double>(cycles)) << err.substr(at, 200);
  }
  EXPECT_EQ(Query(Db(), "PRAGMA integrity_check"), "ok\n");
  // The raw CAN log (log.raw_can): candump -l lines of the hub's frames, LSS, SDO and the
  // cyclic SYNC (0x080) and PDOs among them, every one parseable.
  std::ifstream raw(dir_ / "state" / "log" / "can.log");
  int lines = 0, syncs = 0, lss = 0;
  for (std::string line; std::getline(raw, line);) {
    const CandumpParse p = ParseCandumpLine(line);
    ASSERT_TRUE(p.ok) << line << ": " << p.error;
    EXPECT_EQ(p.interface, "vcan_hub");
    ++lines;
    syncs += p.frame.id == 0x080;
    lss += p.frame.id == 0x7e5 || p.frame.id == 0x7e4;
  }
  EXPECT_GT(syncs, 100) << lines << " lines";
  EXPECT_GT(lss, 16);
  // Rolling moved every module (the log samples at 100 Hz).
  EXPECT_GT(QueryNumber(Db(), "SELECT MIN(span) FROM (SELECT MAX(position_rad) - MIN(position_rad) AS span FROM "
                              "feedback GROUP BY module)"),
            0.3);
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// A TCP chain (tcp { addresses }) against an emulator in another process: discovered over a
// stream per module, numbered, armed and moved, with every module's feedback in the log.
TEST_F(SnakedE2e, DiscoverNumberAndArmOverTcpAgainstASeparateEmulator) {
  // --udp only places the modules on 127.0.7.10-25; the daemon speaks TCP to them.
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--udp", "127.0.7.10", "--udp-port", "17170", "--discovery-port",
               "17171", "--tcp", "--tcp-port", "17172", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(300ms);
  const fs::path conf = Write("tcp.conf",
                              "chains { name: \"tether\" expected_modules: 16 tcp { addresses: \"127.0.7.10-25\" "
                              "port: 17172 } }\n" + CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().chains(0).transport(), "tcp");
  EXPECT_EQ(ready.status().chains(0).modules(), 16u);
  EXPECT_EQ(ready.status().state(), snaked::v1::STATE_IDLE);
  Request gait;
  gait.mutable_gait()->set_name("rolling");
  const Reply g = Ask(gait);
  ASSERT_TRUE(g.ok()) << g.error().message();
  std::this_thread::sleep_for(2s);
  const Reply moving = Ask(StatusRequest());
  EXPECT_EQ(moving.status().state(), snaked::v1::STATE_MOVING);
  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(15s), 0) << snaked.err();
  EXPECT_NE(snaked.err().find("discovered 16 modules over tcp"), std::string::npos) << snaked.err();
  const std::string db = Db();
  EXPECT_EQ(Query(db, "PRAGMA integrity_check"), "ok\n");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM manifest WHERE address LIKE 'tcp:127.0.7.%:17172'"), 16)
      << Query(db, "SELECT address FROM manifest");
  // Rolling moved every module (the log samples at 100 Hz), and feedback came back from all.
  EXPECT_GT(QueryNumber(db, "SELECT MIN(span) FROM (SELECT MAX(position_rad) - MIN(position_rad) AS span FROM "
                            "feedback GROUP BY module)"),
            0.3);
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(DISTINCT module) FROM feedback WHERE accel_z_m_s2 IS NOT NULL"), 16);
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// One snake on two chains: snake-sim's 16 modules on two address blocks (7 + 9), the front
// chain over UDP and the rear over TCP. snaked numbers each chain as a segment, checks that they
// join in the configured order, and drives them as one body: the demo's rolling gait moves
// every module, the e-stop reaches all 16 in its cycle, and the log numbers them 0..15.
TEST_F(SnakedE2e, OneSnakeOnAUdpAndATcpChainRunsAsOneBody) {
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--address-blocks", "7,9", "--udp", "127.0.11.10", "--udp-port",
               "17210", "--discovery-port", "17211", "--tcp", "--tcp-port", "17212", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(300ms);
  const std::string front =
      "chains { name: \"front\" expected_modules: 7 udp { addresses: \"127.0.11.10-16\" port: 17210 "
      "discovery_port: 17211 local_address: \"127.0.0.1\" } }\n";
  const std::string rear =
      "chains { name: \"rear\" expected_modules: 9 tcp { addresses: \"127.0.11.17-25\" port: 17212 } }\n";
  const fs::path conf = Write("two.conf", front + rear + CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  ASSERT_EQ(ready.status().chains_size(), 2);
  EXPECT_EQ(ready.status().chains(0).transport(), "udp");
  EXPECT_EQ(ready.status().chains(0).modules(), 7u);
  EXPECT_EQ(ready.status().chains(1).transport(), "tcp");
  EXPECT_EQ(ready.status().chains(1).modules(), 9u);
  Request chain;
  chain.mutable_chain();
  const Reply c = Ask(chain);
  ASSERT_EQ(c.chain().chains_size(), 2);
  EXPECT_EQ(c.chain().joins(), "");
  EXPECT_EQ(c.chain().chains(1).first_module(), 7u);
  Request modules;
  modules.mutable_modules();
  const Reply m = Ask(modules);
  ASSERT_EQ(m.modules().modules_size(), 16);
  for (int i = 0; i < 16; ++i) {
    EXPECT_EQ(m.modules().modules(i).index(), static_cast<uint32_t>(i));
    EXPECT_EQ(m.modules().modules(i).chain(), i < 7 ? "front" : "rear");
    EXPECT_EQ(m.modules().modules(i).chain_index(), static_cast<uint32_t>(i < 7 ? i : i - 7));
  }
  EXPECT_EQ(m.modules().modules(0).type(), "head");
  EXPECT_EQ(m.modules().modules(15).type(), "tail");
  Request only_rear;
  only_rear.mutable_modules()->set_chain("rear");
  EXPECT_EQ(Ask(only_rear).modules().modules_size(), 9);

  Request gait;
  gait.mutable_gait()->set_name("rolling");
  const Reply g = Ask(gait);
  ASSERT_TRUE(g.ok()) << g.error().message();
  std::this_thread::sleep_for(2s);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_MOVING);
  Request estop;
  estop.mutable_estop();
  ASSERT_TRUE(Ask(estop).ok());
  std::this_thread::sleep_for(300ms);
  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(15s), 0) << snaked.err();
  EXPECT_NE(snaked.err().find("the 2 chains join into one snake of 16 modules"), std::string::npos) << snaked.err();
  const std::string db = Db();
  EXPECT_EQ(Query(db, "PRAGMA integrity_check"), "ok\n");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text LIKE 'e-stop written to 16 of 16 modules%'"), 1)
      << Query(db, "SELECT text FROM events");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM manifest WHERE address LIKE 'front/udp:127.0.11.%' AND module < 7"), 7)
      << Query(db, "SELECT module, address FROM manifest");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM manifest WHERE address LIKE 'rear/tcp:127.0.11.%' AND module >= 7"), 9)
      << Query(db, "SELECT module, address FROM manifest");
  // Rolling moved every module of both chains, and feedback came back from all 16.
  EXPECT_GT(QueryNumber(db, "SELECT MIN(span) FROM (SELECT MAX(position_rad) - MIN(position_rad) AS span FROM "
                            "feedback GROUP BY module)"),
            0.3);
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(DISTINCT module) FROM feedback WHERE accel_z_m_s2 IS NOT NULL"), 16);
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// The same two chains configured the wrong way round: each numbers as a segment, but the
// neighbour links show the head end on the second chain, so the snake is never armed and the
// refusal says why.
TEST_F(SnakedE2e, TwoChainsThatDoNotJoinAsConfiguredAreNotArmed) {
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--address-blocks", "7,9", "--udp", "127.0.12.10", "--udp-port",
               "17220", "--discovery-port", "17221", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(300ms);
  const auto udp = [](const std::string& name, int modules, const std::string& range) {
    return "chains { name: \"" + name + "\" expected_modules: " + std::to_string(modules) + " udp { addresses: \"" +
           range + "\" port: 17220 discovery_port: 17221 local_address: \"127.0.0.1\" } }\n";
  };
  const fs::path conf = Write("swapped.conf", udp("rear", 9, "127.0.12.17-25") + udp("front", 7, "127.0.12.10-16") +
                                                  CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().state(), snaked::v1::STATE_IDLE);
  Request chain;
  chain.mutable_chain();
  const std::string joins = Ask(chain).chain().joins();
  EXPECT_NE(joins.find("chain 'rear' is first"), std::string::npos) << joins;
  Request gait;
  gait.mutable_gait()->set_name("rolling");
  const Reply refused = Ask(gait);
  EXPECT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message().find("the snake's head end is on another chain"), std::string::npos)
      << refused.error().message();
  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(15s), 0) << snaked.err();
  EXPECT_NE(snaked.err().find("the chains do not join as configured"), std::string::npos) << snaked.err();
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// A mission's `gains` reach every module: snaked (over UDP) sends them with its cycles until
// each module has taken them, and the modules' own settings echo says so afterwards (read over
// TCP from the emulator in its own process).
TEST_F(SnakedE2e, AMissionsGainsAreTakenByEveryModule) {
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--udp", "127.0.8.10", "--udp-port", "17180", "--discovery-port",
               "17181", "--tcp", "--tcp-port", "17182", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(300ms);
  const fs::path conf = Write("gains.conf",
                              "chains { name: \"body\" expected_modules: 16 udp { addresses: \"127.0.8.10-25\" "
                              "port: 17180 discovery_port: 17181 local_address: \"127.0.0.1\" } }\n" + CliSection());
  const fs::path mission = Write("gains.mission", "mission \"gains\" timeout 30s\n"
                                                  "gains kp = 20Nm/rad, kd = 0.2Nm*s/rad\n"
                                                  "wait 1s\n");
  Process snaked({SNAKED_BINARY, "--config", conf.string(), "--mission", mission.string(), "--exit-after-mission"}, dir_,
                 "snaked", Env());
  ASSERT_EQ(snaked.Wait(60s), 0) << snaked.err();
  const std::string db = Db();
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains sent to 16 modules: kp 20 "
                            "N*m/rad, kd 0.2 N*m*s/rad'"),
            1)
      << Query(db, "SELECT text FROM events");
  // At start (the configured gains, 5 / 0 / 0.5) and after the mission's.
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains sent to 16 modules: kp 5 N*m/rad, "
                            "kd 0 N*m*s/rad'"),
            1)
      << Query(db, "SELECT text FROM events");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains taken by all 16 modules'"), 2)
      << Query(db, "SELECT text FROM events");
  for (int i = 0; i < 16; ++i) {
    drivers::TcpConfigClient client("127.0.8." + std::to_string(10 + i), 17182);
    ASSERT_FALSE(client.Connect()) << client.peer();
    const snake::v1::Info info = client.ReadInfo();
    EXPECT_FLOAT_EQ(info.gains().position().kp(), 20.0f) << client.peer();
    EXPECT_FLOAT_EQ(info.gains().position().kd(), 0.2f) << client.peer();
    EXPECT_FLOAT_EQ(info.gains().velocity().kp(), 0.5f) << "the configured default: " << client.peer();
  }
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0);
}

// A mission's torque motion (Ch. 9 roll-in-shape) from a bent posture: the modules get the
// motion's gains (no position loop, the small velocity gain), the loop commands torques from
// the measured shape, the shape rolls, and at `stop` the position gaits' gains go back out.
TEST_F(SnakedE2e, AMissionsTorqueMotionRunsAndItsEndRestoresTheGains) {
  const fs::path mission = Write("roll.mission", R"(mission "roll" timeout 1min
gait rolling_helix amplitude = 0.5rad, temporal_frequency = 0.1Hz
wait 3s
motion roll_in_shape nu = 1.5Nm/rad, max_torque = 5Nm
wait 2s
stop
wait 0.5s
)");
  const fs::path conf = Write("roll.conf", "chains { name: \"sim\" sim { link: UDP udp_first_address: \"127.0.9.10\" "
                                           "udp_port: 17190 } }\n" + CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string(), "--mission", mission.string(), "--exit-after-mission"}, dir_,
                 "snaked", Env());
  ASSERT_EQ(snaked.Wait(60s), 0) << snaked.err();
  EXPECT_NE(snaked.out().find("roll.mission completed"), std::string::npos) << snaked.out();
  const std::string db = Db();
  const std::string events = Query(db, "SELECT text FROM events");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains sent to 16 modules: kp 0 N*m/rad, "
                            "kd unchanged N*m*s/rad'"),
            1)
      << events;
  // At start and at the motion's end.
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains sent to 16 modules: kp 5 N*m/rad, "
                            "kd 0 N*m*s/rad'"),
            2)
      << events;
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text = 'module gains taken by all 16 modules'"), 3) << events;
  // While it ran the commands were torques (mode 3) and not all zero: the helix's bend drove them.
  const double t0 = QueryNumber(db, "SELECT MIN(time_s) FROM commands WHERE mode = 3");
  EXPECT_GT(t0, 2.5);
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM commands WHERE mode = 3"), 16 * 100 * 1.5);
  EXPECT_GT(QueryNumber(db, "SELECT MAX(ABS(torque_Nm)) FROM commands WHERE mode = 3"), 0.1);
  EXPECT_LE(QueryNumber(db, "SELECT MAX(ABS(torque_Nm)) FROM commands WHERE mode = 3"), 5.0 + 1e-6);
  // The shape rolled under the torques: some joint moved by more than 0.1 rad in the motion.
  EXPECT_GT(QueryNumber(db, "SELECT MAX(span) FROM (SELECT MAX(position_rad) - MIN(position_rad) AS span FROM feedback "
                            "WHERE time_s > " + std::to_string(t0 + 0.2) + " AND time_s < " + std::to_string(t0 + 2.0) +
                            " GROUP BY module)"),
            0.1);
  // After the stop the chain holds position again.
  EXPECT_GT(QueryNumber(db, "SELECT COUNT(*) FROM commands WHERE mode = 1 AND time_s > " + std::to_string(t0 + 2.2)), 0);
}

// Module 5 dies mid-gait (the emulator's scheduled fault): with module_loss DEGRADE the loop
// goes on for the other 15, the loss is an event in the log, and the mission's fault handler runs.
TEST_F(SnakedE2e, AModuleDiesMidGaitTheLoopDegradesAndTheFaultHandlerRuns) {
  const fs::path scenario = Write("death.scenario", "faults { at_s: 6 death { modules: 5 } }\n");
  const fs::path mission = Write("lost.mission", R"(mission "lost" timeout 1min
on fault module_lost {
  log "handler: lost module", event.module
  resume
}
gait slithering amplitude = 0.3rad, temporal_frequency = 0.5Hz
wait 8s
stop
)");
  const fs::path conf = Write("lost.conf",
                              "chains { name: \"sim\" sim { link: UDP udp_first_address: \"127.0.3.10\" udp_port: 17130 "
                              "scenario_file: \"" + scenario.string() + "\" } }\n"
                              "cli { group: \"\" }\n" + SafetySection("module_loss: DEGRADE "));
  Process snaked({SNAKED_BINARY, "--config", conf.string(), "--mission", mission.string(), "--exit-after-mission"}, dir_,
                 "snaked", Env());
  ASSERT_EQ(snaked.Wait(60s), 0) << snaked.err();
  const std::string db = Db();
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE kind = 'fault' AND text LIKE 'module 5 lost%'"), 1)
      << Query(db, "SELECT text FROM events");
  // The language numbers modules from 1.
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text LIKE '%handler: lost module 6%'"), 1)
      << Query(db, "SELECT text FROM events");
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM events WHERE text LIKE '%lost.mission completed'"), 1);
  // The others kept moving after the loss; module 5 got no command after it.
  const double lost_at = QueryNumber(db, "SELECT time_s FROM events WHERE text LIKE 'module 5 lost%'");
  const double t = lost_at + 1;
  EXPECT_GT(QueryNumber(db, "SELECT MAX(position_rad) - MIN(position_rad) FROM feedback WHERE module = 4 AND time_s > " +
                                std::to_string(t)),
            0.2);
  EXPECT_EQ(QueryNumber(db, "SELECT COUNT(*) FROM commands WHERE module = 5 AND time_s > " + std::to_string(t)), 0);
}

// A chain that differs from its manifest (other modules: another seed) is never armed, with
// the reason; `snakectl chain accept` takes the chain as it is, and the next command arms it.
TEST_F(SnakedE2e, AChainThatDiffersFromItsManifestIsNotArmedUntilAccepted) {
  const auto conf = [&](int seed) {
    return Write("seed" + std::to_string(seed) + ".conf",
                 "chains { name: \"sim\" sim { link: UDP seed: " + std::to_string(seed) +
                     " udp_first_address: \"127.0.5.10\" udp_port: 17150 } }\n" + CliSection());
  };
  Process first({SNAKED_BINARY, "--config", conf(1).string(), "--run-for", "2"}, dir_, "first", Env());
  ASSERT_EQ(first.Wait(30s), 0) << first.err();
  ASSERT_TRUE(fs::exists(dir_ / "state" / "manifests" / "sim.manifest"));
  Process snaked({SNAKED_BINARY, "--config", conf(2).string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().state(), snaked::v1::STATE_IDLE);
  Request chain;
  chain.mutable_chain();
  EXPECT_FALSE(Ask(chain).chain().chains(0).manifest_ok());
  cli::Connection op(Socket());
  Request gait;
  gait.mutable_gait()->set_name("rolling");
  const Reply refused = AskOn(op, gait, "operator");
  EXPECT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message().find("differs from its manifest"), std::string::npos) << refused.error().message();
  Request accept;
  accept.mutable_chain()->set_accept(true);
  const Reply accepted = AskOn(op, accept, "operator");
  ASSERT_TRUE(accepted.ok()) << accepted.error().message();
  EXPECT_TRUE(Ask(chain).chain().chains(0).manifest_ok());
  const Reply moving = AskOn(op, gait, "operator");
  ASSERT_TRUE(moving.ok()) << moving.error().message();
  std::this_thread::sleep_for(1s);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_MOVING);

  // The other reads and the prompt, while it rolls.
  Request modules;
  modules.mutable_modules();
  const Reply m = Ask(modules);
  ASSERT_EQ(m.modules().modules_size(), 16);
  for (int i = 0; i < 16; ++i) EXPECT_EQ(m.modules().modules(i).index(), static_cast<uint32_t>(i));
  {
    cli::Connection w(Socket());
    Request watch;
    watch.mutable_watch()->set_rate_hz(20);
    watch.mutable_watch()->set_count(3);
    watch.mutable_watch()->add_fields("chain.count");
    watch.mutable_watch()->add_fields("module[1].position");
    watch.set_client("watcher");
    w.Send(watch);
    for (int k = 1; k <= 3; ++k) {
      Reply s;
      ASSERT_TRUE(w.Receive(&s));
      ASSERT_TRUE(s.ok()) << s.error().message();
      EXPECT_EQ(s.sample().seq(), static_cast<uint64_t>(k));
      EXPECT_EQ(s.sample().values().at("chain.count"), 16.0);
      EXPECT_EQ(s.sample().last(), k == 3);
    }
    Request bad_watch = watch;
    bad_watch.mutable_watch()->clear_fields();
    bad_watch.mutable_watch()->add_fields("module[1].temprature");
    w.Send(bad_watch);
    Reply b;
    ASSERT_TRUE(w.Receive(&b));
    EXPECT_EQ(b.error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);
    EXPECT_NE(b.error().message().find("temprature"), std::string::npos) << b.error().message();
  }
  Request say;
  say.mutable_statement()->set_text("log \"hello from the prompt\", chain.count");
  const Reply said = Ask(say);
  EXPECT_TRUE(said.ok()) << said.error().message();
  Request csv;
  csv.mutable_log_export()->set_table("events");
  const Reply exported = Ask(csv);
  ASSERT_TRUE(exported.ok()) << exported.error().message();
  EXPECT_EQ(exported.text().text().rfind("id,time_s,kind,module,text", 0), 0u) << exported.text().text().substr(0, 80);
  EXPECT_NE(exported.text().text().find("hello from the prompt 16"), std::string::npos);
  csv.mutable_log_export()->set_table("nosuch");
  EXPECT_EQ(Ask(csv).error().code(), snaked::v1::ERROR_INVALID_ARGUMENT);

  // SIGHUP: the retention change is applied, the rate change refused (it needs a restart), and
  // the tightened joint position limit is in effect in the running loop: the rolling joints,
  // out to more than 0.35 rad before, have their commands clamped to 0.2 rad (the position
  // strategy CLAMP; the compliant SEA joints settle within 0.1 rad of their commands here).
  const auto widest = [&] {
    double w = 0;
    for (int k = 0; k < 20; ++k) {
      const Reply r = Ask(modules);  // kept: a range-for over a temporary's member would dangle
      for (const auto& x : r.modules().modules()) w = std::max(w, std::abs(x.position_rad()));
      std::this_thread::sleep_for(50ms);
    }
    return w;
  };
  EXPECT_GT(widest(), 0.35);
  Write("seed2.conf", "chains { name: \"sim\" sim { link: UDP seed: 2 udp_first_address: \"127.0.5.10\" udp_port: 17150 } }\n"
                      "cli { group: \"\" }\n"
                      "safety { module_loss_cycles: 50 joint_position { min_rad: -0.2 max_rad: 0.2 } }\n"
                      "log { max_age_days: 7 }\ncontrol { rate_hz: 250 }\n");
  snaked.Signal(SIGHUP);
  std::this_thread::sleep_for(500ms);
  EXPECT_NE(snaked.err().find("applied log.max_age_days: 30 -> 7"), std::string::npos) << snaked.err();
  EXPECT_NE(snaked.err().find("refused control.rate_hz: 500 -> 250"), std::string::npos) << snaked.err();
  EXPECT_NE(snaked.err().find("safety.joint_position.min_rad, safety.joint_position.max_rad"),
            std::string::npos)
      << snaked.err();
  EXPECT_EQ(Ask(StatusRequest()).status().loop().rate_hz(), 500.0);
  std::this_thread::sleep_for(1s);  // the joints reach the clamp (the SEA's position loop is compliant)
  EXPECT_LT(widest(), 0.3);

  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(15s), 0) << snaked.err();
  // The log records the chain at each start and at the accept: three versions.
  EXPECT_EQ(QueryNumber(Db(), "SELECT COUNT(DISTINCT version) FROM manifest"), 3);
}

TEST_F(SnakedE2e, ABadConfigurationIsRefusedWithItsPlace) {
  const fs::path bad = Write("bad.conf", "control {\n  rate_hz: 5000\n}\nchains { nmae: \"x\" }\n");
  Process check({SNAKED_BINARY, "--check-config", bad.string()}, dir_, "check", Env());
  EXPECT_EQ(check.Wait(10s), 2);
  EXPECT_NE(check.err().find("bad.conf:4:"), std::string::npos) << check.err();
  const fs::path bad2 = Write("bad2.conf", "control {\n  rate_hz: 5000\n}\n");
  Process run({SNAKED_BINARY, "--config", bad2.string()}, dir_, "run", Env());
  EXPECT_EQ(run.Wait(10s), 2);
  EXPECT_NE(run.err().find("bad2.conf:2:"), std::string::npos) << run.err();
  EXPECT_NE(run.err().find("rate_hz"), std::string::npos) << run.err();
  Process usage({SNAKED_BINARY, "--frobnicate"}, dir_, "usage", Env());
  EXPECT_EQ(usage.Wait(10s), 2);
  EXPECT_NE(usage.err().find("unknown option '--frobnicate'"), std::string::npos);
  // A TCP chain whose discovery would need more sockets than the process may open is refused
  // at start with the reason, not discovered with the addresses past the limit "silent".
  const fs::path wide = Write("wide.conf", "chains { name: \"wide\" expected_modules: 16 tcp { addresses: "
                                           "\"127.0.11.1-127.0.12.200\" port: 17200 } }\n" + CliSection());
  Process limited({"/bin/sh", "-c", "ulimit -n 256 && exec \"$0\" --config \"$1\"", SNAKED_BINARY, wide.string()}, dir_,
                  "limited", Env());
  EXPECT_EQ(limited.Wait(20s), 1);
  EXPECT_NE(limited.err().find("chain 'wide': tcp: discovery needs a socket for each of the 456 addresses, and this "
                               "process may open 256 files (RLIMIT_NOFILE)"),
            std::string::npos)
      << limited.err();
}

}  // namespace
}  // namespace snake::daemon
