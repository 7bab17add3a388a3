#include "snake/drivers/can_group.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "snake/protocol/can_timing.h"
#include "snake/protocol/object_dictionary.h"

namespace snake::drivers {

namespace canopen = protocol::canopen;
namespace pdo = protocol::pdo;
using protocol::CanFrame;
using protocol::DecodeStatus;

namespace {

std::string BitrateText(double bps) {
  char b[32];
  if (bps >= 1e6 && std::fmod(bps, 1e5) == 0) {
    std::snprintf(b, sizeof b, "%g Mbit/s", bps / 1e6);
  } else {
    std::snprintf(b, sizeof b, "%g kbit/s", bps / 1e3);
  }
  return b;
}

[[noreturn]] void Bad(const std::string& field, const std::string& what) {
  throw std::invalid_argument("CanGroup::Options::" + field + ": " + what);
}

uint8_t NextSequence(uint8_t s) { return s == 255 ? 1 : static_cast<uint8_t>(s + 1); }
uint8_t PreviousSequence(uint8_t s) { return s <= 1 ? 255 : static_cast<uint8_t>(s - 1); }

}  // namespace

std::string CanBudgetRefusal(const pdo::BudgetOptions& o) {
  const pdo::CyclicBudget b = pdo::ComputeCyclicBudget(o);
  if (b.utilisation <= o.utilisation_limit) return {};
  char text[256];
  std::snprintf(text, sizeof text, "%d modules at %g Hz need %.0f %% of %s; the highest rate within %.0f %% is %.1f Hz",
                o.num_modules, o.rate_hz, 100 * b.utilisation, BitrateText(o.bitrate_bps).c_str(),
                100 * o.utilisation_limit, b.max_rate_hz);
  return text;
}

CanGroup::CanGroup(CanopenMaster& master, const Options& options)
    : master_(master), bus_(master.bus()), time_(master.time()), options_(options) {
  const auto& ids = options_.node_ids;
  if (ids.empty()) Bad("node_ids", "empty: a group needs at least one module");
  index_of_node_.fill(-1);
  for (size_t i = 0; i < ids.size(); ++i) {
    const uint8_t id = ids[i];
    if (id < canopen::kMinNodeId || id > canopen::kMaxNodeId) {
      Bad("node_ids", "chain index " + std::to_string(i) + ": node-ID " + std::to_string(id) + " is outside 1..127");
    }
    if (index_of_node_[id] >= 0) {
      Bad("node_ids", "node-ID " + std::to_string(id) + " appears twice (chain indices " +
                          std::to_string(index_of_node_[id]) + " and " + std::to_string(i) + ")");
    }
    index_of_node_[id] = static_cast<int16_t>(i);
  }
  if (!(options_.bitrate_bps > 0)) Bad("bitrate_bps", "must be positive");
  if (!(options_.rate_hz > 0)) Bad("rate_hz", "must be positive");
  if (options_.slow_divider < 1 || options_.slow_divider > 240) {
    Bad("slow_divider", std::to_string(options_.slow_divider) + " is outside 1..240 (CiA 301 transmission types)");
  }
  if (!(options_.utilisation_limit > 0 && options_.utilisation_limit <= 1)) Bad("utilisation_limit", "must be in (0, 1]");
  if (!(options_.poll_step_s > 0)) Bad("poll_step_s", "must be positive");
  if (options_.gain_writes_per_cycle < 1 || options_.gain_writes_per_cycle > 128) {
    Bad("gain_writes_per_cycle", std::to_string(options_.gain_writes_per_cycle) + " is outside 1..128");
  }
  if (!(options_.gain_write_timeout_s > 0 && options_.gain_write_timeout_s <= 10)) {
    Bad("gain_write_timeout_s", "must be in (0, 10] s");
  }
  if (options_.gain_write_retries < 0 || options_.gain_write_retries > 100) {
    Bad("gain_write_retries", std::to_string(options_.gain_write_retries) + " is outside 0..100");
  }
  if (options_.rx_batch == 0) Bad("rx_batch", "must be at least 1");
  pdo::BudgetOptions b;
  b.num_modules = static_cast<int>(ids.size());
  b.bitrate_bps = options_.bitrate_bps;
  b.rate_hz = options_.rate_hz;
  b.slow_divider = options_.slow_divider;
  b.utilisation_limit = options_.utilisation_limit;
  budget_ = pdo::ComputeCyclicBudget(b);
  const std::string refusal = CanBudgetRefusal(b);
  if (!refusal.empty()) throw std::invalid_argument("CanGroup '" + options_.name + "': " + refusal);
  poll_step_ns_ = std::max<int64_t>(1, static_cast<int64_t>(std::llround(options_.poll_step_s * 1e9)));
  // Lower bounds of the frames' times on the wire: no stuff bits, no intermission.
  min_rpdo_bits_ = protocol::UnstuffedFrameBits(7, false) - 3;
  min_sync_bits_ = protocol::UnstuffedFrameBits(0, false) - 3;
  min_tpdo_bits_ = protocol::UnstuffedFrameBits(8, false) - 3;
  modules_.resize(ids.size());
  for (size_t i = 0; i < ids.size(); ++i) modules_[i].node_id = ids[i];
  link_.resize(ids.size());
  can_.resize(ids.size());
  rx_.resize(options_.rx_batch);
}

void CanGroup::Start() {
  for (size_t i = 0; i < modules_.size(); ++i) {
    const uint8_t id = modules_[i].node_id;
    for (uint16_t comm : {static_cast<uint16_t>(protocol::od::kTpdo1Communication + 2),
                          static_cast<uint16_t>(protocol::od::kTpdo1Communication + 3)}) {
      const SdoResult r = master_.WriteUnsigned(id, comm, 2, static_cast<uint32_t>(options_.slow_divider), 1);
      if (!r.ok()) {
        throw std::runtime_error("CanGroup '" + options_.name + "': chain index " + std::to_string(i) +
                                 ": cannot set the TPDO3/4 transmission type: " + r.Describe(id, comm, 2));
      }
    }
  }
  for (ModuleState& m : modules_) {
    if (!master_.SendNmt(canopen::NmtCommand::kStart, m.node_id)) {
      throw std::runtime_error("CanGroup '" + options_.name + "': node " + std::to_string(m.node_id) +
                               ": the bus refused the NMT start");
    }
    master_.Monitor(m.node_id);
    m.last_counter = -1;
    m.slow_phase = -1;
  }
  // The NMT starts on the bus before the first cycle (a Flush() would drop them otherwise).
  master_.PumpUntil(time_.NowNs() + 2'000'000);
  // Boot-ups from before are not reboots during this group's run.
  for (ModuleState& m : modules_) m.boot_ups = master_.node(m.node_id).boot_ups;
  started_ = true;
}

void CanGroup::CheckReboots(CycleResult* result) {
  for (size_t i = 0; i < modules_.size(); ++i) {
    ModuleState& m = modules_[i];
    const uint32_t b = master_.node(m.node_id).boot_ups;
    if (b == m.boot_ups) continue;
    link_[i].reboots += b - m.boot_ups;
    ++result->reboots_detected;
    m.boot_ups = b;
    // A restarted module counts afresh; its old counter and slow-PDO phase mean nothing now.
    m.last_counter = -1;
    m.slow_phase = -1;
    // A reboot restores the stored gains: the whole set goes again.
    m.in_flight = -1;
    MarkGainsDue(m, gains_);
  }
}

bool CanGroup::Complete() const {
  const auto divider = static_cast<uint64_t>(options_.slow_divider);
  for (const ModuleState& m : modules_) {
    if (!m.answered || !m.imu_seen) return false;
    const bool slow_due = m.slow_phase >= 0 && sync_index_ % divider == static_cast<uint64_t>(m.slow_phase);
    if (slow_due && !(m.power_seen && m.spring_seen)) return false;
  }
  return true;
}

void CanGroup::HandleMotion(int index, const CanRxFrame& rx, bool in_window, std::span<JointFeedback> feedback) {
  const auto i = static_cast<size_t>(index);
  ModuleState& m = modules_[i];
  ModuleLinkStats& l = link_[i];
  uint8_t node = 0;
  pdo::MotionFeedback mf;
  if (pdo::DecodeMotion(rx.frame, &node, &mf) != DecodeStatus::kOk) {
    ++l.foreign;
    return;
  }
  const int counter = mf.counter();
  // The 4-bit counter only compares within 8 SYNCs of the last accepted TPDO1; after a longer
  // gap (a module silent, or its frames lost, for 8 cycles) it has wrapped and the next frame
  // is taken as it comes.
  const bool comparable = m.last_counter >= 0 && sync_index_ - m.last_sync_index < 8;
  const int d = (counter - m.last_counter) & 15;
  if (comparable) {
    if (d == 0) {
      ++l.duplicates;  // the same TPDO1 again
      return;
    }
    if (d >= 8) {
      ++l.reordered;   // older than one already taken
      return;
    }
  }
  if (in_window && m.answered) {
    ++l.duplicates;  // a second answer to this cycle's request
    return;
  }
  // Which SYNC it answers. Before this cycle's SYNC went out: an earlier one. After it, no
  // answer to this SYNC can arrive before our queued RPDO1s, the SYNC and the TPDO1 itself
  // have crossed the bus (earliest_answer_ns_, from their unstuffed lengths), so anything
  // earlier is late - unless it acknowledges this cycle's command, which proves it fresh.
  // Our reading of the ambiguous rest: a frame after that bound is this SYNC's answer (a late
  // one needs a deadline shorter than the bus, which admission prevents).
  const int64_t rx_ns = rx.timestamp_ns != 0 ? rx.timestamp_ns : time_.NowNs();
  const bool acknowledges_this = m.sent_seq != 0 && mf.ack_sequence == m.sent_seq;
  const bool late = !in_window || (!acknowledges_this && rx_ns < earliest_answer_ns_);
  // In the drain phase seq_ is still the last cycle's.
  const uint8_t answered_seq = late && in_window ? PreviousSequence(seq_) : seq_;
  if (comparable && d > 1) can_[i].tpdo1_lost += static_cast<uint64_t>(d - 1);
  m.last_counter = counter;
  m.last_sync_index = late && in_window ? sync_index_ - 1 : sync_index_;
  JointFeedback& out = feedback[i];
  out.rx_ns = rx_ns;
  out.position_rad = mf.position_rad;
  out.velocity_rad_s = mf.velocity_rad_s;
  out.torque_Nm = mf.torque_Nm;
  out.command_expired = (mf.status & pdo::kStatusCommandExpired) != 0;
  if (!(mf.status & pdo::kStatusFaultLatched)) {
    out.fault_flags = 0;
  } else if (out.fault_flags == 0) {
    out.fault_flags = master_.node(m.node_id).fault_mask;  // which faults: EMCY now, TPDO4 soon
  }
  if (!(mf.status & pdo::kStatusLimiting)) out.limit_flags = 0;
  const int64_t tx_ns = sync_tx_ns_[answered_seq];
  if (tx_ns != 0 && rx_ns >= tx_ns) {
    out.round_trip_ns = rx_ns - tx_ns;
    l.round_trip.Record(out.round_trip_ns);
  }
  if (late) {
    ++l.late;
    return;
  }
  m.answered = true;
  out.fresh = true;
  if (m.sent_seq != 0 && mf.ack_sequence != m.sent_seq) ++can_[i].commands_unacknowledged;
}

void CanGroup::HandleRx(const CanRxFrame& rx, bool in_window, std::span<JointFeedback> feedback, CycleResult* result) {
  (void)result;
  const CanFrame& f = rx.frame;
  if (f.error() || f.extended() || f.remote()) {
    master_.HandleFrame(rx);
    return;
  }
  const canopen::CobIdInfo info = canopen::ClassifyCobId(f.id());
  if (info.service == canopen::Service::kSdoTx && HandleGainAnswer(rx)) return;
  if (info.service != canopen::Service::kTpdo) {
    master_.HandleFrame(rx);  // heartbeats, boot-ups, EMCY, SDO, error frames
    return;
  }
  const int index = index_of_node_[info.node_id];
  if (index < 0) {
    ++stats_.foreign_frames;
    return;
  }
  const auto i = static_cast<size_t>(index);
  ModuleState& m = modules_[i];
  JointFeedback& out = feedback[i];
  uint8_t node = 0;
  const auto phase = [&] {
    if (in_window) m.slow_phase = static_cast<int>(sync_index_ % static_cast<uint64_t>(options_.slow_divider));
  };
  switch (info.pdo_number) {
    case 1:
      HandleMotion(index, rx, in_window, feedback);
      break;
    case 2: {
      pdo::ImuFeedback imu;
      if (pdo::DecodeImu(f, &node, &imu) != DecodeStatus::kOk) {
        ++link_[i].foreign;
        return;
      }
      out.accel_m_s2 = imu.accel_m_s2;
      out.gyro_rad_s = imu.gyro_rad_s;
      ++can_[i].imu;
      if (in_window) m.imu_seen = true;
      break;
    }
    case 3: {
      pdo::PowerFeedback p;
      if (pdo::DecodePower(f, &node, &p) != DecodeStatus::kOk) {
        ++link_[i].foreign;
        return;
      }
      out.motor_current_A = p.motor_current_A;
      out.bus_voltage_V = p.bus_voltage_V;
      out.winding_temperature_C = p.winding_temperature_C;
      out.board_temperature_C = p.board_temperature_C;
      ++can_[i].power;
      if (in_window) m.power_seen = true;
      phase();
      break;
    }
    case 4: {
      pdo::SpringFeedback s;
      if (pdo::DecodeSpring(f, &node, &s) != DecodeStatus::kOk) {
        ++link_[i].foreign;
        return;
      }
      out.deflection_rad = s.deflection_rad;
      out.motor_position_rad = s.motor_position_rad;
      // TPDO4 carries fault codes 1..16 and limit codes 32..47; the rest come by EMCY.
      out.fault_flags = (out.fault_flags & ~0xffffu) | s.fault_mask;
      out.limit_flags = (out.limit_flags & ~0xffffu) | s.limit_mask;
      ++can_[i].spring;
      if (in_window) m.spring_seen = true;
      phase();
      break;
    }
    default:
      ++link_[i].foreign;
      break;
  }
}

CycleResult CanGroup::Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                            std::span<JointFeedback> feedback) {
  const CycleResult r = Begin(commands, feedback);
  if (!open_) return r;
  Collect(deadline_ns, feedback);
  return End(feedback);
}

