#include "snake/vcan_sim/module.h"

#include <algorithm>
#include <cmath>

namespace snake::vcan_sim {
namespace {

using protocol::FaultCode;
using protocol::FaultMaskBit;

constexpr double kNaNf = std::numeric_limits<double>::quiet_NaN();

uint64_t ToMicros(double s) { return s <= 0 ? 0 : static_cast<uint64_t>(std::llround(s * 1e6)); }

// Copies the present fields of a protobuf loop into an update.
template <typename Update>
void ReadLoop(const v1::LoopGains& g, Update* u) {
  if (g.has_kp()) u->kp = g.kp();
  if (g.has_ki()) u->ki = g.ki();
  if (g.has_kd()) u->kd = g.kd();
  if (g.has_deadzone()) u->deadzone = g.deadzone();
  if (g.has_punch()) u->punch = g.punch();
  if (g.has_output_max()) u->output_max = g.output_max();
  if (g.has_integral_limit()) u->integral_limit = g.integral_limit();
  if (g.has_d_on_measurement()) u->d_on_measurement = g.d_on_measurement();
}

template <typename Update>
void ApplyLoop(const Update& u, PidGains* g) {
  if (u.kp) g->kp = *u.kp;
  if (u.ki) g->ki = *u.ki;
  if (u.kd) g->kd = *u.kd;
  if (u.deadzone) g->deadzone = *u.deadzone;
  if (u.punch) g->punch = *u.punch;
  if (u.output_max) g->output_max = *u.output_max;
  if (u.integral_limit) g->integral_limit = *u.integral_limit;
  if (u.d_on_measurement) g->d_on_measurement = *u.d_on_measurement;
}

void WriteLoop(const PidGains& g, v1::LoopGains* out) {
  out->set_kp(static_cast<float>(g.kp));
  out->set_ki(static_cast<float>(g.ki));
  out->set_kd(static_cast<float>(g.kd));
  out->set_deadzone(static_cast<float>(g.deadzone));
  out->set_punch(static_cast<float>(g.punch));
  out->set_output_max(static_cast<float>(g.output_max));
  out->set_integral_limit(static_cast<float>(std::isnan(g.integral_limit) ? g.output_max : g.integral_limit));
  out->set_d_on_measurement(g.d_on_measurement);
}

void WriteIdentity(uint32_t serial, uint64_t mac, uint32_t ipv4, uint32_t vendor, uint32_t product,
                   uint32_t revision, uint8_t type, v1::Identity* id) {
  id->set_serial(serial);
  id->set_mac(mac);
  id->set_ipv4(ipv4);
  id->set_vendor_id(vendor);
  id->set_product_code(product);
  id->set_revision(revision);
  id->set_type(static_cast<v1::ModuleType>(type));
}

// Lowest set fault code of a mask, for a rejection's `fault` field.
v1::FaultCode FirstFault(uint32_t mask) {
  for (int bit = 0; bit < 31; ++bit) {
    if (mask & (1u << bit)) return static_cast<v1::FaultCode>(bit + 1);
  }
  return v1::FAULT_CODE_NONE;
}

}  // namespace

Module::Module(const ModuleConfig& config, const ModuleIdentity& identity, uint64_t seed)
    : config_(config),
      identity_(identity),
      plant_(config.plant),
      thermal_plant_(config.thermal),
      firmware_(config.firmware),
      sensors_(config.sensors, seed),
      spring_nominal_Nm_rad_(config.plant.spring_constant_Nm_rad),
      comm_rng_(seed ^ 0x5a5a5a5a5a5a5a5aull) {
  firmware_.Reset(thermal_plant_.body_C());
  // Stagger the announcements so that the modules do not all talk at once.
  next_announce_s_[0] = comm_rng_.Uniform(0, config_.announce_period_s);
  next_announce_s_[1] = comm_rng_.Uniform(0, config_.announce_period_s);
  inbox_.reserve(16);
  applying_.reserve(16);
  snapshot_ = firmware_.status();
}

void Module::SetFaults(const ModuleFaults& faults) {
  std::lock_guard<std::mutex> lock(mu_);
  faults_ = faults;
  faults_.softening_fraction = std::clamp(faults_.softening_fraction, 0.0, 0.5);
}

ModuleFaults Module::faults() const {
  std::lock_guard<std::mutex> lock(mu_);
  return faults_;
}

ModuleStats Module::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

NeighborEntry Module::neighbor(Port port) const {
  std::lock_guard<std::mutex> lock(mu_);
  return neighbors_[static_cast<int>(port) - 1];
}

FirmwareStatus Module::firmware_status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return snapshot_;
}

