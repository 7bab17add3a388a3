#include "snake/drivers/meta_group.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "snake/drivers/discovery.h"
#include "snake/protocol/meta_codec.h"

namespace snake::drivers {
namespace {

constexpr uint32_t kCommandExpiredBit = 1u << (snake::v1::FAULT_CODE_COMMAND_EXPIRED - 1);

float Or(bool has, float v) { return has ? v : kNotCommanded; }

// Sequence numbers wrap at 2^32: compare by signed difference.
int32_t SeqDiff(uint32_t a, uint32_t b) { return static_cast<int32_t>(a - b); }

void FillFeedback(const snake::v1::Feedback& f, JointFeedback* out) {
  out->position_rad = Or(f.has_position_rad(), f.position_rad());
  out->velocity_rad_s = Or(f.has_velocity_rad_s(), f.velocity_rad_s());
  out->torque_Nm = Or(f.has_torque_nm(), f.torque_nm());
  out->deflection_rad = Or(f.has_deflection_rad(), f.deflection_rad());
  out->motor_position_rad = Or(f.has_motor_position_rad(), f.motor_position_rad());
  out->motor_current_A = Or(f.has_motor_current_a(), f.motor_current_a());
  out->bus_voltage_V = Or(f.has_bus_voltage_v(), f.bus_voltage_v());
  out->board_temperature_C = Or(f.has_board_temperature_c(), f.board_temperature_c());
  out->winding_temperature_C = Or(f.has_winding_temperature_c(), f.winding_temperature_c());
  const bool a = f.has_accelerometer_m_s2();
  out->accel_m_s2 = {Or(a, f.accelerometer_m_s2().x()), Or(a, f.accelerometer_m_s2().y()),
                     Or(a, f.accelerometer_m_s2().z())};
  const bool g = f.has_gyro_rad_s();
  out->gyro_rad_s = {Or(g, f.gyro_rad_s().x()), Or(g, f.gyro_rad_s().y()), Or(g, f.gyro_rad_s().z())};
  out->fault_flags = f.fault_flags();
  out->limit_flags = f.limit_flags();
  out->command_expired = (f.fault_flags() & kCommandExpiredBit) != 0;
}

}  // namespace

MetaGroup::MetaGroup(MetaLink* link, std::vector<MetaMember> members, const Options& options, TimeSource& time)
    : link_(link), options_(options), time_(time) {
  if (link_ == nullptr) throw std::invalid_argument("meta group: no link");
  if (members.empty()) throw std::invalid_argument("meta group on " + link_->name() + ": no members");
  std::set<uint64_t> seen;
  for (const MetaMember& m : members) {
    const uint64_t key = link_->routed() ? m.serial : (uint64_t{m.address.ipv4} << 16 | m.address.port);
    if (!seen.insert(key).second) {
      throw std::invalid_argument("meta group on " + link_->name() + ": " + m.name + " appears twice");
    }
    Member mm;
    mm.address = m.address;
    mm.serial = m.serial;
    mm.name = m.name;
    members_.push_back(std::move(mm));
  }
  tx_.resize(protocol::kMaxMetaBytes);
  // Touch every field once so protobuf allocates the sub-messages now, not in Cycle().
  snake::v1::Header* h = request_.mutable_header();
  h->set_sequence(1);
  request_.mutable_command()->set_position_rad(0);
  request_.mutable_command()->mutable_gains()->mutable_position()->set_kp(0);
  request_.mutable_command()->mutable_gains()->mutable_velocity()->set_kp(0);
  request_.mutable_request()->set_feedback(true);
  request_.Clear();
  snake::v1::Feedback* f = reply_.mutable_feedback();
  f->mutable_accelerometer_m_s2()->set_x(0);
  f->mutable_gyro_rad_s()->set_x(0);
  reply_.mutable_header()->set_sequence(1);
  reply_.Clear();
}

std::vector<MetaMember> MetaGroup::MembersFrom(const Registry& registry) {
  std::vector<MetaMember> out;
  const auto ordered = registry.Ordered();
  if (ordered.empty()) throw std::invalid_argument("meta group: the registry's chain is not numbered");
  for (size_t i = 0; i < ordered.size(); ++i) {
    const ModuleRecord* r = ordered[i];
    if (r->chain_index != static_cast<int>(i)) {
      throw std::invalid_argument("meta group: chain index " + std::to_string(i) + " is missing from the registry");
    }
    out.push_back({r->address, r->identity.serial, "module " + std::to_string(i) + " (" + r->address_text + ")"});
  }
  return out;
}

int MetaGroup::FindMember(const MetaRx& rx, const snake::v1::Header& h) const {
  for (size_t i = 0; i < members_.size(); ++i) {
    const Member& m = members_[i];
    if (link_->routed() ? (h.has_source_serial() && h.source_serial() == m.serial)
                        : (rx.source_ipv4 == m.address.ipv4 && rx.source_port == m.address.port)) {
      return static_cast<int>(i);
    }
  }
  return -1;
}

bool MetaGroup::Accept(int index, const MetaRx& rx, JointFeedback* out, CycleResult* result) {
  Member& m = members_[static_cast<size_t>(index)];
  const snake::v1::Header& h = reply_.header();
  if (!h.has_ack_sequence() || h.client_id() != options_.client_id) {
    ++m.stats.foreign;  // an answer to somebody else's request
    return false;
  }
  const int32_t age = SeqDiff(m.sequence, h.ack_sequence());
  // The module's own counter and clock: backwards on an answer to the current request means a
  // reboot (both restart at boot); backwards on an older answer is reordering.
  if (h.has_sequence() && h.has_module_tx_time_us()) {
    if (m.have_module_clock && SeqDiff(h.sequence(), m.module_sequence) < 0) {
      if (age == 0 && h.module_tx_time_us() < m.module_tx_us) {
        ++m.stats.reboots;
        ++result->reboots_detected;
        // A reboot restores the module's stored gains: the group's go to it again.
        if (gains_.any()) m.gains_pending = true;
        m.module_sequence = h.sequence();
        m.module_tx_us = h.module_tx_time_us();
      } else {
        ++m.stats.reordered;
      }
    } else {
      m.have_module_clock = true;
      m.module_sequence = h.sequence();
      m.module_tx_us = h.module_tx_time_us();
    }
  }
  if (age > 0) {
    ++m.stats.late;
    return false;
  }
  if (age < 0) {
    ++m.stats.foreign;  // answers a request we never sent
    return false;
  }
  if (m.answered) {
    ++m.stats.duplicates;
    return false;
  }
  if (reply_.has_rejection()) {
    ++m.rejections;
  } else if (m.gains_pending && m.gains_sent_sequence == m.sequence) {
    m.gains_pending = false;  // the request that carried them was taken
  }
  m.answered = true;
  const int64_t rtt = rx.rx_ns - m.tx_ns;
  m.stats.round_trip.Record(rtt);
  out->round_trip_ns = rtt;
  out->rx_ns = rx.rx_ns;
  if (reply_.has_feedback()) FillFeedback(reply_.feedback(), out);
  return true;
}

CycleResult MetaGroup::Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                             std::span<JointFeedback> feedback) {
  const CycleResult r = Begin(commands, feedback);
  if (!open_) return r;
  Collect(deadline_ns, feedback);
  return End(feedback);
}