CycleResult CanGroup::Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) {
  if (open_) End(feedback);  // the previous cycle's accounting, before this one starts
  CycleResult& r = pending_;
  r = CycleResult{};
  last_rx_ns_ = 0;
  const int64_t start = time_.NowNs();
  r.started_ns = start;
  r.finished_ns = start;
  const size_t n = modules_.size();
  if (!started_ || flushed_ || commands.size() != n || feedback.size() != n) {
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  ++stats_.cycles;
  // What came in since the last cycle: late feedback, heartbeats, EMCY, error frames.
  for (;;) {
    const size_t k = bus_.Poll(rx_);
    for (size_t j = 0; j < k; ++j) HandleRx(rx_[j], false, feedback, &r);
    if (k < rx_.size()) break;
  }
  CheckReboots(&r);

  seq_ = NextSequence(seq_);
  ++sync_index_;
  int sent = 0;
  for (size_t i = 0; i < n; ++i) {
    ModuleState& m = modules_[i];
    ModuleLinkStats& l = link_[i];
    m.sent_seq = 0;
    m.answered = m.imu_seen = m.power_seen = m.spring_seen = false;
    feedback[i].fresh = false;
    ++l.requests;  // the SYNC asks every module for feedback
    const JointCommand& c = commands[i];
    pdo::CyclicCommand pc;
    bool send = false;
    bool release = false;
    if (c.expires_ns != 0 && c.expires_ns <= start) {
      // Stale: never sent. The module's own lifetime watchdog takes over if this goes on.
      ++l.commands_expired;
      ++r.expired_commands;
    } else if (c.expires_ns != 0) {
      pc.position_rad = c.position_rad;
      pc.velocity_rad_s = c.velocity_rad_s;
      pc.torque_Nm = std::isnan(c.torque_Nm) ? c.feedforward_torque_Nm
                     : std::isnan(c.feedforward_torque_Nm) ? c.torque_Nm
                                                           : c.torque_Nm + c.feedforward_torque_Nm;
      send = true;
    }
    if (!send && m.release_pending) {
      send = true;  // all fields "not commanded": replaces an RPDO1 buffered before Flush()
      release = true;
    }
    m.release_pending = false;
    if (!send) continue;
    pc.sequence = seq_;
    CanFrame f;
    if (!pdo::EncodeCommand(m.node_id, pc, &f).ok()) ++can_[i].commands_clamped;
    if (!bus_.TrySend(f)) {
      ++l.send_errors;
      continue;
    }
    m.sent_seq = seq_;
    ++sent;
    if (release) {
      ++stats_.releases_sent;
    } else {
      ++l.commands_sent;
    }
  }

  sync_tx_ns_[seq_] = time_.NowNs();
  earliest_answer_ns_ =
      sync_tx_ns_[seq_] +
      static_cast<int64_t>(static_cast<double>(sent * min_rpdo_bits_ + min_sync_bits_ + min_tpdo_bits_) * 1e9 /
                           options_.bitrate_bps);
  if (!bus_.TrySend(canopen::EncodeSync())) {
    ++stats_.sync_refused;
    master_.Service(time_.NowNs());
    for (size_t i = 0; i < n; ++i) {
      ++link_[i].missed;
      ++feedback[i].missed_cycles;
    }
    r.missing = static_cast<int>(n);
    r.status = CycleStatus::kSendFailed;
    r.any_send_failed = true;
    r.finished_ns = time_.NowNs();
    return r;
  }
  ++stats_.syncs_sent;
  SendGainWrites(time_.NowNs());  // after the cycle's own frames: they have the bus first

  r.status = CycleStatus::kOk;  // sent; End() gives the cycle's verdict
  open_ = true;
  return r;
}

bool CanGroup::Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) {
  if (!open_ || feedback.size() != modules_.size()) return false;
  for (;;) {
    const size_t k = bus_.Poll(rx_);
    for (size_t j = 0; j < k; ++j) {
      HandleRx(rx_[j], true, feedback, &pending_);
      last_rx_ns_ = std::max(last_rx_ns_, rx_[j].timestamp_ns);
    }
    if (Complete()) return true;
    const int64_t now = time_.NowNs();
    if (now >= deadline_ns) return false;
    // A real bus waits in ppoll until a frame or the deadline; the in-process bus cannot wait
    // (its time moves when the TimeSource sleeps), so step through simulated time instead.
    if (k < rx_.size() && !bus_.WaitReadable(deadline_ns)) {
      time_.SleepUntilNs(std::min(deadline_ns, now + poll_step_ns_));
    }
  }
}