double Module::uptime_s(double now_s) const { return now_s - boot_s_; }

bool Module::SubmitCommand(const CommandUpdate& command) {
  std::lock_guard<std::mutex> lock(mu_);
  if (faults_.dead || snapshot_.fault_mask != 0) return false;
  Transaction t;
  t.command = command;
  inbox_.push_back(t);
  return true;
}

uint32_t Module::ClearFaultsNow() {
  std::lock_guard<std::mutex> lock(mu_);
  const uint32_t left = firmware_.ClearFaults();
  snapshot_.fault_mask = firmware_.status().fault_mask;
  return left;
}

FeedbackSnapshot Module::snapshot() const {
  std::lock_guard<std::mutex> lock(mu_);
  return FeedbackSnapshot{snapshot_, imu_snapshot_, readings_snapshot_, reported_snapshot_, faults_.dead};
}

uint32_t Module::boot_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_.boot_count;
}

void Module::Reboot(double now_s) {
  std::lock_guard<std::mutex> lock(mu_);
  firmware_.Reset(thermal_plant_.body_C());
  pwm_ = 0;
  sequence_ = 0;
  boot_s_ = now_s;
  ++stats_.boot_count;
  neighbors_[0] = NeighborEntry{};
  neighbors_[1] = NeighborEntry{};
  lease_client_ = 0;
  lease_until_s_ = -1;
  inbox_.clear();
  upstream_port_.reset();
  snapshot_ = firmware_.status();
}

void Module::Apply(const Transaction& t, double now_s) {
  FirmwareConfig* c = firmware_.mutable_config();
  if (t.clear_fault) firmware_.ClearFaults();
  ApplyLoop(t.loops[0], &c->position);
  ApplyLoop(t.loops[1], &c->velocity);
  ApplyLoop(t.loops[2], &c->torque);
  if (t.spring_constant) c->spring_constant_Nm_rad = *t.spring_constant;
  if (t.deflection_offset) c->deflection_offset_rad = *t.deflection_offset;
  if (t.torque_feedforward) c->torque_feedforward_pwm_per_Nm = *t.torque_feedforward;
  if (t.lifetime_ms) c->command_lifetime_ms = *t.lifetime_ms;
  if (t.policy) c->lifetime_policy = *t.policy;
  if (t.command.any() && !firmware_.ApplyCommand(t.command, now_s - boot_s_)) ++stats_.commands_dropped;
  ++stats_.transactions_applied;
}

void Module::Tick(double now_s, double dt, const ImuTruth& imu) {
  bool dead = false;
  bool reset = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    dead = faults_.dead;
    applying_.swap(inbox_);
    for (const Transaction& t : applying_) {
      if (t.reset) {
        reset = true;
        break;
      }
      Apply(t, now_s);
    }
    applying_.clear();
    if (faults_.softening_fraction > 0) {
      const double progress =
          std::clamp((now_s - faults_.softening_start_s) / faults_.softening_time_s, 0.0, 1.0);
      plant_.set_spring_constant(spring_nominal_Nm_rad_ * (1.0 - faults_.softening_fraction * progress));
    }
  }
  if (reset) Reboot(now_s);
  if (dead) {
    pwm_ = 0;
    return;
  }
  const SensorReadings readings =
      sensors_.Sample(plant_.state(), config_.supply_voltage_V, thermal_plant_.body_C());
  imu_ = sensors_.SampleImu(imu.specific_force_m_s2, imu.angular_rate_rad_s, dt);
  pwm_ = firmware_.Tick(readings, now_s - boot_s_, dt);
  reported_position_rad_ = sensors_.ReportedPosition(readings.output_rad);
  std::lock_guard<std::mutex> lock(mu_);
  snapshot_ = firmware_.status();
  imu_snapshot_ = imu_;
  readings_snapshot_ = readings;
  reported_snapshot_ = reported_position_rad_;
}

