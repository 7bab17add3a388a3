// The vcan suite's end-to-end tests (label vcan): snaked and snake-sim as separate processes on
// a real SocketCAN interface, and tools we did not write on the same bus, as issue 9 lists them:
//   - LSS autonumbering of 16 modules on vcan0, the demo mission, the e-stop to every module;
//   - the traffic recorded with can-utils' candump -l while the daemon runs, and snaked's own raw
//     CAN log (log.raw_can), replayed with canplayer into a second snake-sim's bus (vcan1), which
//     decodes every frame cleanly;
//   - python-can (Debian's python3-can) reads the modules' identities by SDO on the live bus,
//     agreeing with snaked's numbering, and sees the cyclic PDOs at the configured rate;
//   - cansend: LSS configure, NMT and SDO uploads of 0x1018 get correct CiA 301/305 replies.
// Needs vcan0 (MTU 16) and vcan1; tests/vcan/run provides them (this machine's, or a VM's).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

#include "snake/daemon/candump_log.h"
#include "snake/protocol/can_decode.h"
#include "snake/testing/vcan.h"
#include "snaked_e2e_fixture.h"

namespace snake::daemon {
namespace {

namespace canopen = protocol::canopen;

// can-utils, from Debian's package (setup.sh installs it).
std::string Tool(const std::string& name) {
  for (const char* dir : {"/usr/bin/", "/usr/local/bin/", "/bin/"}) {
    const std::string p = std::string(dir) + name;
    if (::access(p.c_str(), X_OK) == 0) return p;
  }
  ADD_FAILURE() << name << " not found in /usr/bin, /usr/local/bin or /bin (Debian package can-utils)";
  return "/usr/bin/" + name;
}

struct Capture {
  std::vector<CanLogFrame> frames;
  std::vector<std::string> bad;  // lines that did not parse
};

Capture ReadCapture(const fs::path& path, const std::string& interface) {
  Capture c;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    const CandumpParse p = ParseCandumpLine(line);
    if (!p.ok || p.interface != interface) {
      c.bad.push_back(line + (p.ok ? " (interface " + p.interface + ")" : ": " + p.error));
      continue;
    }
    c.frames.push_back(p.frame);
  }
  return c;
}

protocol::CanFrame ToCan(const CanLogFrame& f) {
  protocol::CanFrame c;
  c.can_id = f.id | (f.extended ? protocol::kCanEffFlag : 0u) | (f.rtr ? protocol::kCanRtrFlag : 0u);
  c.len = f.len;
  std::copy(f.data.begin(), f.data.end(), c.data.begin());
  return c;
}

class VcanE2e : public SnakedE2e {
 protected:
  void SetUp() override {
    SnakedE2e::SetUp();
    if (HasFatalFailure() || IsSkipped()) return;
    SNAKE_REQUIRE_VCAN_INTERFACE("vcan0");
    SNAKE_REQUIRE_VCAN_INTERFACE("vcan1");
  }
  // Waits until `path` has at least `lines` lines or `timeout` passes.
  static size_t WaitForLines(const fs::path& path, size_t lines, std::chrono::seconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    size_t n = 0;
    while (std::chrono::steady_clock::now() < end) {
      std::ifstream in(path);
      n = static_cast<size_t>(std::count(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>(), '\n'));
      if (n >= lines) break;
      std::this_thread::sleep_for(50ms);
    }
    return n;
  }
  // The last "can monitor" line of a stopped snake-sim: frames received, not well formed, dropped.
  static bool MonitorCounts(const std::string& err, uint64_t* frames, uint64_t* bad, uint64_t* dropped) {
    const size_t at = err.rfind("can monitor: ");
    if (at == std::string::npos) return false;
    unsigned long long f = 0, b = 0, d = 0;
    if (std::sscanf(err.c_str() + at, "can monitor: %llu frames received, %llu not well formed, %llu dropped", &f, &b,
                    &d) != 3) {
      return false;
    }
    *frames = f;
    *bad = b;
    *dropped = d;
    return true;
  }
};

// snaked numbers 16 modules by LSS on vcan0 and runs the demo mission while candump records the
// bus and python-can reads identities and PDO rates; then the e-stop; then the capture is
// replayed into a fresh emulator on vcan1 with canplayer.
TEST_F(VcanE2e, SixteenModulesDemoEStopCandumpPythonCan) {
  // candump -l: the log file candump-DATE_TIME.log in its working folder (the test's).
  Process candump({Tool("candump"), "-l", "vcan0"}, dir_, "candump");
  Process sim({SNAKE_SIM_BINARY, "--modules", "16", "--can-socketcan", "vcan0", "--scenario",
               std::string(SNAKE_SOURCE_DIR) + "/missions/demo.scenario", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(500ms);
  // A VM emulates its CPU in software, about 40 times slower than this machine at floating
  // point, and the three processes (and candump writing every frame) share its two CPUs: the
  // loop runs at 100 Hz with the CAN group every fourth cycle (25 Hz of SYNC and PDOs), the
  // pose filter at 10 Hz, and the LSS window is 10 ms (the default, 2 ms, suits real modules;
  // 4 ms failed now and then in the VM: late answers confuse the fastscan). On a host with
  // vcan of its own the same settings hold, with room to spare.
  const fs::path conf = Write("vcan.conf",
                              "chains { name: \"body\" expected_modules: 16 discovery_timeout_s: 30 can { interface: "
                              "\"vcan0\" lss_window_ms: 10 cycle_divider: 4 } }\ncontrol { rate_hz: 100 }\n"
                              "estimator { rate_divider: 10 }\nlog { raw_can: true }\n" +
                                  CliSection());
  Process snaked({SNAKED_BINARY, "--config", conf.string()}, dir_, "snaked", Env());
  const Reply ready = WaitReady(snaked, 120s);
  ASSERT_TRUE(ready.ok()) << snaked.err();
  EXPECT_EQ(ready.status().chains(0).transport(), "can");
  EXPECT_EQ(ready.status().chains(0).modules(), 16u);
  EXPECT_NE(snaked.err().find("16 unconfigured modules found"), std::string::npos) << snaked.err();
  Request chain;
  chain.mutable_chain();
  const Reply c = Ask(chain);
  ASSERT_TRUE(c.ok());
  ASSERT_EQ(c.chain().chains(0).serials_size(), 16);

  // python-can on the live bus, while the demo mission runs.
  Process python({"/usr/bin/python3", std::string(SNAKE_SOURCE_DIR) + "/tests/vcan/python_can_observer.py",
                  "--interface", "vcan0", "--nodes", "1-16", "--rate-nodes", "1,8,16", "--seconds", "4"},
                 dir_, "python");
  Request run;
  run.mutable_run()->set_path(std::string(SNAKE_SOURCE_DIR) + "/missions/demo.mission");
  const Reply started = Ask(run);
  ASSERT_TRUE(started.ok()) << started.error().message() << started.error().diagnostics();
  std::string result;
  for (int i = 0; i < 600 && result.empty(); ++i) {
    std::this_thread::sleep_for(250ms);
    const Reply s = Ask(StatusRequest());
    if (s.ok() && s.status().mission().state() == snaked::v1::StatusReply::MissionState::IDLE) {
      result = s.status().mission().last_result();
    }
  }
  EXPECT_EQ(result, "completed") << snaked.err();

  ASSERT_EQ(python.Wait(60s), 0) << python.out() << python.err();
  std::map<int, std::string> serial_by_node;
  std::map<std::string, double> rate;
  {
    std::istringstream lines(python.out());
    for (std::string line; std::getline(lines, line);) {
      std::istringstream w(line);
      std::string kind;
      w >> kind;
      if (kind == "identity") {
        int node = 0;
        std::string vendor, product, revision, serial;
        w >> node >> vendor >> product >> revision >> serial;
        EXPECT_EQ(vendor, "53454153") << line;  // the emulated modules' vendor-ID ("SEAS")
        serial_by_node[node] = serial;
      } else if (kind == "rate") {
        std::string name;
        double hz = 0;
        w >> name >> hz;
        rate[name] = hz;
      }
    }
  }
  // Node-ID = chain index + 1 (head = 1): python-can's identities are snaked's chain, in order.
  ASSERT_EQ(serial_by_node.size(), 16u) << python.out();
  for (int i = 0; i < 16; ++i) {
    const std::string want = c.chain().chains(0).serials(i);
    EXPECT_EQ(serial_by_node[i + 1], want) << "node " << i + 1;  // both 8 hex digits
  }
  // The SYNC at the CAN group's rate (100 Hz / cycle_divider 4 = 25 Hz) and each module's TPDO1
  // on every SYNC (transmission type 1, protocol/CAN.md). On a host within 5 %. In the VM
  // (SNAKE_VCAN_VM=1, set by run-in-vm) the emulated CPU makes snaked overrun some cycles (it
  // counts and skips them), which python-can sees as a slower SYNC: there up to 30 % slower is
  // allowed, never faster; a wrong divider (50 or 12.5 Hz) fails either way.
  const bool in_vm = testing::VcanInterface("SNAKE_VCAN_VM", "0") == "1";
  EXPECT_GE(rate["sync"], (in_vm ? 0.7 : 0.95) * 25.0) << python.out();
  EXPECT_LE(rate["sync"], (in_vm ? 1.02 : 1.05) * 25.0) << python.out();
  for (const char* n : {"tpdo1-1", "tpdo1-8", "tpdo1-16"}) {
    EXPECT_NEAR(rate[n], rate["sync"], 0.03 * rate["sync"]) << n << "\n" << python.out();
  }

  // The e-stop while rolling: written to all 16 modules in the cycle that engaged it.
  Request gait;
  gait.mutable_gait()->set_name("rolling");
  ASSERT_TRUE(Ask(gait).ok());
  std::this_thread::sleep_for(2s);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_MOVING);
  Request estop;
  estop.mutable_estop();
  EXPECT_TRUE(Ask(estop).ok());
  std::this_thread::sleep_for(500ms);
  EXPECT_EQ(Ask(StatusRequest()).status().state(), snaked::v1::STATE_ESTOP);
  snaked.Signal(SIGTERM);
  EXPECT_EQ(snaked.Wait(30s), 0) << snaked.err();
  EXPECT_EQ(QueryNumber(Db(), "SELECT COUNT(*) FROM events WHERE text LIKE 'e-stop written to 16 of 16 modules%'"), 1);
  EXPECT_EQ(Query(Db(), "PRAGMA integrity_check"), "ok\n");
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0) << sim.err();
  std::this_thread::sleep_for(300ms);
  candump.Signal(SIGINT);
  EXPECT_EQ(candump.Wait(5s), 0) << candump.err();
  fs::path capture;
  for (const auto& e : fs::directory_iterator(dir_)) {
    if (e.path().filename().string().rfind("candump-", 0) == 0) capture = e.path();
  }
  ASSERT_FALSE(capture.empty()) << "candump -l wrote no candump-*.log in " << dir_;

  // The capture: every line parses; it holds the LSS numbering, NMT, the SYNCs, every module's
  // RPDO and TPDOs, heartbeats, and python-can's SDO uploads of 0x1018 with their replies.
  const Capture cap = ReadCapture(capture, "vcan0");
  EXPECT_TRUE(cap.bad.empty()) << cap.bad.size() << " bad lines, first: " << cap.bad.front();
  std::map<canopen::Service, size_t> by_service;
  std::set<uint32_t> tpdo1;
  size_t bad_frames = 0, identity_uploads = 0;
  for (const CanLogFrame& f : cap.frames) {
    const protocol::CanFrameCheck check = protocol::CheckCanFrame(ToCan(f));
    bad_frames += check.status != protocol::DecodeStatus::kOk;
    ++by_service[check.cob.service];
    if (check.cob.service == canopen::Service::kTpdo && check.cob.pdo_number == 1) tpdo1.insert(f.id);
    identity_uploads += f.id >= 0x601 && f.id <= 0x610 && f.data[0] == 0x40 && f.data[1] == 0x18 && f.data[2] == 0x10;
  }
  EXPECT_EQ(bad_frames, 0u);
  EXPECT_GT(by_service[canopen::Service::kLssMaster], 16u * 32);
  EXPECT_GT(by_service[canopen::Service::kLssSlave], 16u);
  EXPECT_GT(by_service[canopen::Service::kNmt], 0u);
  // The mission's phases alone last 18 s: 450 SYNCs at 25 Hz, 315 at the slowest rate allowed.
  EXPECT_GT(by_service[canopen::Service::kSync], 315u);
  EXPECT_GT(by_service[canopen::Service::kHeartbeat], 16u);
  EXPECT_EQ(tpdo1.size(), 16u);
  EXPECT_GE(identity_uploads, 64u);
  // snaked's own raw CAN log (log.raw_can, candump -l format) saw the same bus.
  const fs::path raw_log = dir_ / "state" / "log" / "can.log";
  const Capture own = ReadCapture(raw_log, "vcan0");
  EXPECT_TRUE(own.bad.empty()) << own.bad.size() << " bad lines, first: " << own.bad.front();
  EXPECT_GT(own.frames.size(), cap.frames.size() / 2);

  // canplayer replays candump's capture, then snaked's own log, into a fresh emulator's bus
  // (vcan1) at their recorded pace; the emulator's monitor checks every frame it receives
  // against the profile's decoders.
  Process replay_sim({SNAKE_SIM_BINARY, "--modules", "16", "--can-socketcan", "vcan1", "--status-period", "60"}, dir_,
                     "replay_sim");
  std::this_thread::sleep_for(500ms);
  for (const fs::path& log : {capture, raw_log}) {
    Process player({Tool("canplayer"), "-I", log.string(), "vcan1=vcan0"}, dir_, "canplayer");
    EXPECT_EQ(player.Wait(300s), 0) << log << ": " << player.err();
  }
  std::this_thread::sleep_for(300ms);
  replay_sim.Signal(SIGTERM);
  ASSERT_EQ(replay_sim.Wait(10s), 0) << replay_sim.err();
  uint64_t frames = 0, not_well_formed = 0, dropped = 0;
  ASSERT_TRUE(MonitorCounts(replay_sim.err(), &frames, &not_well_formed, &dropped)) << replay_sim.err();
  EXPECT_EQ(frames, cap.frames.size() + own.frames.size()) << replay_sim.err();
  std::printf("vcan e2e: candump -l %zu frames, snaked's raw log %zu; replayed: %llu received, %llu not well formed, "
              "%llu dropped; python-can: SYNC %.2f Hz, TPDO1 of node 1 %.2f Hz\n",
              cap.frames.size(), own.frames.size(), static_cast<unsigned long long>(frames),
              static_cast<unsigned long long>(not_well_formed), static_cast<unsigned long long>(dropped), rate["sync"],
              rate["tpdo1-1"]);
  EXPECT_EQ(not_well_formed, 0u) << replay_sim.err();
  EXPECT_EQ(dropped, 0u) << replay_sim.err();
}

// can-utils' cansend against one emulated module on vcan1, as a technician would commission it:
// LSS gives it node-ID 5, NMT resets and starts it, SDO uploads read its identity; each reply
// (recorded by candump) is checked byte for byte against CiA 301 and CiA 305.
TEST_F(VcanE2e, CansendLssNmtSdo) {
  const fs::path capture = dir_ / "candump.out";
  Process candump({Tool("candump"), "-L", "vcan1"}, dir_, "candump");
  Process sim({SNAKE_SIM_BINARY, "--modules", "1", "--seed", "7", "--can-socketcan", "vcan1", "--status-period", "60"},
              dir_, "sim");
  std::this_thread::sleep_for(700ms);
  size_t sent = 0;
  const auto send = [&](const std::string& frame, size_t replies) {
    Process cs({Tool("cansend"), "vcan1", frame}, dir_, "cansend");
    EXPECT_EQ(cs.Wait(10s), 0) << frame << ": " << cs.err();
    sent += 1 + replies;
    EXPECT_GE(WaitForLines(capture, sent, 5s), sent) << "after " << frame;
  };
  send("7E5#0401000000000000", 0);  // LSS switch state global: configuration
  send("7E5#1105000000000000", 1);  // LSS configure node-ID 5 -> 7E4#11 00 (success)
  send("7E5#0400000000000000", 0);  // LSS switch state global: waiting
  send("000#8200", 1);              // NMT reset communication, all -> boot-up 705#00
  send("605#4018100100000000", 1);  // SDO upload 0x1018:1 vendor-ID
  send("605#4018100400000000", 1);  // SDO upload 0x1018:4 serial number
  send("605#4099990000000000", 1);  // SDO upload of an object that does not exist -> abort
  send("000#0105", 0);              // NMT start node 5 -> heartbeats 705#05
  std::this_thread::sleep_for(400ms);
  send("000#0205", 0);              // NMT stop node 5 -> heartbeats 705#04
  std::this_thread::sleep_for(400ms);
  send("605#4018100100000000", 0);  // stopped: CiA 301 allows NMT and heartbeat only, no SDO
  std::this_thread::sleep_for(400ms);
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.Wait(10s), 0) << sim.err();
  candump.Signal(SIGINT);
  candump.Wait(5s);