CycleResult MetaGroup::Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) {
  if (open_) End(feedback);  // the previous cycle's accounting, before this one starts
  CycleResult& result = pending_;
  result = CycleResult{};
  const size_t n = members_.size();
  result.started_ns = time_.NowNs();
  result.finished_ns = result.started_ns;
  if (flushed_ || commands.size() != n || feedback.size() != n) {
    result.status = CycleStatus::kNotConfigured;
    return result;
  }
  size_t sent = 0;
  for (size_t i = 0; i < n; ++i) {
    Member& m = members_[i];
    const JointCommand& c = commands[i];
    request_.Clear();
    snake::v1::Header* h = request_.mutable_header();
    h->set_protocol_version(snake::v1::PROTOCOL_VERSION_1);
    h->set_sequence(++m.sequence);
    h->set_client_id(options_.client_id);
    if (link_->routed()) h->set_destination_serial(m.serial);
    request_.mutable_request()->set_feedback(true);
    m.answered = false;
    feedback[i].fresh = false;
    const int64_t now = time_.NowNs();
    if (c.expires_ns != 0) {
      if (c.expires_ns <= now) {
        ++m.stats.commands_expired;  // a stale command is never sent; feedback still is asked
        ++result.expired_commands;
      } else {
        // Every setpoint, NaN included: the command is the whole set for this cycle, and a
        // module holds a setpoint until it is replaced (spec 5.3), so an absent field would
        // leave the last gait's position loop on under a release (as CAN's fixed RPDO sends all).
        snake::v1::Command* cmd = request_.mutable_command();
        cmd->set_position_rad(c.position_rad);
        cmd->set_velocity_rad_s(c.velocity_rad_s);
        cmd->set_torque_nm(c.torque_Nm);
        cmd->set_feedforward_torque_nm(c.feedforward_torque_Nm);
        if (options_.lifetime_from_expiry) {
          const int64_t left_ms = (c.expires_ns - now + 999999) / 1000000;
          cmd->set_command_lifetime_ms(static_cast<uint32_t>(std::clamp<int64_t>(left_ms, 1, 60000)));
        }
      }
    }
    if (m.gains_pending) {
      snake::v1::ControllerGains* g = request_.mutable_command()->mutable_gains();
      if (!std::isnan(gains_.position_kp_Nm_rad)) g->mutable_position()->set_kp(gains_.position_kp_Nm_rad);
      if (!std::isnan(gains_.position_kd_Nms_rad)) g->mutable_position()->set_kd(gains_.position_kd_Nms_rad);
      if (!std::isnan(gains_.velocity_kp_Nms_rad)) g->mutable_velocity()->set_kp(gains_.velocity_kp_Nms_rad);
      m.gains_sent_sequence = m.sequence;
    }
    h->set_host_tx_time_us(static_cast<uint64_t>(now / 1000));
    const protocol::MetaResult r = protocol::EncodeMeta(request_, tx_);
    m.tx_ns = now;
    ++m.stats.requests;
    if (r.ok() && link_->Send(m.address, std::span<const uint8_t>(tx_.data(), r.size))) {
      ++sent;
      if (request_.has_command() && request_.command().has_position_rad()) {  // setpoints, not gains alone
        ++m.stats.commands_sent;
      }
    } else {
      ++m.stats.send_errors;
      m.answered = true;  // nothing to wait for
    }
  }
  sent_ = sent;
  waiting_ = sent;
  open_ = true;
  result.status = CycleStatus::kOk;  // sent (or not); End() gives the cycle's verdict
  return result;
}