CycleResult CanGroup::End(std::span<JointFeedback> feedback) {
  if (!open_ || feedback.size() != modules_.size()) {
    CycleResult r;
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  open_ = false;
  CycleResult& r = pending_;
  const size_t n = modules_.size();
  const bool complete = Complete();
  const int64_t end = time_.NowNs();
  master_.Service(end);
  CheckReboots(&r);

  const auto divider = static_cast<uint64_t>(options_.slow_divider);
  for (size_t i = 0; i < n; ++i) {
    ModuleState& m = modules_[i];
    JointFeedback& out = feedback[i];
    if (m.answered) {
      ++r.fresh;
      ++link_[i].fresh;
      out.missed_cycles = 0;
    } else {
      ++r.missing;
      ++link_[i].missed;
      ++out.missed_cycles;
    }
    // Slow PDOs that were due and did not come: the phase is learnt again when they do.
    if (m.slow_phase >= 0 && sync_index_ % divider == static_cast<uint64_t>(m.slow_phase) &&
        !(m.power_seen && m.spring_seen)) {
      m.slow_phase = -1;
    }
  }
  r.status = r.missing == 0 ? CycleStatus::kOk : r.fresh > 0 ? CycleStatus::kPartial : CycleStatus::kNoFeedback;
  r.finished_ns = complete && last_rx_ns_ != 0 ? std::min(end, last_rx_ns_) : end;
  return r;
}

namespace {

// The SDO object of gain k (0 position kp, 1 position kd, 2 velocity kp) and its value.
struct GainObject {
  uint16_t index;
  uint8_t subindex;
};
constexpr std::array<GainObject, 3> kGainObjects{{{protocol::od::kPositionGains, 1},
                                                  {protocol::od::kPositionGains, 3},
                                                  {protocol::od::kVelocityGains, 1}}};

float GainValue(const GainsRequest& g, int k) {
  return k == 0 ? g.position_kp_Nm_rad : k == 1 ? g.position_kd_Nms_rad : g.velocity_kp_Nms_rad;
}

}  // namespace

bool CanGroup::SetGains(const GainsRequest& gains) {
  if (!gains.valid()) return false;
  gains_.Merge(gains);
  // Only what this set gives: the modules hold the others already (a reboot sends them all).
  for (ModuleState& m : modules_) MarkGainsDue(m, gains);
  return true;
}

void CanGroup::MarkGainsDue(ModuleState& m, const GainsRequest& which) noexcept {
  if (which.any()) m.gains_failed = false;  // a new set: judged afresh
  for (int k = 0; k < 3; ++k) {
    if (std::isnan(GainValue(which, k))) continue;
    // Due, also when a write of it is in flight: that answer leaves it due, and the new value
    // goes next (one transfer per module at a time).
    m.gain_write[static_cast<size_t>(k)] = ModuleState::Write::kDue;
    m.gain_tries[static_cast<size_t>(k)] = 0;
  }
}

int CanGroup::GainsPending() const {
  int n = 0;
  for (const ModuleState& m : modules_) {
    bool pending = m.in_flight >= 0;
    for (const auto w : m.gain_write) pending = pending || w != ModuleState::Write::kNone;
    n += pending;
  }
  return n;
}

int CanGroup::GainsFailed() const {
  int n = 0;
  for (const ModuleState& m : modules_) n += m.gains_failed;
  return n;
}

void CanGroup::SendGainWrites(int64_t now_ns) noexcept {
  const auto timeout_ns = static_cast<int64_t>(options_.gain_write_timeout_s * 1e9);
  const size_t n = modules_.size();
  int started = 0;
  for (size_t j = 0; j < n && started < options_.gain_writes_per_cycle; ++j) {
    const size_t i = (gain_cursor_ + j) % n;
    ModuleState& m = modules_[i];
    if (m.in_flight >= 0) {
      if (now_ns - m.sent_ns < timeout_ns) continue;  // one transfer per module at a time
      const auto k = static_cast<size_t>(m.in_flight);
      ++can_[i].gain_writes_timed_out;
      m.in_flight = -1;
      // A quiet period of one more timeout before the module's next write: the download answer
      // names only the object, so a late answer to this one must not be taken for the next.
      m.quiet_until_ns = now_ns + timeout_ns;
      if (m.gain_write[k] == ModuleState::Write::kSent) {
        if (m.gain_tries[k] <= options_.gain_write_retries) {
          m.gain_write[k] = ModuleState::Write::kDue;
        } else {
          m.gain_write[k] = ModuleState::Write::kNone;
          m.gains_failed = true;
          ++can_[i].gain_writes_given_up;
        }
      }
      continue;
    }
    if (now_ns < m.quiet_until_ns) continue;
    int k = -1;
    for (int c = 0; c < 3 && k < 0; ++c) {
      if (m.gain_write[static_cast<size_t>(c)] == ModuleState::Write::kDue) k = c;
    }
    if (k < 0) continue;
    protocol::sdo::Message msg;
    msg.command = protocol::sdo::Command::kDownloadInitiate;
    msg.index = kGainObjects[static_cast<size_t>(k)].index;
    msg.subindex = kGainObjects[static_cast<size_t>(k)].subindex;
    msg.expedited = true;
    msg.size_indicated = true;
    msg.data_len = 4;
    protocol::od::EncodeNumber(protocol::od::Type::kReal32, static_cast<double>(GainValue(gains_, k)), msg.data.data());
    const CanFrame f = protocol::sdo::Encode(protocol::sdo::Direction::kClientToServer, m.node_id, msg);
    if (!bus_.TrySend(f)) break;  // the queue is full: the next cycle tries again
    ++can_[i].gain_writes;
    ++m.gain_tries[static_cast<size_t>(k)];
    m.gain_write[static_cast<size_t>(k)] = ModuleState::Write::kSent;
    m.in_flight = k;
    m.sent_ns = now_ns;
    ++started;
    gain_cursor_ = (i + 1) % n;
  }
}

bool CanGroup::HandleGainAnswer(const CanRxFrame& rx) noexcept {
  uint8_t node = 0;
  protocol::sdo::Message msg;
  if (protocol::sdo::Decode(protocol::sdo::Direction::kServerToClient, rx.frame, &node, &msg) != DecodeStatus::kOk) {
    return false;
  }
  const int index = index_of_node_[node & 0x7f];
  if (index < 0) return false;
  const auto i = static_cast<size_t>(index);
  ModuleState& m = modules_[i];
  if (m.in_flight < 0) {
    // In the quiet period after a timeout: a late answer to that write, dropped.
    const bool late = time_.NowNs() < m.quiet_until_ns &&
                      (msg.index == protocol::od::kPositionGains || msg.index == protocol::od::kVelocityGains);
    if (late) ++can_[i].gain_answers_late;
    return late;
  }
  const auto k = static_cast<size_t>(m.in_flight);
  if (msg.index != kGainObjects[k].index || msg.subindex != kGainObjects[k].subindex) return false;
  if (msg.command == protocol::sdo::Command::kDownloadInitiate) {
    // Taken, unless SetGains made it due again meanwhile (then the new value goes next).
    if (m.gain_write[k] == ModuleState::Write::kSent) m.gain_write[k] = ModuleState::Write::kNone;
  } else if (msg.command == protocol::sdo::Command::kAbort) {
    ++can_[i].gain_writes_refused;
    if (m.gain_write[k] == ModuleState::Write::kSent) {
      m.gain_write[k] = ModuleState::Write::kNone;
      m.gains_failed = true;
    }
  } else {
    return false;
  }
  m.in_flight = -1;
  return true;
}

void CanGroup::Flush() {
  flushed_ = true;
  ++stats_.flushes;
  stats_.frames_flushed += bus_.FlushTx();
}

void CanGroup::Resume() {
  flushed_ = false;
  for (ModuleState& m : modules_) {
    m.release_pending = true;
    m.sent_seq = 0;
  }
}

}  // namespace snake::drivers