void Module::StepPhysics(double external_torque_Nm, double dt, double) {
  plant_.Step(pwm_, external_torque_Nm, dt);
  thermal_plant_.Step(plant_.state().winding_current_A, dt);
}

size_t Module::Encode(std::span<uint8_t> out) {
  const protocol::MetaResult r = protocol::EncodeMeta(tx_msg_, out);
  if (!r.ok()) return 0;
  ++stats_.replies;
  return r.size;
}

void Module::FillHeader(const v1::MetaMessage& request, double now_s, v1::Header* h) {
  h->set_protocol_version(v1::PROTOCOL_VERSION_1);
  h->set_sequence(sequence_++);
  const v1::Header& rh = request.header();
  if (rh.has_sequence()) h->set_ack_sequence(rh.sequence());
  if (rh.has_host_tx_time_us()) h->set_host_tx_time_us(rh.host_tx_time_us());
  if (rh.has_client_id()) h->set_client_id(rh.client_id());
  const uint64_t t_us = ToMicros(now_s - boot_s_);
  h->set_module_rx_time_us(t_us);
  h->set_module_tx_time_us(t_us);
}

size_t Module::Reject(const v1::MetaMessage& request, double now_s, v1::RejectCode code,
                      const std::string& field, const std::string& detail, std::span<uint8_t> reply) {
  ++stats_.rejections;
  tx_msg_.Clear();
  FillHeader(request, now_s, tx_msg_.mutable_header());
  auto* r = tx_msg_.mutable_rejection();
  r->set_code(code);
  if (!field.empty()) r->set_field(field);
  if (!detail.empty()) r->set_detail(detail);
  if (code == v1::REJECT_CODE_FAULT_LATCHED) r->set_fault(FirstFault(snapshot_.fault_mask));
  return Encode(reply);
}

void Module::FillFeedback(v1::Feedback* f) {
  const FirmwareStatus& s = snapshot_;
  const double p_drop = faults_.remove_all_data ? 1.0 : faults_.data_removal_probability;
  const bool encoders = p_drop <= 0 || !comm_rng_.Bernoulli(p_drop);
  const bool accel = p_drop <= 0 || !comm_rng_.Bernoulli(p_drop);
  const bool gyro = p_drop <= 0 || !comm_rng_.Bernoulli(p_drop);
  if (encoders) {
    f->set_position_rad(static_cast<float>(reported_snapshot_));
    f->set_velocity_rad_s(static_cast<float>(s.velocity_rad_s));
    f->set_torque_nm(static_cast<float>(s.torque_Nm));
    f->set_deflection_rad(static_cast<float>(s.deflection_rad));
    f->set_motor_position_rad(static_cast<float>(s.motor_rad));
  }
  f->set_motor_current_a(static_cast<float>(readings_snapshot_.current_A));
  f->set_bus_voltage_v(static_cast<float>(readings_snapshot_.bus_voltage_V));
  f->set_board_temperature_c(static_cast<float>(readings_snapshot_.board_C));
  f->set_winding_temperature_c(static_cast<float>(s.winding_C));
  if (accel) {
    auto* a = f->mutable_accelerometer_m_s2();
    a->set_x(static_cast<float>(imu_snapshot_.accel_m_s2[0]));
    a->set_y(static_cast<float>(imu_snapshot_.accel_m_s2[1]));
    a->set_z(static_cast<float>(imu_snapshot_.accel_m_s2[2]));
  }
  if (gyro) {
    auto* g = f->mutable_gyro_rad_s();
    g->set_x(static_cast<float>(imu_snapshot_.gyro_rad_s[0]));
    g->set_y(static_cast<float>(imu_snapshot_.gyro_rad_s[1]));
    g->set_z(static_cast<float>(imu_snapshot_.gyro_rad_s[2]));
  }
  f->set_fault_flags(s.fault_mask);
  f->set_limit_flags(s.limit_mask);
  f->set_position_command_rad(static_cast<float>(s.position_command_rad));
  f->set_velocity_command_rad_s(static_cast<float>(s.velocity_command_rad_s));
  f->set_torque_command_nm(static_cast<float>(s.torque_command_Nm));
  f->set_pwm(static_cast<float>(s.pwm));
}

