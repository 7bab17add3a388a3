#include "snake/vcan_sim/emulator.h"

#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

#include "snake/drivers/socketcan_bus.h"

namespace snake::vcan_sim {
namespace {

constexpr double kTick_s = 1e-3;
constexpr double kFineStep_s = 1e-4;

int64_t MonotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

int64_t ProcessCpuNs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

void SleepUntilNs(int64_t t_ns) {
  timespec ts{};
  ts.tv_sec = t_ns / 1000000000;
  ts.tv_nsec = t_ns % 1000000000;
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

class FirstError final : public google::protobuf::io::ErrorCollector {
 public:
  explicit FirstError(std::string source) : source_(std::move(source)) {}
  void AddError(int line, google::protobuf::io::ColumnNumber column, const std::string& message) override {
    if (first_.empty()) first_ = source_ + ":" + std::to_string(line + 1) + ":" + std::to_string(column + 1) + ": " + message;
  }
  const std::string& first() const { return first_; }

 private:
  std::string source_;
  std::string first_;
};

[[noreturn]] void Bad(const std::string& source, const std::string& field, const std::string& what) {
  throw std::invalid_argument(source + ": " + field + ": " + what);
}

void CheckRange(const std::string& src, const std::string& field, double v, double lo, double hi) {
  if (!(v >= lo && v <= hi)) {
    std::ostringstream os;
    os << v << " is outside [" << lo << ", " << hi << "]";
    Bad(src, field, os.str());
  }
}

void CheckLink(const std::string& src, const std::string& field, const sim::v1::Link& l) {
  CheckRange(src, field + ".loss", l.loss(), 0, 1);
  CheckRange(src, field + ".duplicate", l.duplicate(), 0, 1);
  CheckRange(src, field + ".reorder", l.reorder(), 0, 1);
  CheckRange(src, field + ".delay_ms", l.delay_ms(), 0, 10000);
  CheckRange(src, field + ".jitter_ms", l.jitter_ms(), 0, 10000);
}

LinkImpairment ToImpairment(const sim::v1::Link& l, double default_hold_s = 2e-3) {
  LinkImpairment p;
  p.loss = l.loss();
  p.delay_s = l.delay_ms() * 1e-3;
  p.jitter_s = l.jitter_ms() * 1e-3;
  p.duplicate = l.duplicate();
  p.reorder = l.reorder();
  p.reorder_hold_s = std::max(default_hold_s, 2 * p.jitter_s);
  return p;
}

uint32_t ParseIpv4(const std::string& src, const std::string& field, const std::string& text) {
  boost::system::error_code ec;
  const auto a = asio::ip::make_address_v4(text, ec);
  if (ec) Bad(src, field, "'" + text + "' is not an IPv4 address");
  return a.to_uint();
}

}  // namespace

sim::v1::Scenario ParseScenario(const std::string& text, const std::string& source_name) {
  sim::v1::Scenario s;
  google::protobuf::TextFormat::Parser parser;
  FirstError errors(source_name);
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text, &s)) {
    throw std::invalid_argument(errors.first().empty() ? source_name + ": does not parse" : errors.first());
  }
  ValidateScenario(s, source_name);
  return s;
}