  const Capture cap = ReadCapture(capture, "vcan1");
  ASSERT_TRUE(cap.bad.empty()) << cap.bad.front();
  std::vector<std::string> seen;
  for (const CanLogFrame& f : cap.frames) seen.push_back(protocol::FormatCanFrame(ToCan(f)));
  const auto index_of = [&](const std::string& frame, size_t from = 0) -> size_t {
    for (size_t i = from; i < seen.size(); ++i) {
      if (seen[i] == frame) return i;
    }
    return seen.size();
  };
  std::string all;
  for (const std::string& s : seen) all += s + "\n";
  // CiA 305: configure node-ID answers cs 0x11 with error code 0.
  const size_t configured = index_of("7e4#1100000000000000");
  ASSERT_LT(configured, seen.size()) << all;
  EXPECT_GT(configured, index_of("7e5#1105000000000000")) << all;
  // CiA 301: the boot-up message after the reset, at the new node-ID.
  const size_t boot = index_of("705#00", index_of("000#8200"));
  EXPECT_LT(boot, seen.size()) << all;
  // Expedited upload replies: scs 2, 4 bytes (0x43), the index and sub echoed, little-endian data.
  EXPECT_LT(index_of("585#4318100153414553"), seen.size()) << all;  // vendor-ID 0x53454153
  const size_t serial_reply = static_cast<size_t>(
      std::find_if(seen.begin(), seen.end(), [](const std::string& f) { return f.rfind("585#43181004", 0) == 0; }) -
      seen.begin());
  ASSERT_LT(serial_reply, seen.size()) << all;
  EXPECT_NE(seen[serial_reply], "585#4318100400000000") << "a zero serial number";
  // Abort 0x06020000: the object does not exist in the object dictionary.
  EXPECT_LT(index_of("585#8099990000000206"), seen.size()) << all;
  // Heartbeats: operational after the start, stopped after the stop.
  const size_t operational = index_of("705#05", index_of("000#0105"));
  EXPECT_LT(operational, seen.size()) << all;
  const size_t stop = index_of("000#0205");
  EXPECT_LT(index_of("705#04", stop), seen.size()) << all;
  EXPECT_EQ(std::count_if(seen.begin() + static_cast<ptrdiff_t>(std::min(stop, seen.size())), seen.end(),
                          [](const std::string& f) { return f.rfind("585#", 0) == 0; }),
            0)
      << all;
}

}  // namespace
}  // namespace snake::daemon