bool MetaGroup::Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) {
  if (!open_ || feedback.size() != members_.size()) return false;
  CycleResult& result = pending_;
  while (waiting_ > 0) {
    MetaRx rx;
    if (!link_->Receive(&rx)) {
      if (time_.NowNs() >= deadline_ns) break;
      if (!options_.busy_poll) link_->WaitReadable(deadline_ns);
      continue;
    }
    if (!protocol::DecodeMeta(rx.payload, &reply_).ok()) continue;  // counted by nobody: garbage
    const int m = FindMember(rx, reply_.header());
    if (m < 0) continue;
    JointFeedback& out = feedback[static_cast<size_t>(m)];
    if (Accept(m, rx, &out, &result)) {
      out.fresh = true;
      out.missed_cycles = 0;
      --waiting_;
    }
  }
  return waiting_ == 0;
}

CycleResult MetaGroup::End(std::span<JointFeedback> feedback) {
  const size_t n = members_.size();
  if (!open_ || feedback.size() != n) {
    CycleResult r;
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  open_ = false;
  CycleResult& result = pending_;
  for (size_t i = 0; i < n; ++i) {
    Member& m = members_[i];
    JointFeedback& out = feedback[i];
    if (out.fresh) {
      ++m.stats.fresh;
      ++result.fresh;
    } else {
      out.fresh = false;
      ++out.missed_cycles;
      ++m.stats.missed;
      ++result.missing;
    }
  }
  result.finished_ns = time_.NowNs();
  if (sent_ == 0) {
    result.status = CycleStatus::kSendFailed;
    result.any_send_failed = true;
  } else if (result.missing == 0) {
    result.status = CycleStatus::kOk;
  } else {
    result.status = result.fresh > 0 ? CycleStatus::kPartial : CycleStatus::kNoFeedback;
  }
  return result;
}

bool MetaGroup::SetGains(const GainsRequest& gains) {
  if (!gains.valid()) return false;
  // Merged into what the modules should hold: a set that leaves a gain out does not undo an
  // earlier one still on its way (and a rebooted module gets the whole of it).
  gains_.Merge(gains);
  for (Member& m : members_) m.gains_pending = true;
  return true;
}

int MetaGroup::GainsPending() const {
  int n = 0;
  for (const Member& m : members_) n += m.gains_pending;
  return n;
}

void MetaGroup::Flush() {
  flushed_ = true;
  link_->FlushQueues();
}

void MetaGroup::Resume() {
  link_->FlushQueues();
  flushed_ = false;
}

}  // namespace snake::drivers