sim::v1::Scenario LoadScenario(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("scenario: cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseScenario(ss.str(), path);
}

void ValidateScenario(const sim::v1::Scenario& s, const std::string& src) {
  const uint32_t n = s.has_modules() ? s.modules() : 16;
  if (n < 1 || n > 64) Bad(src, "modules", std::to_string(n) + " is outside 1..64");
  if (s.has_duration_s()) CheckRange(src, "duration_s", s.duration_s(), 0, 1e9);
  if (s.has_truth_period_s()) CheckRange(src, "truth_period_s", s.truth_period_s(), 1e-3, 1e6);
  if (s.has_status_period_s()) CheckRange(src, "status_period_s", s.status_period_s(), 0.01, 1e6);
  const auto& p = s.physics();
  if (p.has_motor_model() && p.motor_model() != "voltage" && p.motor_model() != "thesis_a") {
    Bad(src, "physics.motor_model", "'" + p.motor_model() + "' is not one of: voltage, thesis_a");
  }
  if (p.has_spring_constant_nm_per_rad()) CheckRange(src, "physics.spring_constant_nm_per_rad", p.spring_constant_nm_per_rad(), 0.1, 100);
  if (p.has_load_inertia_kgm2()) CheckRange(src, "physics.load_inertia_kgm2", p.load_inertia_kgm2(), 1e-5, 10);
  if (p.has_load_damping_nms_per_rad()) CheckRange(src, "physics.load_damping_nms_per_rad", p.load_damping_nms_per_rad(), 0, 100);
  if (p.has_output_friction_nm()) CheckRange(src, "physics.output_friction_nm", p.output_friction_nm(), 0, 10);
  if (p.has_link_length_m()) CheckRange(src, "physics.link_length_m", p.link_length_m(), 0.01, 1);
  if (p.has_body_frame() && !BodyFrameKindFromName(p.body_frame())) {
    Bad(src, "physics.body_frame", "'" + p.body_frame() + "' is not one of: module_mean, virtual_chassis, head");
  }
  if (p.has_command_lifetime_ms()) CheckRange(src, "physics.command_lifetime_ms", p.command_lifetime_ms(), 0, 60000);
  if (p.has_lifetime_policy() && p.lifetime_policy() != "zero_torque" && p.lifetime_policy() != "hold_position" &&
      p.lifetime_policy() != "damp") {
    Bad(src, "physics.lifetime_policy", "'" + p.lifetime_policy() + "' is not one of: zero_torque, hold_position, damp");
  }
  if (p.has_ambient_c()) CheckRange(src, "physics.ambient_c", p.ambient_c(), -40, 80);
  const auto& se = s.sensors();
  if (se.has_encoder_noise_rad()) CheckRange(src, "sensors.encoder_noise_rad", se.encoder_noise_rad(), 0, 1);
  if (se.has_encoder_bits()) CheckRange(src, "sensors.encoder_bits", se.encoder_bits(), 8, 24);
  if (se.has_reported_position_noise_rad()) CheckRange(src, "sensors.reported_position_noise_rad", se.reported_position_noise_rad(), 0, 1);
  if (se.has_accel_noise_m_s2()) CheckRange(src, "sensors.accel_noise_m_s2", se.accel_noise_m_s2(), 0, 10);
  if (se.has_gyro_noise_rad_s()) CheckRange(src, "sensors.gyro_noise_rad_s", se.gyro_noise_rad_s(), 0, 10);
  if (se.has_gyro_bias_walk_rad_s_sqrt_s()) CheckRange(src, "sensors.gyro_bias_walk_rad_s_sqrt_s", se.gyro_bias_walk_rad_s_sqrt_s(), 0, 1);
  const auto& w = s.world();
  if (w.has_constraint()) {
    const auto& c = w.constraint();
    if (c.has_kind() && c.kind() != "pole" && c.kind() != "pipe") Bad(src, "world.constraint.kind", "'" + c.kind() + "' is not pole or pipe");
    if (c.contact_size() == 0) Bad(src, "world.constraint.contact", "needs at least one contact phase");
    for (int i = 0; i < c.contact_size(); ++i) {
      const auto& k = c.contact(i);
      const std::string f = "world.constraint.contact[" + std::to_string(i) + "]";
      if (k.has_amplitude_rad() == k.has_pole_radius_m()) Bad(src, f, "give exactly one of amplitude_rad and pole_radius_m");
      if (k.has_amplitude_rad()) CheckRange(src, f + ".amplitude_rad", k.amplitude_rad(), 0.01, 3.2);
      if (k.has_pole_radius_m()) CheckRange(src, f + ".pole_radius_m", k.pole_radius_m(), 0.005, 1);
      CheckRange(src, f + ".start_s", k.start_s(), 0, 1e9);
    }
  }
  if (w.has_hold()) {
    const auto& h = w.hold();
    CheckRange(src, "world.hold.start_s", h.start_s(), 0, 1e9);
    if (h.has_duration_s()) CheckRange(src, "world.hold.duration_s", h.duration_s(), 1e-3, 1e9);
    if (h.has_stiffness_nm_per_rad()) CheckRange(src, "world.hold.stiffness_nm_per_rad", h.stiffness_nm_per_rad(), 0, 1e6);
    if (h.has_damping_nms_per_rad()) CheckRange(src, "world.hold.damping_nms_per_rad", h.damping_nms_per_rad(), 0, 1e6);
    for (int i = 0; i < h.joints_size(); ++i) {
      if (h.joints(i) < 0 || h.joints(i) >= static_cast<int>(s.modules())) {
        Bad(src, "world.hold.joints[" + std::to_string(i) + "]",
            "joint " + std::to_string(h.joints(i)) + " does not exist (chain of " + std::to_string(s.modules()) + ")");
      }
    }
  }
  if (w.has_prescribed()) {
    for (int i = 0; i < w.prescribed().segment_size(); ++i) {
      CheckRange(src, "world.prescribed.segment[" + std::to_string(i) + "].duration_s",
                 w.prescribed().segment(i).duration_s(), 1e-3, 1e9);
    }
  }
  const auto& t = s.transports();
  if (t.has_udp()) {
    if (t.udp().has_first_address()) ParseIpv4(src, "transports.udp.first_address", t.udp().first_address());
    if (t.udp().address_blocks_size() > 0) {
      uint64_t sum = 0;
      for (const uint32_t b : t.udp().address_blocks()) {
        if (b < 1) Bad(src, "transports.udp.address_blocks", "a block of 0 modules");
        sum += b;
      }
      if (sum != n) {
        Bad(src, "transports.udp.address_blocks",
            "the blocks add up to " + std::to_string(sum) + " modules, the chain has " + std::to_string(n));
      }
    }
    if (t.udp().has_port()) CheckRange(src, "transports.udp.port", t.udp().port(), 1, 65535);
    if (t.udp().has_discovery_port()) CheckRange(src, "transports.udp.discovery_port", t.udp().discovery_port(), 1, 65535);
    CheckLink(src, "transports.udp.to_module", t.udp().to_module());
    CheckLink(src, "transports.udp.to_host", t.udp().to_host());
  }
  if (t.has_tcp() && t.tcp().has_port()) CheckRange(src, "transports.tcp.port", t.tcp().port(), 1, 65535);
  if (t.has_serial()) {
    if (t.serial().has_baud()) CheckRange(src, "transports.serial.baud", t.serial().baud(), 1200, 1e8);
    CheckLink(src, "transports.serial.impairment", t.serial().impairment());
  }
  if (t.has_can()) {
    const auto& c = t.can();
    if (c.has_mode() && c.mode() != "inprocess" && c.mode() != "hub" && c.mode() != "socketcan") {
      Bad(src, "transports.can.mode", "'" + c.mode() + "' is not one of: inprocess, hub, socketcan");
    }
    if (c.mode() == "hub" && c.hub_path().empty()) Bad(src, "transports.can.hub_path", "hub mode needs a socket path");
    if (c.mode() == "socketcan" && c.interface().empty()) Bad(src, "transports.can.interface", "socketcan mode needs an interface (e.g. vcan0)");
    if (c.has_bitrate_bps()) CheckRange(src, "transports.can.bitrate_bps", c.bitrate_bps(), 10e3, 1e6);
    for (const auto& [name, v] : {std::pair<std::string, uint32_t>{"initial_node_id", c.initial_node_id()},
                                  {"fastscan_node_id", c.fastscan_node_id()}}) {
      const bool present = name == "initial_node_id" ? c.has_initial_node_id() : c.has_fastscan_node_id();
      if (present && !((v >= 1 && v <= 127) || v == 255)) Bad(src, "transports.can." + name, std::to_string(v) + " is not 1..127 or 255");
    }
    if (c.has_loss()) CheckRange(src, "transports.can.loss", c.loss(), 0, 1);
    if (c.has_error_rate()) CheckRange(src, "transports.can.error_rate", c.error_rate(), 0, 1);
  }
  for (int i = 0; i < s.faults_size(); ++i) {
    const auto& f = s.faults(i);
    const std::string field = "faults[" + std::to_string(i) + "]";
    CheckRange(src, field + ".at_s", f.at_s(), 0, 1e9);
    const auto check_modules = [&](const google::protobuf::RepeatedField<uint32_t>& ms) {
      if (ms.empty()) Bad(src, field, "names no module");
      for (uint32_t m : ms) {
        if (m >= n) Bad(src, field, "module " + std::to_string(m) + " does not exist (chain of " + std::to_string(n) + ")");
      }
    };
    switch (f.kind_case()) {
      case sim::v1::Fault::kDeath: check_modules(f.death().modules()); break;
      case sim::v1::Fault::kRevive: check_modules(f.revive().modules()); break;
      case sim::v1::Fault::kReboot: check_modules(f.reboot().modules()); break;
      case sim::v1::Fault::kImuSignFlip: check_modules(f.imu_sign_flip().modules()); break;
      case sim::v1::Fault::kStuckEncoder:
        if (f.stuck_encoder().module() >= n) Bad(src, field + ".stuck_encoder.module", "does not exist");
        if (f.stuck_encoder().has_encoder() && f.stuck_encoder().encoder() != "output" && f.stuck_encoder().encoder() != "motor") {
          Bad(src, field + ".stuck_encoder.encoder", "'" + f.stuck_encoder().encoder() + "' is not output or motor");
        }
        break;
      case sim::v1::Fault::kDataRemoval:
        check_modules(f.data_removal().modules());
        CheckRange(src, field + ".data_removal.probability", f.data_removal().probability(), 0, 1);
        break;
      case sim::v1::Fault::kSpringSoftening:
        check_modules(f.spring_softening().modules());
        CheckRange(src, field + ".spring_softening.fraction", f.spring_softening().fraction(), 0, 0.5);
        CheckRange(src, field + ".spring_softening.over_s", f.spring_softening().over_s(), 0.001, 1e9);
        break;
      case sim::v1::Fault::kSerialCut:
        if (f.serial_cut().after_module() + 1 >= n) Bad(src, field + ".serial_cut.after_module", "there is no link after the last module");
        break;
      case sim::v1::Fault::kUdpLink:
        CheckLink(src, field + ".udp_link.to_module", f.udp_link().to_module());
        CheckLink(src, field + ".udp_link.to_host", f.udp_link().to_host());
        break;
      case sim::v1::Fault::kCanBusOff:
        if (f.can_bus_off().node().empty()) Bad(src, field + ".can_bus_off.node", "needs a node name (module-N)");
        break;
      case sim::v1::Fault::kCanBabbler:
        CheckRange(src, field + ".can_babbler.id", f.can_babbler().id(), 0, 0x7ff);
        CheckRange(src, field + ".can_babbler.duration_s", f.can_babbler().duration_s(), 1e-3, 1e6);
        break;
      case sim::v1::Fault::kCanErrorRate:
        CheckRange(src, field + ".can_error_rate", f.can_error_rate(), 0, 1);
        break;
      case sim::v1::Fault::KIND_NOT_SET:
        Bad(src, field, "names no fault");
    }
  }
}

// ---------------------------------------------------------------------------------------------

Emulator::Emulator(const sim::v1::Scenario& scenario) : scenario_(scenario) {
  const std::string src = "scenario";
  ValidateScenario(scenario_, src);
  const auto& s = scenario_;
  realtime_ = !s.has_realtime() || s.realtime();

  ChainConfig c;
  c.num_modules = s.has_modules() ? static_cast<int>(s.modules()) : 16;
  c.seed = s.has_seed() ? s.seed() : 1;
  const auto& p = s.physics();
  if (p.motor_model() == "thesis_a") c.module.plant = SeaPlantParams::ThesisModelA();
  if (p.has_spring_constant_nm_per_rad()) {
    c.module.plant.spring_constant_Nm_rad = p.spring_constant_nm_per_rad();
    c.module.firmware.spring_constant_Nm_rad = p.spring_constant_nm_per_rad();
  }
  if (p.has_load_inertia_kgm2()) c.module.plant.load_inertia_kgm2 = p.load_inertia_kgm2();
  if (p.has_load_damping_nms_per_rad()) c.module.plant.load_damping_Nms_rad = p.load_damping_nms_per_rad();
  if (p.has_output_friction_nm()) c.module.plant.output_friction_Nm = p.output_friction_nm();
  if (p.has_link_length_m()) {
    const double scale = p.link_length_m() / c.geometry.link_length_m();
    c.geometry.joint_from_input_m *= scale;
    c.geometry.output_from_joint_m *= scale;
  }
  if (p.has_body_frame()) c.body_frame = *BodyFrameKindFromName(p.body_frame());
  if (p.has_command_lifetime_ms()) c.module.firmware.command_lifetime_ms = p.command_lifetime_ms();
  if (p.lifetime_policy() == "hold_position") c.module.firmware.lifetime_policy = LifetimePolicy::kHoldPosition;
  if (p.lifetime_policy() == "damp") c.module.firmware.lifetime_policy = LifetimePolicy::kDamp;
  if (p.has_ambient_c()) c.module.thermal.ambient_C = p.ambient_c();
  const auto& se = s.sensors();
  if (se.has_encoder_noise_rad()) {
    c.module.sensors.output_encoder.noise_rad = se.encoder_noise_rad();
    c.module.sensors.motor_encoder.noise_rad = se.encoder_noise_rad();
  }
  if (se.has_encoder_bits()) {
    c.module.sensors.output_encoder.bits_per_turn = static_cast<int>(se.encoder_bits());
    c.module.sensors.motor_encoder.bits_per_turn = static_cast<int>(se.encoder_bits());
  }
  if (se.has_reported_position_noise_rad()) c.module.sensors.reported_position_noise_rad = se.reported_position_noise_rad();
  if (se.has_accel_noise_m_s2()) c.module.sensors.imu.accel_noise_m_s2 = se.accel_noise_m_s2();
  if (se.has_gyro_noise_rad_s()) c.module.sensors.imu.gyro_noise_rad_s = se.gyro_noise_rad_s();
  if (se.has_gyro_bias_walk_rad_s_sqrt_s()) c.module.sensors.imu.gyro_bias_walk_rad_s_sqrt_s = se.gyro_bias_walk_rad_s_sqrt_s();
  const auto& t = s.transports();
  if (t.udp().has_first_address()) {
    c.ipv4_base = ParseIpv4(src, "transports.udp.first_address", t.udp().first_address());
    c.ipv4_first_host = 0;
  }
  for (const uint32_t b : t.udp().address_blocks()) c.address_blocks.push_back(static_cast<int>(b));
  if (t.serial().has_baud()) c.serial_baud = t.serial().baud();

  // World.
  std::unique_ptr<World> world;
  const auto& w = s.world();
  if (w.has_prescribed()) {
    const auto& pr = w.prescribed();
    PrescribedMotion m;
    m.initial_roll_rad = pr.initial_roll_rad();
    m.initial_pitch_rad = pr.initial_pitch_rad();
    m.initial_yaw_rad = pr.initial_yaw_rad();
    if (pr.has_blend_s()) m.blend_s = pr.blend_s();
    for (const auto& seg : pr.segment()) {
      MotionSegment ms;
      ms.duration_s = seg.duration_s();
      ms.yaw_rate_rad_s = seg.yaw_rate_rad_s();
      ms.pitch_rate_rad_s = seg.pitch_rate_rad_s();
      ms.roll_rate_rad_s = seg.roll_rate_rad_s();
      ms.velocity_m_s = Eigen::Vector3d(seg.velocity_x_m_s(), seg.velocity_y_m_s(), seg.velocity_z_m_s());
      m.segments.push_back(ms);
    }
    m.roll_amplitude_rad = pr.roll_amplitude_rad();
    m.roll_frequency_Hz = pr.roll_frequency_hz();
    m.pitch_amplitude_rad = pr.pitch_amplitude_rad();
    m.pitch_frequency_Hz = pr.pitch_frequency_hz();
    world = std::make_unique<PrescribedWorld>(m);
  } else {
    world = std::make_unique<FixedWorld>(w.fixed().roll_rad(), w.fixed().pitch_rad(), w.fixed().yaw_rad());
  }
  if (w.has_constraint()) {
    EnvironmentConstraint env;
    env.kind = w.constraint().has_kind() ? w.constraint().kind() : "pole";
    env.schedule.clear();
    for (const auto& k : w.constraint().contact()) {
      const double a = k.has_amplitude_rad()
                           ? k.amplitude_rad()
                           : EnvironmentConstraint::PoleContactAmplitude(k.pole_radius_m(), c.geometry.link_length_m(),
                                                                         c.geometry.module_radius_m);
      env.schedule.push_back({k.start_s(), a});
    }
    if (w.constraint().has_stiffness_nm_per_rad()) env.stiffness_Nm_rad = w.constraint().stiffness_nm_per_rad();
    if (w.constraint().has_damping_nms_per_rad()) env.damping_Nms_rad = w.constraint().damping_nms_per_rad();
    world = std::make_unique<ConstrainedWorld>(std::move(world), env);
  }
  if (w.has_hold()) {
    HoldOptions h;
    h.start_s = w.hold().start_s();
    if (w.hold().has_duration_s()) h.duration_s = w.hold().duration_s();
    if (w.hold().has_stiffness_nm_per_rad()) h.stiffness_Nm_rad = w.hold().stiffness_nm_per_rad();
    if (w.hold().has_damping_nms_per_rad()) h.damping_Nms_rad = w.hold().damping_nms_per_rad();
    h.joints.assign(w.hold().joints().begin(), w.hold().joints().end());
    world = std::make_unique<HeldWorld>(std::move(world), h);
  }
  chain_ = std::make_unique<Chain>(c, std::move(world));
  if (t.serial().has_impairment()) {
    for (SerialLink& l : *chain_->mutable_wiring()) l.impairment = ToImpairment(t.serial().impairment());
  }

  // CAN.
  if (t.has_can()) {
    const auto& cc = t.can();
    CanNodeOptions node;
    if (cc.has_initial_node_id()) node.initial_node_id = static_cast<uint8_t>(cc.initial_node_id());
    if (cc.has_fastscan_node_id()) node.fastscan_node_id = static_cast<uint8_t>(cc.fastscan_node_id());
    if (cc.mode() == "socketcan") {
      drivers::SocketCanBus::Options so;
      so.interface = cc.interface();
      socketcan_ = std::make_shared<drivers::SocketCanBus>(so);
      network_ = std::make_unique<CanNetwork>(chain_.get(), socketcan_, node);
    } else {
      SimCanBusOptions bo;
      if (cc.has_bitrate_bps()) bo.bitrate_bps = cc.bitrate_bps();
      bus_ = std::make_unique<SimCanBus>(bo);
      if (cc.has_loss()) bus_->SetLoss(cc.loss(), c.seed + 11);
      if (cc.has_error_rate()) bus_->SetErrorRate(cc.error_rate(), c.seed + 12);
      network_ = std::make_unique<CanNetwork>(chain_.get(), bus_.get(), node);
      fine_service_ = true;
    }
  }

  // Transports on the I/O thread.
  const SimClock clock = [this] { return now_s(); };
  if (t.udp().enabled()) {
    UdpOptions uo;
    if (t.udp().has_port()) uo.port = static_cast<uint16_t>(t.udp().port());
    if (t.udp().has_multicast_group()) uo.multicast_group = t.udp().multicast_group();
    if (t.udp().has_discovery_port()) uo.discovery_port = static_cast<uint16_t>(t.udp().discovery_port());
    uo.to_module = ToImpairment(t.udp().to_module());
    uo.to_host = ToImpairment(t.udp().to_host());
    uo.seed = c.seed + 21;
    udp_ = std::make_unique<UdpServer>(io_, chain_.get(), clock, uo);
    if (!udp_->discovery_warning().empty()) warnings_.push_back("udp: " + udp_->discovery_warning());
  }
  if (t.tcp().enabled()) {
    TcpOptions to;
    if (t.tcp().has_port()) to.port = static_cast<uint16_t>(t.tcp().port());
    tcp_ = std::make_unique<TcpServer>(io_, chain_.get(), clock, to);
  }
  if (t.serial().enabled()) {
    pty_ = std::make_unique<PtyBridge>(io_, PtyOptions{t.serial().link()});
    PtyBridge* pty = pty_.get();
    chain_->AttachHostSerial({chain_->size() - 1, Port::kDistal},
                             [pty](std::span<const uint8_t> bytes) { pty->Write(bytes); });
    fine_service_ = true;
  }
  if (t.can().mode() == "hub") {
    hub_ = std::make_unique<CanHub>(io_, bus_.get(), CanHubOptions{t.can().hub_path()});
  }
  work_ = std::make_unique<asio::executor_work_guard<asio::io_context::executor_type>>(io_.get_executor());
  const bool busy_poll = t.io_busy_poll() && realtime_;
  io_thread_ = std::thread([this, busy_poll] {
    if (!busy_poll) {
      io_.run();
      return;
    }
    // Normal priority even when the process runs SCHED_FIFO: a real-time thread that never
    // sleeps would starve its core and be throttled by the kernel (sched_rt_runtime_us).
    sched_param normal{};
    pthread_setschedparam(pthread_self(), SCHED_OTHER, &normal);
    while (!io_.stopped()) io_.poll();
  });

  for (const auto& f : s.faults()) faults_.push_back({f.at_s(), f});
  std::stable_sort(faults_.begin(), faults_.end(),
                   [](const ScheduledFault& a, const ScheduledFault& b) { return a.at_s < b.at_s; });
  if (!s.sensor_log_file().empty()) {
    sensor_log_.open(s.sensor_log_file());
    if (!sensor_log_) throw std::runtime_error("sensor log: cannot write '" + s.sensor_log_file() + "'");
    // The header of the estimators' sensor log (estimators/README.md); vcan_sim may not include
    // the estimators, so the format is written here on its own.
    sensor_log_ << "# snake-sim sensor log: " << chain_->size() << " modules, seed " << c.seed << "\n"
                << "t_s,module,joint_rad,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,"
                   "gyro_z_rad_s,joint_command_rad\n";
  }
  if (!s.truth_file().empty()) {
    truth_.open(s.truth_file());
    if (!truth_) throw std::runtime_error("truth: cannot write '" + s.truth_file() + "'");
    truth_ << "t_s,module,serial,joint_rad,joint_rate_rad_s,x_m,y_m,z_m,qw,qx,qy,qz,wx_rad_s,wy_rad_s,wz_rad_s,"
              "fx_m_s2,fy_m_s2,fz_m_s2\n";
  }
  status_sink_ = [](const std::string& line) { std::fprintf(stderr, "%s\n", line.c_str()); };
  sim_wall_ns_.store(MonotonicNs());
  last_status_wall_ns_ = MonotonicNs();
  last_status_cpu_ns_ = ProcessCpuNs();
}

Emulator::~Emulator() {
  work_.reset();
  io_.stop();
  if (io_thread_.joinable()) io_thread_.join();
  // Transports close their sockets before the chain they serve goes away.
  hub_.reset();
  pty_.reset();
  tcp_.reset();
  udp_.reset();
}

std::shared_ptr<drivers::CanBus> Emulator::ConnectCan(const std::string& name) {
  return bus_ ? bus_->Connect(name) : nullptr;
}

double Emulator::now_s() const {
  const double sim = sim_now_.load();
  if (!realtime_) return sim;
  const double since = static_cast<double>(MonotonicNs() - sim_wall_ns_.load()) * 1e-9;
  return sim + std::clamp(since, 0.0, 2 * kTick_s);
}

void Emulator::ApplyFault(const sim::v1::Fault& f) {
  ++faults_applied_;
  const double now = chain_->time_s();
  const auto for_each = [&](const google::protobuf::RepeatedField<uint32_t>& ms, auto fn) {
    for (uint32_t m : ms) fn(chain_->module(static_cast<int>(m)));
  };
  switch (f.kind_case()) {
    case sim::v1::Fault::kDeath:
      for_each(f.death().modules(), [](Module& m) {
        ModuleFaults x = m.faults();
        x.dead = true;
        m.SetFaults(x);
      });
      break;
    case sim::v1::Fault::kRevive:
      for_each(f.revive().modules(), [&](Module& m) {
        ModuleFaults x = m.faults();
        x.dead = false;
        m.SetFaults(x);
        m.Reboot(now);  // power returns: the module boots again
      });
      break;
    case sim::v1::Fault::kReboot:
      for_each(f.reboot().modules(), [&](Module& m) { m.Reboot(now); });
      break;
    case sim::v1::Fault::kStuckEncoder: {
      Module& m = chain_->module(static_cast<int>(f.stuck_encoder().module()));
      if (f.stuck_encoder().encoder() == "motor") {
        m.sensor_faults()->motor_encoder_stuck = true;
      } else {
        m.sensor_faults()->output_encoder_stuck = true;
      }
      break;
    }
    case sim::v1::Fault::kImuSignFlip:
      for_each(f.imu_sign_flip().modules(), [](Module& m) { m.sensor_faults()->imu_sign_flip = true; });
      break;
    case sim::v1::Fault::kDataRemoval:
      for_each(f.data_removal().modules(), [&](Module& m) {
        ModuleFaults x = m.faults();
        x.data_removal_probability = f.data_removal().probability();
        x.remove_all_data = f.data_removal().probability() >= 1.0;
        m.SetFaults(x);
      });
      break;
    case sim::v1::Fault::kSpringSoftening:
      for_each(f.spring_softening().modules(), [&](Module& m) {
        ModuleFaults x = m.faults();
        x.softening_fraction = f.spring_softening().fraction();
        x.softening_start_s = now;
        x.softening_time_s = f.spring_softening().over_s();
        m.SetFaults(x);
      });
      break;
    case sim::v1::Fault::kSerialCut:
      chain_->CutLinkAfter(static_cast<int>(f.serial_cut().after_module()));
      break;
    case sim::v1::Fault::kUdpLink:
      if (udp_) {
        udp_->SetImpairment(ToImpairment(f.udp_link().to_module()), ToImpairment(f.udp_link().to_host()));
      } else {
        warnings_.push_back("a udp_link fault at t=" + std::to_string(now) + " s: UDP is not enabled");
      }
      break;
    case sim::v1::Fault::kCanBusOff:
      if (bus_) bus_->ForceBusOff(f.can_bus_off().node(), f.can_bus_off().recover());
      break;
    case sim::v1::Fault::kCanBabbler:
      if (bus_) {
        protocol::CanFrame frame = protocol::MakeCanFrame(f.can_babbler().id(), {0xff, 0xff, 0xff, 0xff});
        bus_->AddBabbler(frame, bus_->now_s(), f.can_babbler().duration_s());
      }
      break;
    case sim::v1::Fault::kCanErrorRate:
      if (bus_) bus_->SetErrorRate(f.can_error_rate(), chain_->config().seed + 31);
      break;
    case sim::v1::Fault::KIND_NOT_SET:
      break;
  }
}

void Emulator::ApplyDueFaults() {
  while (next_fault_ < faults_.size() && faults_[next_fault_].at_s <= chain_->time_s() + 1e-12) {
    ApplyFault(faults_[next_fault_].fault);
    ++next_fault_;
  }
}

void Emulator::WriteTruth() {
  if ((!truth_.is_open() && !sensor_log_.is_open()) || chain_->time_s() < next_truth_s_ - 1e-12) return;
  next_truth_s_ += scenario_.has_truth_period_s() ? scenario_.truth_period_s() : 0.01;
  const ChainTruth& t = chain_->truth();
  char line[512];
  if (sensor_log_.is_open()) {
    // NA for what a module does not report: everything of a dead module, a joint command that is
    // not a position command.
    const auto num = [](char* out, size_t size, double v, int digits) {
      if (std::isfinite(v)) {
        std::snprintf(out, size, "%.*f", digits, v);
      } else {
        std::snprintf(out, size, "NA");
      }
    };
    for (int i = 0; i < chain_->size(); ++i) {
      const Module& m = chain_->module(i);
      const bool dead = m.faults().dead;
      const ImuReading& imu = m.imu_reading();
      const double nan = std::numeric_limits<double>::quiet_NaN();
      char f[8][32];
      num(f[0], 32, dead ? nan : m.reported_position_rad(), 6);
      for (int k = 0; k < 3; ++k) {
        num(f[1 + k], 32, dead ? nan : imu.accel_m_s2[static_cast<size_t>(k)], 5);
        num(f[4 + k], 32, dead ? nan : imu.gyro_rad_s[static_cast<size_t>(k)], 6);
      }
      num(f[7], 32, dead ? nan : m.firmware_status().position_command_rad, 6);
      std::snprintf(line, sizeof line, "%.4f,%d,%s,%s,%s,%s,%s,%s,%s,%s\n", t.time_s, i, f[0], f[1], f[2], f[3], f[4],
                    f[5], f[6], f[7]);
      sensor_log_ << line;
    }
  }
  if (!truth_.is_open()) return;
  for (size_t i = 0; i < t.modules.size(); ++i) {
    const ModuleTruth& m = t.modules[i];
    const Eigen::Quaterniond q(m.world_pose.linear());
    const Eigen::Vector3d& p = m.world_pose.translation();
    std::snprintf(line, sizeof line,
                  "%.4f,%zu,%u,%.6f,%.6f,%.6f,%.6f,%.6f,%.7f,%.7f,%.7f,%.7f,%.6f,%.6f,%.6f,%.5f,%.5f,%.5f\n", t.time_s, i,
                  chain_->module(static_cast<int>(i)).identity().serial, m.joint_angle_rad, m.joint_rate_rad_s, p.x(),
                  p.y(), p.z(), q.w(), q.x(), q.y(), q.z(), m.angular_rate_rad_s.x(), m.angular_rate_rad_s.y(),
                  m.angular_rate_rad_s.z(), m.specific_force_m_s2.x(), m.specific_force_m_s2.y(),
                  m.specific_force_m_s2.z());
    truth_ << line;
  }
}

void Emulator::ServiceComms(double t_s) {
  served_s_ = std::max(served_s_, t_s);
  if (pty_) pty_->Drain(chain_.get());
  chain_->ServiceSerial(t_s);
  if (bus_) bus_->AdvanceTo(t_s);
  if (network_) network_->Service(t_s, false);
  if (hub_) hub_->Flush();
}

void Emulator::Tick() {
  ApplyDueFaults();
  chain_->Step();
  const double t = chain_->time_s();
  ServiceComms(t);
  if (network_) network_->Service(t, true);
  WriteTruth();
  sim_now_.store(t);
  sim_wall_ns_.store(MonotonicNs());
}

void Emulator::AdvanceTo(double t_s) {
  if (realtime_) {
    throw std::logic_error("Emulator::AdvanceTo: the scenario runs in real time (realtime: false for simulated time)");
  }
  constexpr double kEps = 1e-12;
  for (;;) {
    const double tick_start = chain_->time_s();
    const double tick_end = tick_start + kTick_s;
    // The next point to serve: the next 100 us sub-step of this tick after what was served
    // (Run()'s grid), or the tick itself.
    double next = tick_end;
    if (fine_service_) {
      const double k = std::floor((served_s_ - tick_start) / kFineStep_s + 1e-6) + 1;
      next = std::min(tick_end, tick_start + k * kFineStep_s);
    }
    if (next > t_s + kEps) break;
    if (next >= tick_end - kEps) {
      Tick();
    } else {
      ServiceComms(next);
    }
  }
  if (t_s > served_s_) ServiceComms(t_s);
}

int64_t EmulatorTime::NowNs() {
  last_ns_ = std::max(last_ns_, static_cast<int64_t>(std::llround(emulator_->served_s() * 1e9)));
  return last_ns_;
}

void EmulatorTime::SleepUntilNs(int64_t t_ns) {
  emulator_->AdvanceTo(static_cast<double>(t_ns) * 1e-9);
  // Simulated time reaches t_ns exactly; the max() keeps NowNs() >= t_ns despite rounding.
  last_ns_ = std::max({last_ns_, t_ns, static_cast<int64_t>(std::llround(emulator_->served_s() * 1e9))});
}

std::string Emulator::StatusLine() {
  const int64_t wall = MonotonicNs();
  const int64_t cpu = ProcessCpuNs();
  const double sim = chain_->time_s();
  const double dwall = static_cast<double>(wall - last_status_wall_ns_) * 1e-9;
  const double rate = dwall > 0 ? (sim - last_status_sim_s_) / dwall : 0;
  const double cpu_pct = dwall > 0 ? 100.0 * static_cast<double>(cpu - last_status_cpu_ns_) * 1e-9 / dwall : 0;
  last_status_wall_ns_ = wall;
  last_status_cpu_ns_ = cpu;
  last_status_sim_s_ = sim;
  int dead = 0;
  uint32_t faulted = 0;
  for (int i = 0; i < chain_->size(); ++i) {
    dead += chain_->module(i).faults().dead;
    faulted += chain_->module(i).firmware_status().fault_mask != 0;
  }
  char line[512];
  int n = std::snprintf(line, sizeof line, "snake-sim t=%.1fs x%.2f cpu=%.1f%% modules=%d dead=%d faulted=%u faults_injected=%llu",
                        sim, rate, cpu_pct, chain_->size(), dead, faulted,
                        static_cast<unsigned long long>(faults_applied_));
  std::string s(line, static_cast<size_t>(n));
  if (udp_) {
    const TransportStats u = udp_->stats();
    s += " udp=" + std::to_string(u.received) + "/" + std::to_string(u.sent) + " lost=" + std::to_string(u.lost);
  }
  if (tcp_) {
    const TransportStats tc = tcp_->stats();
    s += " tcp=" + std::to_string(tc.received) + "/" + std::to_string(tc.sent);
  }
  if (pty_) {
    const TransportStats p = pty_->stats();
    s += " serial=" + std::to_string(p.received) + "B/" + std::to_string(p.sent) + "B";
  }
  if (bus_) {
    const SimCanBusStats b = bus_->stats();
    char can[128];
    std::snprintf(can, sizeof can, " can=%llu frames load=%.1f%% errors=%llu", static_cast<unsigned long long>(b.frames),
                  100 * bus_->TakeLoad(), static_cast<unsigned long long>(b.error_frames));
    s += can;
    if (hub_) s += " hub_clients=" + std::to_string(hub_->clients());
  }
  return s;
}

void Emulator::Run(double max_sim_s) {
  const double duration = scenario_.duration_s();
  const double status_period = scenario_.has_status_period_s() ? scenario_.status_period_s() : 1.0;
  const int64_t tick_ns = 1000000;
  int64_t deadline = MonotonicNs();
  int64_t next_status = deadline + static_cast<int64_t>(status_period * 1e9);
  double next_status_sim = chain_->time_s() + status_period;
  while (!stop_.load()) {
    const double t = chain_->time_s();
    if (duration > 0 && t >= duration - 1e-9) break;
    if (max_sim_s >= 0 && t >= max_sim_s - 1e-9) break;
    if (realtime_) {
      if (fine_service_) {
        // Serve the buses every 100 us so a client's frames are answered within the tick.
        for (int k = 1; k < 10; ++k) {
          SleepUntilNs(deadline + k * tick_ns / 10);
          ServiceComms(t + k * kFineStep_s);
        }
      }
      deadline += tick_ns;
      SleepUntilNs(deadline);
      const int64_t late = MonotonicNs() - deadline;
      if (late > 50 * tick_ns) deadline = MonotonicNs();  // suspended: do not race to catch up
    } else if (fine_service_) {
      for (int k = 1; k < 10; ++k) ServiceComms(t + k * kFineStep_s);
    }
    Tick();
    const bool due = realtime_ ? MonotonicNs() >= next_status : chain_->time_s() >= next_status_sim;
    if (due && status_sink_) {
      status_sink_(StatusLine());
      next_status += static_cast<int64_t>(status_period * 1e9);
      next_status_sim += status_period;
    }
  }
}

}  // namespace snake::vcan_sim
