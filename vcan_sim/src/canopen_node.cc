#include "snake/vcan_sim/canopen_node.h"

#include "snake/protocol/can_decode.h"

#include <cmath>
#include <string>

#include "snake/common/bytes.h"
#include "snake/vcan_sim/chain.h"
#include "snake/vcan_sim/sim_can_bus.h"

namespace snake::vcan_sim {

using protocol::CanFrame;
namespace canopen = protocol::canopen;
namespace od = protocol::od;
namespace pdo = protocol::pdo;
namespace sdo = protocol::sdo;

namespace {

uint8_t ErrorRegister(uint32_t fault_mask) {
  if (fault_mask == 0) return 0;
  uint8_t reg = canopen::kErrRegGeneric;
  using protocol::FaultCode;
  using protocol::FaultMaskBit;
  if (fault_mask & FaultMaskBit(FaultCode::kOverCurrent)) reg |= canopen::kErrRegCurrent;
  if (fault_mask & (FaultMaskBit(FaultCode::kOverVoltage) | FaultMaskBit(FaultCode::kUnderVoltage))) {
    reg |= canopen::kErrRegVoltage;
  }
  if (fault_mask & FaultMaskBit(FaultCode::kOverTemperature)) reg |= canopen::kErrRegTemperature;
  if (fault_mask & (FaultMaskBit(FaultCode::kCommunication) | FaultMaskBit(FaultCode::kCommandExpired) |
                    FaultMaskBit(FaultCode::kNeighborLink))) {
    reg |= canopen::kErrRegCommunication;
  }
  return reg;
}

double* LoopField(PidGains* g, uint8_t sub) {
  switch (sub) {
    case 1: return &g->kp;
    case 2: return &g->ki;
    case 3: return &g->kd;
    case 4: return &g->deadzone;
    case 5: return &g->punch;
    case 6: return &g->output_max;
    case 7: return &g->integral_limit;
    default: return nullptr;
  }
}

}  // namespace

CanopenNode::CanopenNode(Module* module, const CanNodeOptions& options)
    : module_(module),
      options_(options),
      lss_(protocol::lss::Identity{module->identity().vendor_id, module->identity().product_code,
                                   module->identity().revision, module->identity().serial},
           options.initial_node_id,
           protocol::lss::Slave::Options{options.fastscan_node_id, true}),
      od_(od::SnakeModuleEntries()),
      sdo_(options.initial_node_id, &od_),
      node_id_(options.initial_node_id) {
  const ModuleIdentity& id = module->identity();
  od_.SetNumber(od::kIdentity, 1, id.vendor_id);
  od_.SetNumber(od::kIdentity, 2, id.product_code);
  od_.SetNumber(od::kIdentity, 3, id.revision);
  od_.SetNumber(od::kIdentity, 4, id.serial);
  od_.SetNumber(od::kModuleInfo, 1, static_cast<double>(id.type));
  od_.SetString(od::kModuleInfo, 2, id.firmware_version);
  od_.SetString(od::kModuleInfo, 3, id.hardware_version);
  uint8_t mac[6];
  for (int i = 0; i < 6; ++i) mac[i] = static_cast<uint8_t>(id.mac >> (8 * (5 - i)));
  od_.SetString(od::kModuleInfo, 6, std::string_view(reinterpret_cast<const char*>(mac), 6));
  od_.set_write_hook([this](const od::Entry& e, std::span<const uint8_t> data) {
    return OnDictionaryWrite(e, data);
  });
  last_boot_count_ = module->boot_count();
}

void CanopenNode::Emit(const CanFrame& frame, double t_s) {
  if (send_ && send_(frame, t_s + options_.response_latency_s)) ++stats_.frames_out;
}

void CanopenNode::Boot(double t_s) {
  booted_ = true;
  node_id_ = lss_.active_node_id();
  sdo_.set_node_id(node_id_);
  pending_command_.reset();
  sync_count_ = 0;
  if (!configured()) {
    state_ = canopen::NmtState::kBootUp;  // initialisation: only LSS is served
    return;
  }
  Emit(canopen::EncodeHeartbeat(node_id_, canopen::NmtState::kBootUp), t_s);
  state_ = canopen::NmtState::kPreOperational;
  next_heartbeat_s_ = t_s;
  last_fault_mask_ = 0;
}

void CanopenNode::RefreshDictionary() {
  const FeedbackSnapshot s = module_->snapshot();
  od_.SetNumber(od::kErrorRegister, 0, ErrorRegister(s.status.fault_mask));
  od_.SetNumber(od::kFaultStatus, 1, s.status.fault_mask);
  od_.SetNumber(od::kFaultStatus, 2, s.status.limit_mask);
  od_.SetNumber(od::kRpdo1Communication, 1, canopen::CobId(canopen::FunctionCode::kRpdo1, node_id_));
  const canopen::FunctionCode tpdo[4] = {canopen::FunctionCode::kTpdo1, canopen::FunctionCode::kTpdo2,
                                         canopen::FunctionCode::kTpdo3, canopen::FunctionCode::kTpdo4};
  for (int i = 0; i < 4; ++i) {
    od_.SetNumber(static_cast<uint16_t>(od::kTpdo1Communication + i), 1, canopen::CobId(tpdo[i], node_id_));
  }
  od_.SetNumber(od::kModuleInfo, 4, module_->boot_count());
  for (Port p : {Port::kProximal, Port::kDistal}) {
    const NeighborEntry n = module_->neighbor(p);
    const uint16_t index = p == Port::kProximal ? od::kNeighborProximal : od::kNeighborDistal;
    od_.SetNumber(index, 1, n.present ? 1 : 0);
    od_.SetNumber(index, 2, n.present ? n.vendor_id : 0);
    od_.SetNumber(index, 3, n.present ? n.product_code : 0);
    od_.SetNumber(index, 4, n.present ? n.revision : 0);
    od_.SetNumber(index, 5, n.present ? n.serial : 0);
    od_.SetNumber(index, 6, n.present ? static_cast<double>(n.remote_port) : 0);
    od_.SetNumber(index, 8, n.present && n.link_invalid ? 1 : 0);
  }
  module_->WithConfig([&](FirmwareConfig* c) {
    const PidGains* loops[3] = {&c->position, &c->velocity, &c->torque};
    for (int l = 0; l < 3; ++l) {
      const auto index = static_cast<uint16_t>(od::kPositionGains + l);
      PidGains g = *loops[l];
      for (uint8_t sub = 1; sub <= 7; ++sub) {
        double v = *LoopField(&g, sub);
        if (sub == 7 && std::isnan(v)) v = g.output_max;
        od_.SetNumber(index, sub, v);
      }
      od_.SetNumber(index, 8, g.d_on_measurement ? 1 : 0);
    }
    od_.SetNumber(od::kActuator, 1, c->spring_constant_Nm_rad);
    od_.SetNumber(od::kActuator, 2, c->deflection_offset_rad);
    od_.SetNumber(od::kActuator, 3, c->torque_feedforward_pwm_per_Nm);
    od_.SetNumber(od::kCommandLifetime, 0, c->command_lifetime_ms);
    od_.SetNumber(od::kLifetimePolicy, 0, static_cast<double>(c->lifetime_policy));
  });
}

sdo::Abort CanopenNode::OnDictionaryWrite(const od::Entry& e, std::span<const uint8_t> data) {
  if (od::TypeSize(e.type) == 0) return sdo::Abort::kNone;
  const double v = od::DecodeNumber(e.type, data.data());
  if (e.index >= od::kPositionGains && e.index <= od::kTorqueGains) {
    module_->WithConfig([&](FirmwareConfig* c) {
      PidGains* g = e.index == od::kPositionGains ? &c->position
                    : e.index == od::kVelocityGains ? &c->velocity
                                                    : &c->torque;
      if (e.subindex == 8) {
        g->d_on_measurement = v != 0;
      } else if (double* f = LoopField(g, e.subindex)) {
        *f = v;
      }
    });
  } else if (e.index == od::kActuator) {
    module_->WithConfig([&](FirmwareConfig* c) {
      if (e.subindex == 1) c->spring_constant_Nm_rad = v;
      if (e.subindex == 2) c->deflection_offset_rad = v;
      if (e.subindex == 3) c->torque_feedforward_pwm_per_Nm = v;
    });
  } else if (e.index == od::kCommandLifetime) {
    module_->WithConfig([&](FirmwareConfig* c) { c->command_lifetime_ms = static_cast<uint32_t>(v); });
  } else if (e.index == od::kLifetimePolicy) {
    module_->WithConfig([&](FirmwareConfig* c) { c->lifetime_policy = static_cast<LifetimePolicy>(v); });
  } else if (e.index == od::kActions && e.subindex == 1) {
    clear_requested_ = true;
  }
  return sdo::Abort::kNone;
}

void CanopenNode::OnSync(double t_s) {
  ++stats_.syncs;
  if (pending_command_) {
    CommandUpdate u;
    u.has_position = u.has_velocity = u.has_torque = true;
    u.position_rad = pending_command_->position_rad;
    u.velocity_rad_s = pending_command_->velocity_rad_s;
    u.torque_Nm = pending_command_->torque_Nm;
    if (module_->SubmitCommand(u)) {
      ack_sequence_ = pending_command_->sequence;
    } else {
      ++stats_.rpdos_refused;
    }
    pending_command_.reset();
  }
  const FeedbackSnapshot s = module_->snapshot();
  pdo::MotionFeedback m;
  m.position_rad = static_cast<float>(s.reported_position_rad);
  m.velocity_rad_s = static_cast<float>(s.status.velocity_rad_s);
  m.torque_Nm = static_cast<float>(s.status.torque_Nm);
  m.ack_sequence = ack_sequence_;
  uint8_t status = static_cast<uint8_t>((tpdo_counter_++ & 0x0f) << pdo::kStatusCounterShift);
  if (s.status.fault_mask != 0) status |= pdo::kStatusFaultLatched;
  if (s.status.limit_mask != 0) status |= pdo::kStatusLimiting;
  if (s.status.command_expired) status |= pdo::kStatusCommandExpired;
  if (s.status.pwm_limit < 1.0) status |= pdo::kStatusDerating;
  m.status = status;
  CanFrame f;
  pdo::EncodeMotion(node_id_, m, &f);
  Emit(f, t_s);
  pdo::ImuFeedback imu;
  for (size_t i = 0; i < 3; ++i) {
    imu.accel_m_s2[i] = static_cast<float>(s.imu.accel_m_s2[i]);
    imu.gyro_rad_s[i] = static_cast<float>(s.imu.gyro_rad_s[i]);
  }
  imu.saturated = s.imu.saturated;
  pdo::EncodeImu(node_id_, imu, &f);
  Emit(f, t_s);
  ++sync_count_;
  const auto every = [&](uint16_t comm) {
    const double n = od_.GetNumber(comm, 2).value_or(10);
    return n >= 1 && sync_count_ % static_cast<uint32_t>(n) == 0;
  };
  if (every(0x1802)) {
    pdo::PowerFeedback p;
    p.motor_current_A = static_cast<float>(s.readings.current_A);
    p.bus_voltage_V = static_cast<float>(s.readings.bus_voltage_V);
    p.winding_temperature_C = static_cast<float>(s.status.winding_C);
    p.board_temperature_C = static_cast<float>(s.readings.board_C);
    pdo::EncodePower(node_id_, p, &f);
    Emit(f, t_s);
  }
  if (every(0x1803)) {
    pdo::SpringFeedback sp;
    sp.deflection_rad = static_cast<float>(s.status.deflection_rad);
    sp.motor_position_rad = static_cast<float>(s.status.motor_rad);
    sp.fault_mask = static_cast<uint16_t>(s.status.fault_mask & 0xffff);
    sp.limit_mask = static_cast<uint16_t>(s.status.limit_mask & 0xffff);
    pdo::EncodeSpring(node_id_, sp, &f);
    Emit(f, t_s);
  }
}

void CanopenNode::OnFrame(const CanFrame& frame, double t_s) {
  if (module_->faults().dead || frame.error() || frame.extended()) return;
  ++stats_.frames_in;
  CanFrame reply;
  if (frame.id() == canopen::kLssMasterToSlaveId) {
    if (lss_.OnFrame(frame, &reply)) Emit(reply, t_s);
    return;
  }
  if (frame.id() == 0x000) {
    canopen::NmtCommand cmd;
    uint8_t target = 0;
    if (canopen::DecodeNmt(frame, &cmd, &target) != protocol::DecodeStatus::kOk) return;
    if (target != 0 && (!configured() || target != node_id_)) return;
    switch (cmd) {
      case canopen::NmtCommand::kStart:
        if (configured()) state_ = canopen::NmtState::kOperational;
        break;
      case canopen::NmtCommand::kStop:
        if (configured()) state_ = canopen::NmtState::kStopped;
        break;
      case canopen::NmtCommand::kEnterPreOperational:
        if (configured()) state_ = canopen::NmtState::kPreOperational;
        break;
      case canopen::NmtCommand::kResetNode:
        lss_.ApplyPendingNodeId();
        module_->Reboot(t_s);
        last_boot_count_ = module_->boot_count();
        Boot(t_s);
        break;
      case canopen::NmtCommand::kResetCommunication:
        lss_.ApplyPendingNodeId();
        Boot(t_s);
        break;
    }
    return;
  }
  if (!configured() || state_ == canopen::NmtState::kStopped) return;
  const canopen::CobIdInfo info = canopen::ClassifyCobId(frame.id());
  if (info.service == canopen::Service::kSync) {
    if (state_ == canopen::NmtState::kOperational) OnSync(t_s);
    return;
  }
  if (info.node_id != node_id_) return;
  if (info.service == canopen::Service::kRpdo && info.pdo_number == 1) {
    if (state_ != canopen::NmtState::kOperational) return;
    uint8_t node = 0;
    pdo::CyclicCommand c;
    if (pdo::DecodeCommand(frame, &node, &c) == protocol::DecodeStatus::kOk) {
      pending_command_ = c;  // applied at the next SYNC (synchronous RPDO)
      ++stats_.rpdos;
    }
    return;
  }
  if (info.service == canopen::Service::kSdoRx) {
    ++stats_.sdo_requests;
    if ((frame.data[0] >> 5) == 2) RefreshDictionary();  // an upload reads fresh values
    if (sdo_.OnFrame(frame, t_s, &reply)) Emit(reply, t_s);
    if (clear_requested_) {
      clear_requested_ = false;
      module_->ClearFaultsNow();
    }
  }
}

void CanopenNode::Poll(double t_s) {
  if (module_->faults().dead) return;
  const uint32_t boots = module_->boot_count();
  if (boots != last_boot_count_) {
    // The module rebooted (fault injection): a power cycle for the CAN side too.
    last_boot_count_ = boots;
    lss_.PowerCycle();
    booted_ = false;
  }
  if (!booted_) Boot(t_s);
  if (!configured()) return;
  CanFrame out;
  if (sdo_.Poll(t_s, &out)) Emit(out, t_s);
  const double period_s = od_.GetNumber(od::kHeartbeatTime, 0).value_or(0) * 1e-3;
  if (period_s > 0 && t_s >= next_heartbeat_s_) {
    Emit(canopen::EncodeHeartbeat(node_id_, state_), t_s);
    next_heartbeat_s_ = std::max(next_heartbeat_s_ + period_s, t_s);
  }
  if (state_ == canopen::NmtState::kPreOperational || state_ == canopen::NmtState::kOperational) {
    const uint32_t mask = module_->snapshot().status.fault_mask;
    const uint32_t raised = mask & ~last_fault_mask_;
    for (int bit = 0; bit < 31; ++bit) {
      if (raised & (1u << bit)) {
        Emit(canopen::EncodeEmcy(node_id_, canopen::EmcyForFault(static_cast<protocol::FaultCode>(bit + 1), mask)), t_s);
        ++stats_.emcys;
      }
    }
    if (mask == 0 && last_fault_mask_ != 0) {
      Emit(canopen::EncodeEmcy(node_id_, canopen::EmcyForFault(protocol::FaultCode::kNone, 0)), t_s);
      ++stats_.emcys;
    }
    last_fault_mask_ = mask;
  }
}

// ---- networks ----

CanNetwork::CanNetwork(Chain* chain, SimCanBus* bus, const CanNodeOptions& options) {
  for (int i = 0; i < chain->size(); ++i) {
    auto node = std::make_unique<CanopenNode>(&chain->module(i), options);
    CanopenNode* n = node.get();
    const int handle = bus->AddNode("module-" + std::to_string(i),
                                    [n](const CanFrame& f, double t) { n->OnFrame(f, t); });
    n->set_send([bus, handle](const CanFrame& f, double at) { return bus->NodeSend(handle, f, at); });
    nodes_.push_back(std::move(node));
  }
}

CanNetwork::CanNetwork(Chain* chain, std::shared_ptr<drivers::CanBus> external, const CanNodeOptions& options)
    : external_(std::move(external)), rx_(256) {
  for (int i = 0; i < chain->size(); ++i) {
    auto node = std::make_unique<CanopenNode>(&chain->module(i), options);
    drivers::CanBus* bus = external_.get();
    node->set_send([bus](const CanFrame& f, double) { return bus->TrySend(f); });
    nodes_.push_back(std::move(node));
  }
}

void CanNetwork::Service(double t_s, bool timers) {
  if (external_) {
    for (;;) {
      const size_t n = external_->Poll(rx_);
      for (size_t k = 0; k < n; ++k) {
        const protocol::CanFrameCheck check = protocol::CheckCanFrame(rx_[k].frame);
        ++monitor_.frames;
        ++monitor_.by_service[static_cast<size_t>(check.cob.service)];
        if (check.status != protocol::DecodeStatus::kOk) {
          if (monitor_.not_well_formed++ == 0) monitor_.first_bad = rx_[k].frame;
        }
        for (auto& node : nodes_) node->OnFrame(rx_[k].frame, t_s);
      }
      if (n < rx_.size()) break;
    }
  }
  if (timers) {
    for (auto& node : nodes_) node->Poll(t_s);
  }
}

}  // namespace snake::vcan_sim