void Module::FillInfo(double now_s, v1::Info* info) {
  const ModuleIdentity& id = identity_;
  WriteIdentity(id.serial, id.mac, id.ipv4, id.vendor_id, id.product_code, id.revision,
                static_cast<uint8_t>(id.type), info->mutable_identity());
  info->set_hardware_version(id.hardware_version);
  info->set_firmware_version(id.firmware_version);
  for (Port p : {Port::kProximal, Port::kDistal}) {
    const NeighborEntry& n = neighbors_[static_cast<int>(p) - 1];
    if (!n.present) continue;
    v1::Neighbor* out = p == Port::kProximal ? info->mutable_proximal() : info->mutable_distal();
    WriteIdentity(n.serial, n.mac, n.ipv4, n.vendor_id, n.product_code, n.revision, n.type,
                  out->mutable_identity());
    out->set_remote_port(static_cast<v1::Port>(n.remote_port));
    out->set_age_ms(static_cast<uint32_t>(std::max(0.0, (now_s - n.last_rx_s) * 1e3)));
    out->set_link_invalid(n.link_invalid);
  }
  info->set_boot_count(stats_.boot_count);
  info->set_uptime_ms(static_cast<uint64_t>(std::max(0.0, (now_s - boot_s_) * 1e3)));
  const FirmwareConfig& c = firmware_.config();
  auto* g = info->mutable_gains();
  WriteLoop(c.position, g->mutable_position());
  WriteLoop(c.velocity, g->mutable_velocity());
  WriteLoop(c.torque, g->mutable_torque());
  g->set_spring_constant_nm_per_rad(static_cast<float>(c.spring_constant_Nm_rad));
  g->set_deflection_offset_rad(static_cast<float>(c.deflection_offset_rad));
  g->set_torque_feedforward_pwm_per_nm(static_cast<float>(c.torque_feedforward_pwm_per_Nm));
  info->set_command_lifetime_ms(c.command_lifetime_ms);
  info->set_lifetime_policy(static_cast<v1::LifetimePolicy>(c.lifetime_policy));
}

size_t Module::HandleMeta(std::span<const uint8_t> payload, double now_s, std::span<uint8_t> reply) {
  std::lock_guard<std::mutex> lock(mu_);
  if (faults_.dead) return 0;
  ++stats_.messages;
  const protocol::MetaResult r = protocol::DecodeMeta(payload, &rx_msg_);
  if (!r.ok()) {
    const v1::RejectCode code = r.status == protocol::MetaStatus::kUnsupportedVersion
                                    ? v1::REJECT_CODE_UNSUPPORTED_VERSION
                                    : r.status == protocol::MetaStatus::kOutOfRange
                                          ? v1::REJECT_CODE_OUT_OF_RANGE
                                          : v1::REJECT_CODE_MALFORMED;
    if (r.status == protocol::MetaStatus::kMalformed) rx_msg_.Clear();
    return Reject(rx_msg_, now_s, code, r.field, r.ToString(), reply);
  }
  return HandleLocked(rx_msg_, now_s, reply, 0);
}

