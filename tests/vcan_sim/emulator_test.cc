// Scenario files and the scheduled fault injection: every fault kind, applied at its time, shows
// its effect.
#include "snake/vcan_sim/emulator.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace snake::vcan_sim {
namespace {

using Bytes = std::vector<uint8_t>;

std::string Error(const std::string& text) {
  try {
    ParseScenario(text, "test.pb.txt");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "no error";
}

TEST(ScenarioTest, SyntaxErrorsNameFileLineAndColumn) {
  const std::string e = Error("modules: 4\nworld {\n  fixed { bogus: 1 }\n}\n");
  EXPECT_EQ(e.rfind("test.pb.txt:3:", 0), 0u) << e;
  EXPECT_NE(e.find("bogus"), std::string::npos) << e;
}

TEST(ScenarioTest, BadValuesNameTheField) {
  EXPECT_EQ(Error("modules: 70"), "test.pb.txt: modules: 70 is outside 1..64");
  EXPECT_EQ(Error("physics { motor_model: \"turbo\" }"),
            "test.pb.txt: physics.motor_model: 'turbo' is not one of: voltage, thesis_a");
  EXPECT_EQ(Error("modules: 4 faults { at_s: 1 death { modules: 9 } }"),
            "test.pb.txt: faults[0]: module 9 does not exist (chain of 4)");
  EXPECT_EQ(Error("transports { can { mode: \"hub\" } }"),
            "test.pb.txt: transports.can.hub_path: hub mode needs a socket path");
  EXPECT_EQ(Error("transports { udp { to_host { loss: 1.5 } } }"),
            "test.pb.txt: transports.udp.to_host.loss: 1.5 is outside [0, 1]");
  EXPECT_EQ(Error("world { constraint { contact { start_s: 0 } } }"),
            "test.pb.txt: world.constraint.contact[0]: give exactly one of amplitude_rad and pole_radius_m");
  EXPECT_EQ(Error("faults { at_s: 1 }"), "test.pb.txt: faults[0]: names no fault");
  EXPECT_EQ(Error("modules: 4 world { hold { joints: [1, 4] } }"),
            "test.pb.txt: world.hold.joints[1]: joint 4 does not exist (chain of 4)");
  EXPECT_EQ(Error("world { hold { duration_s: 0 } }"), "test.pb.txt: world.hold.duration_s: 0 is outside [0.001, 1e+09]");
  EXPECT_THROW(LoadScenario("/nonexistent/scenario.pb.txt"), std::invalid_argument);
}

TEST(ScenarioTest, AFullScenarioParses) {
  const auto s = ParseScenario(R"pb(
    modules: 16 seed: 4 realtime: false duration_s: 2
    physics { motor_model: "thesis_a" spring_constant_nm_per_rad: 12 body_frame: "head" }
    sensors { reported_position_noise_rad: 0.01 }
    world {
      prescribed { segment { duration_s: 5 yaw_rate_rad_s: 0.3 } roll_amplitude_rad: 0.17 roll_frequency_hz: 0.2 }
      constraint { kind: "pole" contact { start_s: 0 pole_radius_m: 0.05 } contact { start_s: 10 amplitude_rad: 1.5 } }
      hold { start_s: 4 duration_s: 3 joints: [0, 1] }
    }
    transports { can { mode: "inprocess" bitrate_bps: 500000 } }
    faults { at_s: 1 imu_sign_flip { modules: [2, 5] } }
  )pb", "full");
  EXPECT_EQ(s.modules(), 16u);
  Emulator emu(s);
  EXPECT_EQ(emu.chain().size(), 16);
  EXPECT_EQ(emu.chain().module(0).plant().params().motor_model, MotorModel::kTorqueSource);
  EXPECT_EQ(emu.chain().module(0).plant().params().spring_constant_Nm_rad, 12.0);
  EXPECT_EQ(emu.can_bus()->options().bitrate_bps, 500000);
  EXPECT_EQ(emu.chain().world().name(), "prescribed+pole+hold");
}

// physics.body_frame names the anchor: the module mean by default, the virtual chassis or the
// head on request.
TEST(ScenarioTest, BodyFrameNamesTheAnchor) {
  EXPECT_EQ(Error("physics { body_frame: \"vc\" }"),
            "test.pb.txt: physics.body_frame: 'vc' is not one of: module_mean, virtual_chassis, head");
  const std::pair<const char*, BodyFrameKind> cases[] = {{nullptr, BodyFrameKind::kModuleMean},
                                                         {"module_mean", BodyFrameKind::kModuleMean},
                                                         {"virtual_chassis", BodyFrameKind::kVirtualChassis},
                                                         {"head", BodyFrameKind::kHead}};
  for (const auto& [name, kind] : cases) {
    sim::v1::Scenario s;
    s.set_modules(3);
    s.set_realtime(false);
    if (name != nullptr) s.mutable_physics()->set_body_frame(name);
    Emulator emu(s);
    EXPECT_EQ(emu.chain().config().body_frame, kind) << (name != nullptr ? name : "(default)");
  }
}

class FaultTest : public ::testing::Test {
 protected:
  static sim::v1::Scenario Base(int modules = 4) {
    sim::v1::Scenario s;
    s.set_modules(static_cast<uint32_t>(modules));
    s.set_realtime(false);
    s.mutable_physics()->set_command_lifetime_ms(0);
    return s;
  }
  static size_t Ask(Module& m, double now, v1::MetaMessage* reply, const std::string& text = "request { info: true feedback: true }") {
    Bytes req(protocol::kMaxMetaBytes);
    req.resize(protocol::EncodeMeta(protocol::ParseMetaText(text), req).size);
    Bytes out(protocol::kMaxMetaBytes);
    const size_t n = m.HandleMeta(req, now, out);
    if (n > 0 && reply != nullptr) protocol::DecodeMeta({out.data(), n}, reply);
    return n;
  }
  static sim::v1::Fault At(double t, const std::string& text) {
    sim::v1::Fault f = ParseScenario("faults { " + text + " }", "fault").faults(0);
    f.set_at_s(t);
    return f;
  }
};

TEST_F(FaultTest, DeathSilencesAModuleAndReviveReboots) {
  auto s = Base();
  *s.add_faults() = At(0.1, "death { modules: 2 }");
  *s.add_faults() = At(0.3, "revive { modules: 2 }");
  Emulator emu(s);
  emu.Run(0.05);
  EXPECT_GT(Ask(emu.chain().module(2), emu.now_s(), nullptr), 0u);
  emu.Run(0.2);
  EXPECT_EQ(Ask(emu.chain().module(2), emu.now_s(), nullptr), 0u);
  EXPECT_GT(Ask(emu.chain().module(1), emu.now_s(), nullptr), 0u);  // the others live on
  emu.Run(0.4);
  v1::MetaMessage r;
  ASSERT_GT(Ask(emu.chain().module(2), emu.now_s(), &r), 0u);
  EXPECT_EQ(r.info().boot_count(), 2u);
  EXPECT_LT(r.info().uptime_ms(), 150u);
}

TEST_F(FaultTest, RebootResetsSequenceAndUptime) {
  auto s = Base();
  *s.add_faults() = At(0.5, "reboot { modules: [0, 3] }");
  Emulator emu(s);
  emu.Run(0.4);
  v1::MetaMessage before;
  Ask(emu.chain().module(3), emu.now_s(), &before);
  Ask(emu.chain().module(3), emu.now_s(), &before);
  EXPECT_EQ(before.header().sequence(), 1u);
  EXPECT_GE(before.info().uptime_ms(), 390u);
  emu.Run(0.6);
  v1::MetaMessage after;
  Ask(emu.chain().module(3), emu.now_s(), &after);
  EXPECT_EQ(after.header().sequence(), 0u);
  EXPECT_LT(after.info().uptime_ms(), 150u);
  EXPECT_EQ(after.info().boot_count(), 2u);
}

// With the output encoder stuck, the position loop never sees the joint arrive: the joint
// moves (the torque loop still acts on the motor-side encoder) while the reading stays put.
TEST_F(FaultTest, StuckEncoderFreezesTheReportedPosition) {
  auto s = Base(2);
  *s.add_faults() = At(0.05, "stuck_encoder { module: 1 encoder: \"output\" }");
  Emulator emu(s);
  emu.Run(0.1);
  const double frozen = emu.chain().module(1).firmware_status().position_rad;
  Ask(emu.chain().module(1), emu.now_s(), nullptr, "command { position_rad: 0.8 }");
  emu.Run(0.8);
  EXPECT_DOUBLE_EQ(emu.chain().module(1).firmware_status().position_rad, frozen);
  EXPECT_GT(emu.chain().truth().modules[1].joint_angle_rad - frozen, 0.2);
}

TEST_F(FaultTest, ImuSignFlipInvertsTheReadings) {
  auto s = Base(3);
  s.mutable_physics()->set_body_frame("head");
  *s.add_faults() = At(0.1, "imu_sign_flip { modules: 1 }");
  Emulator emu(s);
  emu.Run(0.05);
  const double z_before = emu.chain().module(1).imu_reading().accel_m_s2[2];
  emu.Run(0.2);
  const double z_after = emu.chain().module(1).imu_reading().accel_m_s2[2];
  // A level chain with the head frame as body: module 1 is twisted about z, so z stays up.
  EXPECT_NEAR(z_before, 9.81, 1.5);
  EXPECT_NEAR(z_after, -9.81, 1.5);
  EXPECT_NEAR(emu.chain().module(0).imu_reading().accel_m_s2[2], 9.81, 1.5);
}

TEST_F(FaultTest, DataRemovalAndSpringSoftening) {
  auto s = Base(3);
  *s.add_faults() = At(0.1, "data_removal { modules: 0 probability: 1 }");
  *s.add_faults() = At(0.1, "spring_softening { modules: 2 fraction: 0.5 over_s: 1 }");
  Emulator emu(s);
  emu.Run(1.2);
  v1::MetaMessage r;
  Ask(emu.chain().module(0), emu.now_s(), &r);
  EXPECT_FALSE(r.feedback().has_accelerometer_m_s2());
  EXPECT_FALSE(r.feedback().has_position_rad());
  Ask(emu.chain().module(1), emu.now_s(), &r);
  EXPECT_TRUE(r.feedback().has_accelerometer_m_s2());
  EXPECT_NEAR(emu.chain().module(2).plant().params().spring_constant_Nm_rad, 4.0, 1e-6);
}

TEST_F(FaultTest, SerialCutBreaksTheNeighbourLink) {
  auto s = Base(6);
  *s.add_faults() = At(0.4, "serial_cut { after_module: 2 }");
  Emulator emu(s);
  emu.Run(0.35);
  EXPECT_TRUE(emu.chain().module(2).neighbor(Port::kDistal).present);
  emu.Run(1.2);
  EXPECT_FALSE(emu.chain().module(2).neighbor(Port::kDistal).present);
  EXPECT_FALSE(emu.chain().module(3).neighbor(Port::kProximal).present);
  EXPECT_TRUE(emu.chain().module(1).neighbor(Port::kDistal).present);
}

TEST_F(FaultTest, CanBusOffBabblerAndErrors) {
  auto s = Base(2);
  s.mutable_transports()->mutable_can()->set_mode("inprocess");
  *s.add_faults() = At(0.1, "can_bus_off { node: \"host\" recover: false }");
  *s.add_faults() = At(0.2, "can_babbler { id: 1 duration_s: 0.1 }");
  *s.add_faults() = At(0.4, "can_error_rate: 0.2");
  Emulator emu(s);
  auto host = emu.ConnectCan("host");
  emu.Run(0.15);
  EXPECT_EQ(host->stats().state, drivers::CanBusState::kBusOff);
  EXPECT_FALSE(host->TrySend(protocol::MakeCanFrame(0x080, {})));
  emu.Run(0.21);
  emu.can_bus()->TakeLoad();
  emu.Run(0.29);
  EXPECT_GT(emu.can_bus()->TakeLoad(), 0.99);  // the babbler holds the bus
  emu.Run(0.5);
  ASSERT_TRUE(emu.can_bus()->RecoverNode("host"));
  emu.Run(0.6);
  const uint64_t errors_before = emu.can_bus()->stats().error_frames;
  for (int i = 0; i < 100; ++i) {
    ASSERT_TRUE(host->TrySend(protocol::MakeCanFrame(0x7e5, {0x5e, 0, 0, 0, 0, 0, 0, 0})));
    emu.Tick();
  }
  EXPECT_GT(emu.can_bus()->stats().error_frames, errors_before + 5);
}

// A UDP link fault from t = 0.1 s: replies that came back before are all lost after.
TEST_F(FaultTest, UdpLinkFaultAtItsTime) {
  auto s = Base(1);
  auto* udp = s.mutable_transports()->mutable_udp();
  udp->set_enabled(true);
  udp->set_first_address("127.0.120.10");
  udp->set_port(28100);
  udp->set_discovery_port(28101);
  *s.add_faults() = At(0.1, "udp_link { to_host { loss: 1 } }");
  Emulator emu(s);
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(28100);
  to.sin_addr.s_addr = htonl(emu.chain().module(0).identity().ipv4);
  Bytes req(protocol::kMaxMetaBytes);
  req.resize(protocol::EncodeMeta(protocol::ParseMetaText("request { feedback: true }"), req).size);
  const auto replies = [&](int n) {
    int got = 0;
    for (int i = 0; i < n; ++i) {
      ::sendto(fd, req.data(), req.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 100) > 0) {
        uint8_t b[2048];
        got += ::recv(fd, b, sizeof b, 0) > 0;
      }
    }
    return got;
  };
  EXPECT_EQ(replies(5), 5);
  emu.Run(0.2);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // the change runs on the I/O thread
  EXPECT_EQ(replies(5), 0);
  EXPECT_GE(emu.udp()->stats().lost, 5u);
  ::close(fd);
}

TEST_F(FaultTest, TruthFileHasEveryModuleAtItsPeriod) {
  auto s = Base(3);
  const std::string path = ::testing::TempDir() + "snake-truth.csv";
  s.set_truth_file(path);
  s.set_truth_period_s(0.01);
  {
    Emulator emu(s);
    emu.Run(0.1);
  }
  std::ifstream in(path);
  std::string header, line;
  std::getline(in, header);
  EXPECT_EQ(header.rfind("t_s,module,serial,joint_rad", 0), 0u);
  int rows = 0;
  while (std::getline(in, line)) ++rows;
  EXPECT_NEAR(rows, 3 * 10, 3);
}

}  // namespace
}  // namespace snake::vcan_sim