size_t Module::HandleLocked(const v1::MetaMessage& m, double now_s, std::span<uint8_t> reply,
                            uint32_t serial_source) {
  Transaction t;
  bool settings = false;
  if (m.has_command()) {
    const v1::Command& c = m.command();
    CommandUpdate& u = t.command;
    if (c.has_position_rad()) {
      u.has_position = true;
      u.position_rad = c.position_rad();
    }
    if (c.has_velocity_rad_s()) {
      u.has_velocity = true;
      u.velocity_rad_s = c.velocity_rad_s();
    }
    if (c.has_torque_nm() || c.has_feedforward_torque_nm()) {
      // Both terms enter the same summing junction (Fig. 8.6); NaN only if neither is a number.
      u.has_torque = true;
      const double a = c.has_torque_nm() ? static_cast<double>(c.torque_nm()) : kNaNf;
      const double b = c.has_feedforward_torque_nm() ? static_cast<double>(c.feedforward_torque_nm()) : kNaNf;
      u.torque_Nm = std::isnan(a) && std::isnan(b) ? kNaNf
                                                   : (std::isnan(a) ? 0.0 : a) + (std::isnan(b) ? 0.0 : b);
    }
    if (c.has_pwm()) {
      u.has_pwm = true;
      u.pwm = c.pwm();
    }
    if (c.has_gains()) {
      settings = true;
      const v1::ControllerGains& g = c.gains();
      if (g.has_position()) ReadLoop(g.position(), &t.loops[0]);
      if (g.has_velocity()) ReadLoop(g.velocity(), &t.loops[1]);
      if (g.has_torque()) ReadLoop(g.torque(), &t.loops[2]);
      if (g.has_spring_constant_nm_per_rad()) t.spring_constant = g.spring_constant_nm_per_rad();
      if (g.has_deflection_offset_rad()) t.deflection_offset = g.deflection_offset_rad();
      if (g.has_torque_feedforward_pwm_per_nm()) t.torque_feedforward = g.torque_feedforward_pwm_per_nm();
    }
    if (c.has_command_lifetime_ms()) {
      settings = true;
      t.lifetime_ms = c.command_lifetime_ms();
    }
    if (c.has_lifetime_policy()) {
      settings = true;
      t.policy = static_cast<LifetimePolicy>(c.lifetime_policy());
    }
  }
  if (m.has_request()) {
    t.clear_fault = m.request().clear_fault();
    t.reset = m.request().reset();
  }
  const bool motion = t.command.any();
  const uint32_t client = m.header().client_id();
  if ((motion || settings) && now_s < lease_until_s_ && client != lease_client_) {
    return Reject(m, now_s, v1::REJECT_CODE_LOCKED_BY_OTHER, "header.client_id",
                  "commands are locked by client " + std::to_string(lease_client_) + " for " +
                      std::to_string(static_cast<int>((lease_until_s_ - now_s) * 1e3)) + " ms more",
                  reply);
  }
  if (motion && snapshot_.fault_mask != 0 && !t.clear_fault) {
    return Reject(m, now_s, v1::REJECT_CODE_FAULT_LATCHED, "command",
                  "a fault is latched; send request.clear_fault first", reply);
  }
  if (motion) {
    const uint32_t lifetime_ms =
        t.lifetime_ms ? *t.lifetime_ms : firmware_.config().command_lifetime_ms;
    lease_client_ = client;
    lease_until_s_ = lifetime_ms > 0 ? now_s + lifetime_ms * 1e-3 : -1;
  }
  if (motion || settings || t.clear_fault || t.reset) inbox_.push_back(t);

  if (!m.has_request() || !(m.request().info() || m.request().feedback())) return 0;
  tx_msg_.Clear();
  FillHeader(m, now_s, tx_msg_.mutable_header());
  if (serial_source != 0) tx_msg_.mutable_header()->set_source_serial(serial_source);
  if (m.request().feedback()) FillFeedback(tx_msg_.mutable_feedback());
  if (m.request().info()) FillInfo(now_s, tx_msg_.mutable_info());
  return Encode(reply);
}

size_t Module::MakeAnnounce(Port port, double now_s, std::span<uint8_t> out) {
  // next_announce_s_ belongs to the simulation thread: check it before taking the lock.
  double& next = next_announce_s_[static_cast<int>(port) - 1];
  if (now_s < next) return 0;
  std::lock_guard<std::mutex> lock(mu_);
  if (faults_.dead) return 0;
  next += config_.announce_period_s;
  if (next < now_s) next = now_s + config_.announce_period_s;
  tx_msg_.Clear();
  auto* a = tx_msg_.mutable_link_announce();
  const ModuleIdentity& id = identity_;
  WriteIdentity(id.serial, id.mac, id.ipv4, id.vendor_id, id.product_code, id.revision,
                static_cast<uint8_t>(id.type), a->mutable_identity());
  a->set_port(static_cast<v1::Port>(port));
  const protocol::MetaResult r = protocol::EncodeMeta(tx_msg_, out);
  if (!r.ok()) return 0;
  ++stats_.announces_sent;
  return r.size;
}

void Module::ReceiveAnnounce(Port port, const v1::LinkAnnounce& a, double now_s) {
  NeighborEntry& n = neighbors_[static_cast<int>(port) - 1];
  const v1::Identity& id = a.identity();
  n.present = true;
  n.serial = id.serial();
  n.mac = id.mac();
  n.ipv4 = id.ipv4();
  n.vendor_id = id.vendor_id();
  n.product_code = id.product_code();
  n.revision = id.revision();
  n.type = static_cast<uint8_t>(id.type());
  n.remote_port = a.port() == v1::PORT_DISTAL ? Port::kDistal : Port::kProximal;
  n.last_rx_s = now_s;
  // The mechanical interface pairs a proximal port with a distal one (spec 9.5).
  n.link_invalid = n.remote_port == port || a.port() == v1::PORT_UNSPECIFIED;
  if (n.link_invalid) firmware_.RaiseFault(FaultCode::kNeighborLink);
  ++stats_.announces_received;
}

void Module::ExpireNeighbors(double now_s) {
  std::lock_guard<std::mutex> lock(mu_);
  for (NeighborEntry& n : neighbors_) {
    if (n.present && now_s - n.last_rx_s > config_.neighbor_timeout_s) n.present = false;
  }
}

void Module::OnSerialFrame(Port port, std::span<const uint8_t> payload, double now_s,
                           const SerialSend& send) {
  std::array<uint8_t, protocol::kMaxMetaBytes> reply{};
  std::array<uint8_t, protocol::kMaxMetaBytes> forward{};
  size_t reply_size = 0;
  size_t forward_size = 0;
  Port forward_port = OtherPort(port);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (faults_.dead) return;
    if (!protocol::DecodeMeta(payload, &rx_msg_).ok()) return;  // a bad frame is dropped
    const v1::MetaMessage& m = rx_msg_;
    if (m.has_link_announce()) {
      ReceiveAnnounce(port, m.link_announce(), now_s);
      return;
    }
    const v1::Header& h = m.header();
    const auto pass_on = [&](Port out_port) {
      if (h.hops() >= 64) return;
      v1::MetaMessage copy = m;
      copy.mutable_header()->set_hops(h.hops() + 1);
      const protocol::MetaResult r = protocol::EncodeMeta(copy, forward);
      if (!r.ok()) return;
      forward_size = r.size;
      forward_port = out_port;
      ++stats_.serial_forwarded;
    };
    if (h.has_source_serial() && !h.has_destination_serial()) {
      // A reply travelling toward the host.
      if (h.source_serial() != identity_.serial && upstream_port_) pass_on(*upstream_port_);
    } else {
      upstream_port_ = port;  // host traffic comes from this side
      const bool broadcast = h.has_destination_serial() && h.destination_serial() == 0xffffffffu;
      const bool mine = !h.has_destination_serial() || h.destination_serial() == identity_.serial;
      if (broadcast || !mine) pass_on(OtherPort(port));
      if (broadcast || mine) reply_size = HandleLocked(m, now_s, reply, identity_.serial);
    }
  }
  if (reply_size > 0) send(port, std::span<const uint8_t>(reply.data(), reply_size));
  if (forward_size > 0) send(forward_port, std::span<const uint8_t>(forward.data(), forward_size));
}

}  // namespace snake::vcan_sim
