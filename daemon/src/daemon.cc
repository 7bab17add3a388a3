#include "snake/daemon/daemon.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <optional>
#include <future>
#include <mutex>
#include <sstream>
#include <thread>

#include <Eigen/Geometry>

#include "snake/daemon/chain_connection.h"
#include "snake/daemon/cli_protocol.h"
#include "snake/daemon/cli_server.h"
#include "snake/daemon/control_cycle.h"
#include "snake/daemon/control_loop.h"
#include "snake/daemon/log.h"
#include "snake/daemon/loop_health.h"
#include "snake/daemon/mission_host.h"
#include "snake/daemon/mission_schema.h"
#include "snake/daemon/signal_set.h"
#include "snake/daemon/systemd_notify.h"
#include "snake/daemon/telemetry_log.h"
#include "snake/drivers/segmented_group.h"
#include "snake/protocol/fault_codes.h"
#include "snake/scripting/compiler.h"
#include "snake/scripting/diagnostics.h"
#include "snake/scripting/interpreter.h"

namespace snake::daemon {
namespace {

using Clock = std::chrono::steady_clock;
using snaked::v1::ErrorCode;

std::string Fixed(double v, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

// A job for the mission thread.
struct MissionJob {
  enum class Kind : uint8_t { kRun, kCommand } kind = Kind::kRun;
  // kRun
  scripting::SourceFile file;
  std::unique_ptr<scripting::Program> program;
  bool statement = false;
  std::string who;
  // kCommand: a CLI gait or set, as the language would send it.
  scripting::CommandKind command = scripting::CommandKind::kStop;
  std::string name;
  std::vector<std::string> arg_names;
  std::vector<scripting::CommandArg> args;
  double value = 0, over_s = 0;
  scripting::Dim value_dim;
  std::promise<std::string> done;  // "" accepted, else the reason
};

snaked::v1::DaemonState WireState(LifecycleState s, bool gait_running) {
  switch (s) {
    case LifecycleState::kConfiguring:
    case LifecycleState::kDiscovering: return snaked::v1::STATE_STARTING;
    case LifecycleState::kReady: return snaked::v1::STATE_IDLE;
    // Armed without a gait holds its posture: not moving (IDLE); STOPPED is the shutdown.
    case LifecycleState::kArmed: return gait_running ? snaked::v1::STATE_MOVING : snaked::v1::STATE_IDLE;
    case LifecycleState::kEStopped: return snaked::v1::STATE_ESTOP;
    case LifecycleState::kFaulted: return snaked::v1::STATE_FAULT;
    case LifecycleState::kShuttingDown: return snaked::v1::STATE_STOPPED;
  }
  return snaked::v1::STATE_UNSPECIFIED;
}

}  // namespace

struct Daemon::Impl final : CliHandler {
  explicit Impl(DaemonOptions options) : o(std::move(options)) {}

  DaemonOptions o;
  Logger log;
  Notifier notifier;
  LoopHealth health;
  int control_beat = -1, mission_beat = -1;
  const Clock::time_point t0 = Clock::now();
  double Now() const { return std::chrono::duration<double>(Clock::now() - t0).count(); }

  std::string db_path;
  std::unique_ptr<TelemetryLog> tlog;
  // The snake: its chains in configured order (the first holds the head), each a segment of
  // the one body; `group` cycles them all (the one chain's own group, or a SegmentedGroup).
  std::vector<std::unique_ptr<ChainConnection>> chains;
  std::unique_ptr<drivers::SegmentedGroup> segmented;
  drivers::GroupIo* group_io = nullptr;
  int io_divider = 1;       // the slowest chain's: the chains are exchanged together
  int module_total = 0;     // all chains' modules
  std::string joins;        // SegmentJoins of the chains ("" = they join); fixed after start
  std::unique_ptr<ControlCycle> cycle;
  std::unique_ptr<ControlLoop> loop;
  std::unique_ptr<CliServer> cli;
  scripting::Schema schema = MissionSchema();

  // ---- control thread <-> the others ----
  SeqLock<TelemetrySnapshot> telemetry;
  SpscQueue<ControlCommand> commands{256};
  std::atomic<bool> stop_motion{false};
  std::atomic<bool> events_overflowed{false};
  std::atomic<uint64_t> io_cycles{0}, io_missing{0};
  // The e-stop's path, measured: when it was requested (CLOCK_MONOTONIC) and, in the cycle that
  // engaged it, how many modules got their e-stop command and how long after the request.
  std::atomic<int64_t> estop_request_ns{0};
  bool was_estopped = false;
  bool pending_estop_event = false;
  RtEvent estop_event;
  bool pending_reset_event = false;
  RtEvent reset_event;
  long resets_logged = 0;
  // Module gains from a mission: sent, then acknowledged by every module (control thread).
  bool pending_gains_event = false;
  RtEvent gains_event;
  bool gains_outstanding = false;
  void RequestEStop() {
    estop_request_ns.store(drivers::MonotonicClock::Instance().NowNs(), std::memory_order_relaxed);
    cycle->supervisor().RequestEStop();
  }
  // Control thread only.
  std::vector<drivers::JointFeedback> fb;
  std::vector<int64_t> logged_rx_ns;  // per module: the receive time of its last logged feedback
  std::vector<drivers::JointCommand> cmd;
  TelemetrySnapshot snap;
  uint64_t applied = 0;
  int64_t start_ns = 0;
  int gait_divider = 1, stats_divider = 1;
  bool pending_rt_event = false;
  RtEvent rt_event;

  // ---- the mission thread ----
  std::thread mission_thread;
  std::mutex mission_mutex;
  std::condition_variable mission_cv;
  std::deque<std::unique_ptr<MissionJob>> jobs;
  std::string stop_reason;  // a pending global stop of the running mission
  struct Fault {
    std::string kind;
    int module;
  };
  std::deque<Fault> faults;
  // What status shows of the mission (under mission_mutex).
  snaked::v1::StatusReply::MissionState::State mission_state = snaked::v1::StatusReply::MissionState::IDLE;
  std::string mission_name, mission_result;
  double mission_started_s = 0;
  bool mission_given_completed = false;
  bool mission_given_finished = false;
  std::atomic<bool> mission_running{false};
  std::atomic<bool> shutting_down{false};

  // ---- main thread ----
  std::atomic<bool> stop_requested{false};
  std::string stop_cause = "stopped";
  bool startup_failed = false;
  bool ready_sent = false;
  uint64_t events_seen = 0;

  std::mutex manifest_mutex;  // chain->manifest: `chain accept` (CLI) against the arming checks

  // For the CLI thread's reads (the server runs one thread; the mutex guards it anyway).
  std::mutex cli_mutex;
  SpscQueue<ControlCommand> cli_view_queue{1};
  std::unique_ptr<MissionHost> cli_view;

  // The size cap as rows per sample table: about 100 bytes a row with its indexes, the cap
  // shared by the four large tables (0: no cap).
  static uint64_t RetentionRows(uint32_t max_size_mb) {
    return static_cast<uint64_t>(max_size_mb) * 1024 * 1024 / 100 / 4;
  }

  // ---------------------------------------------------------------------------------------
  void LogEvent(EventKind kind, int module, const std::string& text) {
    if (tlog) tlog->LogEvent(Now(), kind, module, text);
  }

  // ---------------------------------------------------------------------------------------
  // The control cycle (real-time: no allocation, lock, throw or blocking beyond the group's
  // deadline).
  CycleStatus ControlStep(int64_t deadline_ns, uint64_t index) noexcept {
    const double t = static_cast<double>(deadline_ns - start_ns) * 1e-9;
    ControlCommand c;
    while (commands.TryPop(&c)) {
      if (!cycle->Apply(c) && !pending_rt_event) {
        rt_event = MakeRtEvent(t, EventKind::kMissionLine, kNoModule, cycle->reason());
        pending_rt_event = true;
      }
      applied = c.sequence;
    }
    if (stop_motion.exchange(false, std::memory_order_acq_rel)) {
      ControlCommand s;
      s.kind = ControlCommand::Kind::kStop;
      cycle->Apply(s);
    }
    CycleInputs in;
    in.deadline_ns = deadline_ns;
    const LoopStatistics stats = loop->statistics();
    in.loop_healthy = true;
    in.telemetry_events_overflowed = events_overflowed.load(std::memory_order_relaxed);
    in.bus = last_io_failed ? BusState::kBusOff : BusState::kOk;
    const ControlCycleStatus st = cycle->Step(t, fb, cmd, in);
    GainsStep(t);
    const int divider = io_divider;
    const int64_t io_start_ns = drivers::MonotonicClock::Instance().NowNs();  // the commands leave now
    const auto account = [&](const drivers::CycleResult& r) {
      io_cycles.fetch_add(1, std::memory_order_relaxed);
      io_missing.fetch_add(static_cast<uint64_t>(r.missing), std::memory_order_relaxed);
      // One chain's bus refusing every send is the bus state, whatever the others did.
      last_io_failed = r.status == drivers::CycleStatus::kSendFailed || r.any_send_failed;
    };
    const uint64_t phase = index % static_cast<uint64_t>(divider);
    const int64_t window_ns = loop->period_ns() * 85 / 100;
    if (divider > 1 && group_io->SupportsSplitPhase()) {
      // A group cycle every divider-th cycle whose replies may take several periods on the bus
      // (16 modules at 1 Mbit/s: 5-7 ms): split phase, so the loop keeps its period. The
      // commands go out at phase 0; each cycle then collects within its own 85 %; the cycle is
      // closed when every module answered or at the last phase before the next send. The cycle
      // that engages an e-stop sends at once, whatever its phase (Begin closes an open cycle).
      const bool estop_now = st.supervisor.estopped && !was_estopped;
      if (phase == 0 || estop_now) {
        const drivers::CycleResult b = group_io->Begin(cmd, fb);
        io_open = b.status == drivers::CycleStatus::kOk;
        if (!io_open) account(b);
      }
      if (io_open && (group_io->Collect(deadline_ns + window_ns, fb) || phase + 1 == static_cast<uint64_t>(divider))) {
        account(group_io->End(fb));
        io_open = false;
      }
    } else if (phase == 0) {
      const int64_t period = loop->period_ns() * divider;
      // The group sends after the controller ran (the SSUKF takes ~0.4 ms of a 2 ms period)
      // and collects until 85 % of the period: the modules get the rest of the period to
      // answer; it returns as soon as every one did.
      account(group_io->Cycle(cmd, deadline_ns + period * 85 / 100, fb));
    }
    // Publish.
    cycle->FillSnapshot(fb, &snap);
    snap.cycle = static_cast<int64_t>(index);
    snap.time_s = t;
    snap.applied_command = applied;
    snap.lifecycle_state = static_cast<int>(st.supervisor.state);
    snap.motion_mode = static_cast<int>(st.mode);
    snap.estopped = st.supervisor.estopped;
    snap.loop_period_s = static_cast<double>(loop->period_ns()) * 1e-9;
    snap.loop_period_error_p99_s = static_cast<double>(stats.period_error_p99_ns) * 1e-9;
    snap.loop_overruns = static_cast<double>(stats.overruns);
    const uint64_t ioc = io_cycles.load(std::memory_order_relaxed);
    snap.bus_loss = ioc > 0 ? static_cast<double>(io_missing.load(std::memory_order_relaxed)) /
                                  (static_cast<double>(ioc) * static_cast<double>(fb.size()))
                            : 0.0;
    snap.bus_state = last_io_failed ? 3 : 0;
    telemetry.Write(snap);
    if (st.supervisor.estopped && !was_estopped) {
      int written = 0;
      for (const auto& k : cmd) written += k.expires_ns != 0;
      const int64_t requested = estop_request_ns.load(std::memory_order_relaxed);
      const int64_t sent_ns = io_start_ns;
      char text[kRtEventTextSize];
      std::snprintf(text, sizeof text, "e-stop written to %d of %zu modules %.0f us after the request", written,
                    cmd.size(), requested > 0 ? static_cast<double>(sent_ns - requested) * 1e-3 : -1.0);
      estop_event = MakeRtEvent(t, EventKind::kFault, kNoModule, text);
      pending_estop_event = true;
    }
    was_estopped = st.supervisor.estopped;
    EstimatorResetStep(t);
    PushTelemetry(t, index);
    health.RtBeat(control_beat, deadline_ns, stats.overruns == last_overruns || index < 2);
    last_overruns = stats.overruns;
    return CycleStatus::kOk;
  }
  bool last_io_failed = false;
  bool io_open = false;  // a split-phase group cycle is open (Begin sent it, End not yet)
  uint64_t last_overruns = 0;
  double next_log_s = 0;
  uint64_t last_estimate_step = 0;

  // A pose filter reset (numerical, or the statistical divergence check's restart) is a fault
  // event: the estimate is unhealthy for control.estimator_stale_s and arming is refused.
  void EstimatorResetStep(double t) noexcept {
    const EstimateView& e = cycle->cycle_estimate();
    if (e.resets == resets_logged || pending_reset_event) return;
    const std::string_view why = estimators::PoseFilterStatusName(e.last_reset);
    char text[kRtEventTextSize];
    std::snprintf(text, sizeof text, "pose filter reset (%ld in all): %.*s", e.resets, static_cast<int>(why.size()),
                  why.data());
    reset_event = MakeRtEvent(t, EventKind::kFault, kNoModule, text);
    pending_reset_event = true;
    resets_logged = e.resets;
  }

  // Hands a mission's module gains to the group I/O, which sends them with the next cycles
  // until every module has taken them; both steps are events in the log.
  void GainsStep(double t) noexcept {
    drivers::GainsRequest g;
    char text[kRtEventTextSize];
    const auto gain = [](float v, char* out, std::size_t n) {
      if (std::isnan(v)) {
        std::snprintf(out, n, "unchanged");
      } else {
        std::snprintf(out, n, "%g", static_cast<double>(v));
      }
    };
    if (cycle->TakeGains(&g)) {
      char kp[16], kd[16];
      gain(g.position_kp_Nm_rad, kp, sizeof kp);
      gain(g.position_kd_Nms_rad, kd, sizeof kd);
      if (group_io->SetGains(g)) {
        gains_outstanding = true;
        std::snprintf(text, sizeof text, "module gains sent to %d modules: kp %s N*m/rad, kd %s N*m*s/rad",
                      group_io->size(), kp, kd);
      } else {
        // A group that cannot send gains (none of snaked's transports), or a set the control
        // cycle passed that the group finds invalid: the modules keep the gains they have.
        std::snprintf(text, sizeof text, "module gains not sent (kp %s, kd %s): the group I/O refused them", kp, kd);
      }
    } else if (gains_outstanding && group_io->GainsPending() == 0) {
      gains_outstanding = false;
      const int failed = group_io->GainsFailed();
      if (failed == 0) {
        std::snprintf(text, sizeof text, "module gains taken by all %d modules", group_io->size());
      } else {
        std::snprintf(text, sizeof text,
                      "module gains taken by %d of %d modules; %d refused them or did not answer",
                      group_io->size() - failed, group_io->size(), failed);
      }
    } else {
      return;
    }
    if (!pending_gains_event) {
      gains_event = MakeRtEvent(t, EventKind::kMissionLine, kNoModule, text);
      pending_gains_event = true;
    }
  }

  void PushTelemetry(double t, uint64_t index) noexcept {
    if (pending_rt_event && tlog->RtPushEvent(rt_event)) pending_rt_event = false;
    if (pending_gains_event && tlog->RtPushEvent(gains_event)) pending_gains_event = false;
    if (pending_estop_event && tlog->RtPushEvent(estop_event)) pending_estop_event = false;
    if (pending_reset_event && tlog->RtPushEvent(reset_event)) pending_reset_event = false;
    // Feedback and commands at 100 Hz of the loop's time (not every N-th cycle: after an
    // overrun the loop skips deadlines, and the log's rate stays what it says).
    if (t >= next_log_s) {
      next_log_s = std::max(next_log_s + 0.01, t - 0.01);
      for (std::size_t i = 0; i < fb.size(); ++i) {
        const auto& f = fb[i];
        const auto v = [](float x) { return static_cast<double>(x); };
        FeedbackSample s;
        s.time_s = t;
        s.module = static_cast<int32_t>(i);
        s.fault_mask = f.fault_flags;
        // Measurements only if the module's feedback is new since its previous row (its receive
        // time): the drivers keep a silent module's last values, which must not be logged again as
        // if measured now; a row without new feedback holds NULL measurements. (Not `fresh`: with
        // a CAN cycle divider feedback arrives every N-th cycle, and a 100 Hz row on an
        // in-between cycle would lose a sample that was received.)
        if (f.rx_ns != 0 && f.rx_ns != logged_rx_ns[i]) {
          logged_rx_ns[i] = f.rx_ns;
          s.position_rad = v(f.position_rad);
          s.velocity_rad_s = v(f.velocity_rad_s);
          s.torque_Nm = v(f.torque_Nm);
          s.current_A = v(f.motor_current_A);
          s.temperature_degC = v(f.winding_temperature_C);
          for (std::size_t k = 0; k < 3; ++k) {
            s.accel_m_s2[k] = v(f.accel_m_s2[k]);
            s.gyro_rad_s[k] = v(f.gyro_rad_s[k]);
          }
        } else {
          s.position_rad = s.velocity_rad_s = s.torque_Nm = s.current_A = s.temperature_degC = kNoValue;
        }
        tlog->Push(s);
        const auto& c = cmd[i];
        if (c.expires_ns == 0) continue;
        CommandSample k;
        k.time_s = t;
        k.module = static_cast<int32_t>(i);
        k.mode = std::isfinite(c.position_rad) ? 1 : std::isfinite(c.torque_Nm) ? 3 : 0;
        k.position_rad = v(c.position_rad);
        k.velocity_rad_s = v(c.velocity_rad_s);
        k.torque_Nm = v(c.torque_Nm);
        tlog->Push(k);
      }
    }
    // Every new estimate (the filter runs at about 50 Hz, on its own thread).
    if (const EstimateView& v = cycle->cycle_estimate(); v.valid && v.steps != last_estimate_step) {
      last_estimate_step = v.steps;
      EstimateSample e;
      e.time_s = v.time_s;
      e.quaternion_wxyz = v.quaternion_wxyz;
      e.roll_rad = v.roll_rad;
      e.pitch_rad = v.pitch_rad;
      e.yaw_rad = v.yaw_rad;
      e.healthy = snap.estimator_healthy;
      e.outliers = static_cast<uint32_t>(v.outliers);
      tlog->Push(e);
    }
    if (snap.gait_running && index % static_cast<uint64_t>(gait_divider) == 0) {
      GaitParameterSample g;
      g.time_s = t;
      const gaits::GaitKind kind = gaits::KindOf(snap.gait);
      SetGaitName(&g, gaits::ToString(kind));
      for (const gaits::ParameterRange& r : gaits::Ranges(kind)) {
        if (g.num_parameters >= kMaxGaitParameters) break;
        g.parameters[g.num_parameters++] = gaits::GetParameter(snap.gait, r.name).value_or(0.0);
      }
      tlog->Push(g);
    }
    if (index % static_cast<uint64_t>(stats_divider) == 0 && index > 0) {
      const LoopStatistics s = loop->statistics();
      LoopStatsSample l;
      l.time_s = t;
      l.period_p50_s = static_cast<double>(s.period_error_p50_ns) * 1e-9;
      l.period_p99_s = static_cast<double>(s.period_error_p99_ns) * 1e-9;
      l.period_max_s = static_cast<double>(s.period_error_max_ns) * 1e-9;
      l.cycles = s.cycles;
      l.overruns = s.overruns;
      tlog->Push(l);
    }
  }

  // ---------------------------------------------------------------------------------------
  // Arming.
  std::string ArmRefusal() {
    if (!cycle) return "not started";
    const TelemetrySnapshot s = telemetry.Read();
    const std::string mismatch = ManifestMismatch();
    ArmConditions a;
    a.discovery_mismatch = mismatch;
    for (int i = 0; i < s.module_count; ++i) {
      if (s.modules[static_cast<std::size_t>(i)].faulted) {
        a.faulted_module = i;
        break;
      }
    }
    a.estimator_healthy = s.estimator_healthy;
    const std::string est(cycle->estimator_reason());
    a.estimator_reason = est;
    std::string why;
    a.loop_may_arm = loop->MayArm(&why);
    a.loop_reason = why;
    return cycle->supervisor().RequestArm(a);
  }

  // Arms when ready (the motion commands' precondition). "" once armed or arming.
  std::string EnsureArmed() {
    const LifecycleState s = static_cast<LifecycleState>(telemetry.Read().lifecycle_state);
    if (s == LifecycleState::kArmed) return "";
    if (s == LifecycleState::kEStopped) return "the e-stop is engaged (snakectl clear releases it)";
    if (s == LifecycleState::kFaulted) {
      return "a fault is latched: " + std::string(cycle->supervisor().published_status().reason_text()) +
             " (snakectl clear)";
    }
    if (s != LifecycleState::kReady) return std::string("the daemon is ") + ToString(s);
    std::string r = ArmRefusal();
    if (!r.empty()) return r;
    // The next cycle performs the arm.
    for (int i = 0; i < 100; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      const auto st = static_cast<LifecycleState>(telemetry.Read().lifecycle_state);
      if (st == LifecycleState::kArmed) {
        log.Notice("armed");
        LogEvent(EventKind::kStateChange, kNoModule, "armed");
        return "";
      }
    }
    return "cannot arm: " + std::string(cycle->supervisor().published_status().reason_text());
  }

  // ---------------------------------------------------------------------------------------
  // The mission thread.
  void MissionLoop() {
    MissionHostOptions ho;
    ho.log = [this](std::string_view kind, std::string_view text) {
      log.Info(std::string(kind) + ": " + std::string(text));
      LogEvent(EventKind::kMissionLine, kNoModule, std::string(kind) + ": " + std::string(text));
    };
    ho.compliance_any_gait = false;
    ho.torque_motions = true;
    ho.module_gains = group_io->SupportsGains();
    if (!ho.module_gains) {
      std::string which;
      for (const auto& c : chains) {
        if (c->group->SupportsGains()) continue;
        which += (which.empty() ? "" : ", ") + ("chain '" + c->name + "' (" + c->transport + ")");
      }
      ho.module_gains_refusal = which + " cannot take module gains from snaked";
    }
    ho.rate_hz = o.config.control().rate_hz();
    ho.module_count = module_total;
    ho.head_joint_lateral = cycle->options().gait.head_joint_lateral;
    ho.motion_refusal = [this] { return EnsureArmed(); };
    MissionHost host(schema, telemetry, commands, ho);
    struct Active {
      std::unique_ptr<MissionJob> job;
      std::unique_ptr<scripting::Interpreter> interp;
      int last_line = -1;
    };
    std::optional<Active> active;
    while (true) {
      std::deque<std::unique_ptr<MissionJob>> todo;
      std::string stop;
      std::deque<Fault> new_faults;
      {
        std::unique_lock<std::mutex> lock(mission_mutex);
        mission_cv.wait_for(lock, std::chrono::milliseconds(10),
                            [&] { return !jobs.empty() || !stop_reason.empty() || shutting_down.load(); });
        todo.swap(jobs);
        stop.swap(stop_reason);
        new_faults.swap(faults);
        if (shutting_down.load() && !active && todo.empty()) break;
      }
      health.RtBeat(mission_beat, static_cast<int64_t>(Now() * 1e9) + 1, true);
      for (auto& job : todo) {
        if (job->kind == MissionJob::Kind::kCommand) {
          host.Refresh();
          scripting::Command c;
          c.kind = job->command;
          c.name = job->name;
          for (std::size_t i = 0; i < job->args.size(); ++i) job->args[i].name = job->arg_names[i];
          c.args = job->args;
          c.value = job->value;
          c.value_dim = job->value_dim;
          c.over_s = job->over_s;
          c.time_s = Now();
          const scripting::SinkResult r = host.Submit(c);
          job->done.set_value(r.accepted ? "" : std::string(r.reason));
          continue;
        }
        if (active) {
          job->done.set_value("mission '" + active->job->file.name + "' is running (snakectl abort ends it)");
          continue;
        }
        Active a;
        a.interp = std::make_unique<scripting::Interpreter>(*job->program, host, host);
        host.Refresh();
        a.interp->Start(Now());
        {
          std::lock_guard<std::mutex> lock(mission_mutex);
          mission_state = snaked::v1::StatusReply::MissionState::RUNNING;
          mission_name = job->file.name;
          mission_started_s = Now();
          mission_result.clear();
        }
        mission_running = true;  // before the reply: a statement's caller waits on it
        job->done.set_value("");
        log.Notice("mission " + job->file.name + " started" + (job->who.empty() ? "" : " by " + job->who));
        LogEvent(EventKind::kMissionLine, kNoModule, "mission " + job->file.name + " started");
        a.job = std::move(job);
        active = std::move(a);
        mission_running = true;
      }
      if (!active) continue;
      if (!stop.empty()) active->interp->Stop(stop);
      for (const Fault& f : new_faults) active->interp->Fault(f.kind, f.module);
      host.Refresh();
      const scripting::TickResult r = active->interp->Tick(Now());
      const int line = active->interp->location().line;
      if (line != active->last_line && line > 0) {
        active->last_line = line;
        LogEvent(EventKind::kMissionLine, kNoModule,
                 active->job->file.name + ":" + std::to_string(line) + ": " +
                     std::string(scripting::LineText(active->job->file.text, line)));
      }
      if (!active->interp->finished()) {
        if (r.phase == scripting::Phase::kAbortHandler) {
          std::lock_guard<std::mutex> lock(mission_mutex);
          mission_state = snaked::v1::StatusReply::MissionState::ABORTING;
        }
        continue;
      }
      std::string result;
      switch (active->interp->state()) {
        case scripting::MissionState::kCompleted: result = "completed"; break;
        case scripting::MissionState::kAborted: result = "aborted: " + active->interp->abort_reason(); break;
        case scripting::MissionState::kFailed:
          result = "failed: " + (active->interp->error()
                                     ? scripting::Format(active->job->file, active->interp->error()->diagnostic)
                                     : std::string("error"));
          break;
        default: result = std::string(scripting::ToString(active->interp->state()));
      }
      for (const std::string& n : active->interp->notes()) log.Warning("mission " + active->job->file.name + ": " + n);
      const bool given = !active->job->statement && active->job->file.name == o.mission_path;
      log.Notice("mission " + active->job->file.name + " " + result);
      LogEvent(EventKind::kMissionLine, kNoModule, "mission " + active->job->file.name + " " + result);
      {
        std::lock_guard<std::mutex> lock(mission_mutex);
        mission_state = snaked::v1::StatusReply::MissionState::IDLE;
        mission_result = result;
        if (given) {
          mission_given_finished = true;
          mission_given_completed = active->interp->state() == scripting::MissionState::kCompleted;
        }
      }
      active.reset();
      mission_running = false;
      if (given && o.exit_after_mission) {
        stop_cause = "the mission ended";
        stop_requested = true;
      }
    }
  }

  void StopMission(const std::string& reason) {
    std::lock_guard<std::mutex> lock(mission_mutex);
    if (mission_running) stop_reason = reason;
    mission_cv.notify_all();
  }

  // Compiles a mission; a reply with the diagnostics when it has errors.
  std::optional<Reply> CompileJob(MissionJob* job, bool interactive) {
    scripting::CompileOptions co;
    co.interactive = interactive;
    scripting::CompileResult r = scripting::Compile(job->file, schema, co);
    if (!r.program) {
      const std::size_t n = r.diagnostics.size();
      return ErrorReply(0, snaked::v1::ERROR_BAD_MISSION,
                        job->file.name + ": " + std::to_string(n) + (n == 1 ? " error" : " errors"),
                        scripting::Format(job->file, r.diagnostics));
    }
    job->program = std::move(r.program);
    return std::nullopt;
  }

  std::string Submit(std::unique_ptr<MissionJob> job) {
    std::future<std::string> f = job->done.get_future();
    {
      std::lock_guard<std::mutex> lock(mission_mutex);
      jobs.push_back(std::move(job));
    }
    mission_cv.notify_all();
    if (f.wait_for(std::chrono::seconds(5)) != std::future_status::ready) return "the mission thread did not answer";
    return f.get();
  }

  // ---------------------------------------------------------------------------------------
  // The CLI.
  static Reply Ok(const std::string& text) {
    Reply r;
    r.set_ok(true);
    r.mutable_text()->set_text(text);
    return r;
  }

  Reply Handle(const Request& request, const ClientInfo& client) override {
    const auto* field = Request::GetDescriptor()->FindFieldByNumber(static_cast<int>(request.command_case()));
    LogEvent(EventKind::kCliCommand, kNoModule, client.name + ": " + (field ? field->name() : std::string("?")));
    switch (request.command_case()) {
      case Request::kStatus: return StatusReplyNow();
      case Request::kModules: return ModulesReply(request.modules().chain());
      case Request::kChain:
        if (request.chain().accept()) return AcceptChain(client);
        return ChainReplyNow();
      case Request::kGait: return GaitCommand(request.gait(), client);
      case Request::kSet: return SetCommand(request.set(), client);
      case Request::kStop:
        stop_motion = true;
        StopMission("stopped by " + client.name);
        log.Notice("stop from " + client.name);
        return Ok("stopped: the gait ends and the chain holds");
      case Request::kEstop: {
        RequestEStop();
        StopMission("e-stop by " + client.name);
        log.Warning("e-stop from " + client.name);
        return Ok("e-stop engaged (snakectl clear releases it)");
      }
      case Request::kClearFaults:
        cycle->supervisor().ReleaseEStop();
        if (request.clear_faults().has_module()) {
          if (request.clear_faults().module() >= static_cast<uint32_t>(module_total)) {
            return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT,
                              "module " + std::to_string(request.clear_faults().module()) + " is not in the " +
                                  (chains.size() > 1 ? "snake" : "chain") + " (0.." + std::to_string(module_total - 1) + ")");
          }
          cycle->supervisor().RequestClear(static_cast<int>(request.clear_faults().module()));
        } else {
          cycle->supervisor().RequestClearAll();
        }
        log.Notice("clear from " + client.name);
        return Ok("cleared: the chain is ready, not armed; the next motion command arms it");
      case Request::kRun: return RunCommand(request.run(), client);
      case Request::kAbort:
        if (!mission_running) return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, "no mission is running");
        StopMission("aborted by " + client.name);
        return Ok("abort requested: the mission's abort handler runs");
      case Request::kStatement: return StatementCommand(request.statement(), client);
      case Request::kLogExport: return LogExport(request.log_export());
      default: return ErrorReply(0, snaked::v1::ERROR_BAD_REQUEST, "no command");
    }
  }

  Reply StatusReplyNow() {
    const TelemetrySnapshot s = telemetry.Read();
    Reply r;
    r.set_ok(true);
    auto* st = r.mutable_status();
    st->set_state(WireState(static_cast<LifecycleState>(s.lifecycle_state), s.gait_running || s.torque_motion[0] != '\0'));
    for (const auto& ch : chains) {
      auto* c = st->add_chains();
      c->set_name(ch->name);
      c->set_transport(ch->transport);
      int present = 0;
      for (int i = ch->first_module; i < ch->first_module + ch->expected_modules && i < s.module_count; ++i) {
        present += s.modules[static_cast<std::size_t>(i)].present;
      }
      c->set_modules(static_cast<uint32_t>(present));
      c->set_expected_modules(static_cast<uint32_t>(ch->expected_modules));
      // One snake: the gait runs on every chain of it.
      if (s.gait_running) c->set_gait(std::string(gaits::ToString(gaits::KindOf(s.gait))));
      if (s.torque_motion[0] != '\0') c->set_gait(s.torque_motion);
    }
    const LoopStatistics ls = loop->statistics();
    auto* l = st->mutable_loop();
    l->set_rate_hz(o.config.control().rate_hz());
    l->set_cycles(ls.cycles);
    l->set_overruns(ls.overruns);
    l->set_max_cycle_us(static_cast<double>(ls.cycle_time_max_ns) * 1e-3);
    l->set_period_error_p99_us(static_cast<double>(ls.period_error_p99_ns) * 1e-3);
    l->set_realtime(loop->realtime().fifo);
    auto* e = st->mutable_estimator();
    e->set_healthy(s.estimator_healthy);
    e->set_filter(std::string(estimators::PoseFilterKindName(cycle->options().pose.kind)));
    e->set_detail(std::string(cycle->estimator_reason()));
    {
      const EstimateView v = cycle->estimate();
      e->set_resets(v.resets);
      if (v.resets > 0) e->set_last_reset(std::string(estimators::PoseFilterStatusName(v.last_reset)));
      e->set_nis_per_row(v.nis_per_row);
    }
    {
      std::lock_guard<std::mutex> lock(mission_mutex);
      auto* m = st->mutable_mission();
      m->set_state(mission_state);
      m->set_name(mission_name);
      if (mission_state != snaked::v1::StatusReply::MissionState::IDLE) m->set_elapsed_s(Now() - mission_started_s);
      m->set_last_result(mission_result);
    }
    st->set_log_path(db_path);
    return r;
  }

  Reply ModulesReply(const std::string& which) {
    std::string names;
    bool known = which.empty();
    for (const auto& c : chains) {
      names += (names.empty() ? "" : ", ") + c->name;
      known = known || c->name == which;
    }
    if (!known) return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "no chain '" + which + "' (chains: " + names + ")");
    const TelemetrySnapshot s = telemetry.Read();
    const SupervisorStatus sup = cycle->supervisor().published_status();
    Reply r;
    r.set_ok(true);
    for (const auto& chain : chains) {
      if (!which.empty() && which != chain->name) continue;
      for (const drivers::ModuleRecord* m : chain->registry.Ordered()) {
        const int index = chain->first_module + m->chain_index;  // on the snake
        auto* x = r.mutable_modules()->add_modules();
        x->set_chain(chain->name);
        x->set_index(static_cast<uint32_t>(index));
        x->set_chain_index(static_cast<uint32_t>(m->chain_index));
        char serial[16];
        std::snprintf(serial, sizeof serial, "%08x", m->identity.serial);
        x->set_serial(serial);
        x->set_type(m->identity.type == 1 ? "head" : m->identity.type == 3 ? "tail" : "body");
        x->set_address(m->address_text);
        const auto& t = s.modules[static_cast<std::size_t>(index)];
        x->set_position_rad(t.position_rad);
        x->set_velocity_rad_s(t.velocity_rad_s);
        x->set_torque_nm(t.torque_Nm);
        x->set_temperature_c(t.winding_temperature_degC);
        if ((sup.lost_mask >> index) & 1U) x->add_faults("module_lost");
        if (t.faulted) x->add_faults("fault");
      }
    }
    return r;
  }

  // `snakectl chain accept`: the chain as discovered becomes its manifest.
  Reply AcceptChain(const ClientInfo& client) {
    if (static_cast<LifecycleState>(telemetry.Read().lifecycle_state) == LifecycleState::kArmed) {
      return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, "the chain is armed; a manifest is accepted only disarmed");
    }
    std::string text;
    try {
      std::lock_guard<std::mutex> lock(manifest_mutex);
      for (const auto& chain : chains) {
        drivers::AcceptManifest(chain->registry, chain->manifest_path, chain->name, chain->transport);
        chain->manifest = drivers::CheckManifest(chain->registry, chain->manifest_path, chain->name, chain->transport);
        const std::string line = "chain '" + chain->name + "': the current numbering is the manifest now (" +
                                 chain->manifest_path + "), accepted by " + client.name;
        log.Notice(line);
        LogEvent(EventKind::kStateChange, kNoModule, line);
        text += (text.empty() ? "" : "\n") + line;
      }
    } catch (const std::exception& e) {
      return ErrorReply(0, snaked::v1::ERROR_INTERNAL, e.what());
    }
    tlog->WriteManifest(Now(), ManifestEntries());
    return Ok(text);
  }

  // Why the discovered snake may not be armed: a chain that differs from its manifest, or
  // chains that do not join in the configured order. "" when neither.
  std::string ManifestMismatch() {
    std::lock_guard<std::mutex> lock(manifest_mutex);
    std::string out = joins;
    for (const auto& chain : chains) {
      const std::string m = chain->ManifestMismatch();
      if (!m.empty()) out += (out.empty() ? "" : "; ") + m;
    }
    return out;
  }
  bool ManifestOk() {
    std::lock_guard<std::mutex> lock(manifest_mutex);
    for (const auto& chain : chains) {
      if (!chain->manifest.may_arm()) return false;
    }
    return true;
  }
  // Every chain's manifest entries, numbered on the snake, the chain named with the address.
  std::vector<ManifestEntry> ManifestEntries() const {
    std::vector<ManifestEntry> out;
    for (const auto& chain : chains) {
      for (ManifestEntry e : chain->ManifestEntries()) {
        e.module += chain->first_module;
        if (chains.size() > 1) e.address = chain->name + "/" + e.address;
        out.push_back(std::move(e));
      }
    }
    return out;
  }

  Reply ChainReplyNow() {
    const TelemetrySnapshot s = telemetry.Read();
    Reply r;
    r.set_ok(true);
    for (const auto& chain : chains) {
      auto* c = r.mutable_chain()->add_chains();
      c->set_name(chain->name);
      c->set_transport(chain->transport);
      c->set_first_module(static_cast<uint32_t>(chain->first_module));
      for (const ManifestEntry& e : chain->ManifestEntries()) c->add_serials(e.serial);
      if (s.gait_running) {
        const gaits::GaitKind kind = gaits::KindOf(s.gait);
        c->set_gait(std::string(gaits::ToString(kind)));
        for (const gaits::ParameterRange& p : gaits::Ranges(kind)) {
          (*c->mutable_gait_parameters())[std::string(p.name)] = gaits::GetParameter(s.gait, p.name).value_or(0.0);
        }
      }
      {
        std::lock_guard<std::mutex> lock(manifest_mutex);
        c->set_manifest_ok(chain->manifest.may_arm());
      }
    }
    r.mutable_chain()->set_joins(joins);
    return r;
  }

  const scripting::ParameterSpec* SpecOf(std::string_view gait, std::string_view parameter) const {
    for (const auto& g : schema.gaits) {
      if (g.name != gait) continue;
      for (const auto& p : g.parameters)
        if (p.name == parameter) return &p;
    }
    return nullptr;
  }

  Reply GaitCommand(const snaked::v1::Gait& g, const ClientInfo& client) {
    const scripting::GaitSpec* spec = nullptr;
    for (const auto& s : schema.gaits)
      if (s.name == g.name()) spec = &s;
    if (spec == nullptr) {
      std::string names;
      for (const auto& s : schema.gaits) names += (names.empty() ? "" : ", ") + s.name;
      return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "unknown gait '" + g.name() + "' (gaits: " + names + ")");
    }
    auto job = std::make_unique<MissionJob>();
    job->kind = MissionJob::Kind::kCommand;
    job->command = scripting::CommandKind::kGait;
    job->name = g.name();
    for (const auto& [k, v] : g.parameters()) {
      const scripting::ParameterSpec* p = SpecOf(g.name(), k);
      if (p == nullptr) {
        return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "gait " + g.name() + " has no parameter '" + k + "'");
      }
      if (!(v >= p->min && v <= p->max)) {
        return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT,
                          k + " = " + scripting::FormatQuantity(v, p->dim) + " is outside [" +
                              scripting::FormatQuantity(p->min, p->dim) + ", " + scripting::FormatQuantity(p->max, p->dim) +
                              "]");
      }
      job->arg_names.push_back(k);
      scripting::CommandArg a;
      a.value = v;
      a.dim = p->dim;
      job->args.push_back(a);
    }
    job->who = client.name;
    const std::string why = Submit(std::move(job));
    if (!why.empty()) return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, "gait " + g.name() + " refused: " + why);
    log.Notice("gait " + g.name() + " from " + client.name);
    return Ok("gait " + g.name() + " started");
  }

  Reply SetCommand(const snaked::v1::Set& s, const ClientInfo& client) {
    const TelemetrySnapshot t = telemetry.Read();
    if (!t.gait_running) return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, "no gait is running");
    const std::string gait(gaits::ToString(gaits::KindOf(t.gait)));
    const scripting::ParameterSpec* p = SpecOf(gait, s.parameter());
    if (p == nullptr) {
      return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT,
                        "the running gait " + gait + " has no parameter '" + s.parameter() + "'");
    }
    if (!(s.over_s() >= 0 && s.over_s() <= 600)) {
      return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "over_s = " + Fixed(s.over_s(), 3) + " is outside [0, 600]");
    }
    auto job = std::make_unique<MissionJob>();
    job->kind = MissionJob::Kind::kCommand;
    job->command = scripting::CommandKind::kSet;
    job->name = s.parameter();
    job->value = s.value();
    job->value_dim = p->dim;
    job->over_s = s.over_s();
    job->who = client.name;
    const std::string why = Submit(std::move(job));
    if (!why.empty()) return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, "set " + s.parameter() + " refused: " + why);
    return Ok("set " + s.parameter() + " = " + scripting::FormatQuantity(s.value(), p->dim));
  }

  Reply RunCommand(const snaked::v1::Run& run, const ClientInfo& client) {
    auto job = std::make_unique<MissionJob>();
    if (run.source_case() == snaked::v1::Run::kPath) {
      std::ifstream in(run.path());
      if (!in) return ErrorReply(0, snaked::v1::ERROR_NOT_FOUND, run.path() + ": cannot be read");
      std::ostringstream ss;
      ss << in.rdbuf();
      job->file = {run.name().empty() ? run.path() : run.name(), ss.str()};
    } else {
      job->file = {run.name().empty() ? "<mission>" : run.name(), run.text()};
    }
    if (auto bad = CompileJob(job.get(), false)) return *bad;
    job->who = client.name;
    const std::string name = job->file.name;
    const std::string why = Submit(std::move(job));
    if (!why.empty()) return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, why);
    return Ok("mission " + name + " checked and started");
  }

  Reply StatementCommand(const snaked::v1::Statement& s, const ClientInfo& client) {
    auto job = std::make_unique<MissionJob>();
    job->file = {"<prompt>", s.text()};
    job->statement = true;
    if (auto bad = CompileJob(job.get(), true)) return *bad;
    job->who = client.name;
    const std::string why = Submit(std::move(job));
    if (!why.empty()) return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, why);
    // A statement is a mission of its own: wait (briefly) for its result.
    for (int i = 0; i < 200 && mission_running; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::lock_guard<std::mutex> lock(mission_mutex);
    if (mission_running) return Ok("running (snakectl status shows it)");
    if (mission_result != "completed") return ErrorReply(0, snaked::v1::ERROR_UNAVAILABLE, mission_result);
    return Ok("ok");
  }

  Reply LogExport(const snaked::v1::LogExport& e) {
    tlog->Flush();
    std::optional<TimeRange> range;
    if (e.has_since_s() || e.has_until_s()) {
      range = TimeRange{e.has_since_s() ? e.since_s() : -1e300, e.has_until_s() ? e.until_s() : 1e300};
    }
    std::ostringstream out;
    try {
      ExportCsv(db_path, e.table(), range, out);
    } catch (const std::invalid_argument& x) {
      return ErrorReply(0, snaked::v1::ERROR_INVALID_ARGUMENT, x.what());
    }
    return Ok(out.str());
  }

  bool WatchSample(const snaked::v1::Watch& watch, const ClientInfo&, snaked::v1::WatchSample* sample,
                   snaked::v1::Error* error) override {
    std::lock_guard<std::mutex> lock(cli_mutex);
    cli_view->Refresh();
    const TelemetrySnapshot& s = cli_view->snapshot();
    sample->set_time_s(s.time_s);
    std::vector<std::string> fields(watch.fields().begin(), watch.fields().end());
    if (fields.empty()) fields = {"chain.count", "estimate.healthy", "estimate.roll", "loop.overruns", "gait.name"};
    for (const std::string& f : fields) {
      double v = 0;
      std::string why;
      bool known = true;
      if (!ReadPath(f, &v, &why, &known)) {
        // A field that exists but has no value now (a module not answering) is left out of
        // this sample; a path that names nothing ends the watch.
        if (known) continue;
        error->set_code(snaked::v1::ERROR_INVALID_ARGUMENT);
        error->set_message(f + ": " + why);
        return false;
      }
      (*sample->mutable_values())[f] = v;
    }
    return true;
  }

  // "group.field" or "group[N].field" through the mission language's telemetry view.
  // *known: false when the path names no telemetry (as opposed to a value unavailable now).
  bool ReadPath(const std::string& path, double* out, std::string* why, bool* known) {
    *known = false;
    const std::size_t dot = path.rfind('.');
    if (dot == std::string::npos) {
      *why = "not a telemetry path (group.field or module[N].field)";
      return false;
    }
    std::string group = path.substr(0, dot);
    const std::string field = path.substr(dot + 1);
    int index = 0;
    if (const std::size_t b = group.find('['); b != std::string::npos) {
      if (group.back() != ']') {
        *why = "bad index";
        return false;
      }
      try {
        index = std::stoi(group.substr(b + 1, group.size() - b - 2));
      } catch (const std::exception&) {
        *why = "bad index";
        return false;
      }
      group = group.substr(0, b);
    }
    if (group == "gait") {
      const TelemetrySnapshot& s = cli_view->snapshot();
      if (field == "name") {
        *known = true;
        *out = s.gait_running ? static_cast<double>(static_cast<int>(gaits::KindOf(s.gait))) : -1;
        return true;
      }
      const scripting::Reading r = cli_view->ReadGaitParameter(field);
      *known = true;
      if (!r.ok) {
        *why = std::string(r.reason);
        return false;
      }
      *out = r.number;
      return true;
    }
    for (std::size_t g = 0; g < schema.telemetry.size(); ++g) {
      if (schema.telemetry[g].name != group) continue;
      for (std::size_t k = 0; k < schema.telemetry[g].fields.size(); ++k) {
        if (schema.telemetry[g].fields[k].name != field) continue;
        const scripting::Reading r = cli_view->Read(static_cast<int>(g), static_cast<int>(k), index);
        *known = !(g < schema.telemetry.size() && schema.telemetry[g].name == "module" &&
                   (index < 1 || index > module_total));
        if (!r.ok) {
          *why = std::string(r.reason);
          return false;
        }
        *out = r.enum_index >= 0 ? r.enum_index : r.number != 0 ? r.number : r.boolean ? 1.0 : 0.0;
        return true;
      }
      *why = "group " + group + " has no field '" + field + "'";
      return false;
    }
    *why = "unknown telemetry group '" + group + "'";
    return false;
  }

  // ---------------------------------------------------------------------------------------
  // Supervision.
  void DrainSupervisorEvents() {
    SupervisorEvent e;
    while (cycle->supervisor().PopEvent(&e)) {
      ++events_seen;
      std::string text = std::string(ToString(e.kind));
      const int module = e.module;
      switch (e.kind) {
        case SupervisorEventKind::kStateChange:
          text = std::string("state ") + ToString(static_cast<LifecycleState>(e.value)) + " -> " +
                 ToString(static_cast<LifecycleState>(e.code));
          LogEvent(EventKind::kStateChange, kNoModule, text);
          log.Notice(text);
          continue;
        case SupervisorEventKind::kModuleFault: {
          const std::string kind(protocol::FaultName(static_cast<protocol::FaultCode>(e.code)));
          text = "module " + std::to_string(module) + ": fault " + kind;
          Forward(kind, module);
          break;
        }
        case SupervisorEventKind::kModuleLost:
          text = "module " + std::to_string(module) + " lost after " + std::to_string(static_cast<int>(e.value)) +
                 " missed cycles";
          Forward("module_lost", module);
          break;
        case SupervisorEventKind::kLimitTripped:
          text = "module " + std::to_string(module) + ": " + ToString(static_cast<SafetyLimit>(e.code)) +
                 " limit tripped at " + Fixed(e.value, 3);
          if (static_cast<SafetyLimit>(e.code) == SafetyLimit::kTemperature) Forward("over_temperature", module);
          break;
        case SupervisorEventKind::kEStop:
          text = "e-stop engaged";
          StopMission("e-stop");
          break;
        default:
          if (module >= 0) text = "module " + std::to_string(module) + ": " + text;
          if (e.value != 0) text += " (" + Fixed(e.value, 3) + ")";
      }
      LogEvent(EventKind::kFault, module, text);
      log.Warning(text);
    }
  }

  // A module's fault to the running mission's handlers (the language numbers modules from 1).
  void Forward(const std::string& kind, int module) {
    std::lock_guard<std::mutex> lock(mission_mutex);
    if (!mission_running) return;
    faults.push_back({kind, module + 1});
    mission_cv.notify_all();
  }

  void Reload(const std::string& why) {
    if (o.config_path.empty()) {
      log.Notice("SIGHUP: no configuration file to reload (started without --config)");
      return;
    }
    notifier.Reloading();
    try {
      DaemonConfig next = LoadConfig(o.config_path, o.env);
      if (o.sim) next = WithEmulatedChain(next, o.env);
      const ReloadPlan plan = PlanReload(o.config, next);
      log.Notice(why + ": " + plan.Describe());
      LogEvent(EventKind::kStateChange, kNoModule, "reload: " + plan.Describe());
      // Every live change is applied here: the control loop's (the safety limits that tighten,
      // the estimator's divider) through the control cycle, which confirms them; the log's
      // retention; the CLI socket's permissions.
      DaemonConfig result = plan.result;
      std::string to_loop;
      for (const ConfigChange& c : plan.applied) {
        if (c.field.rfind("safety.", 0) == 0 || c.field == "estimator.rate_divider" ||
            c.field == "gaits.max_joint_velocity_rad_s") {
          to_loop += (to_loop.empty() ? "" : ", ") + c.field;
        }
      }
      if (!to_loop.empty()) {
        const uint64_t refused = cycle->live_settings_refused();
        const uint64_t g = cycle->RequestLiveSettings(LiveSettingsFromConfig(result));
        const auto until = Clock::now() + std::chrono::seconds(1);  // the loop runs at >= 100 Hz
        while (cycle->live_settings_applied() < g && cycle->live_settings_refused() == refused && Clock::now() < until) {
          std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        if (cycle->live_settings_applied() >= g) {
          log.Notice(why + ": in effect in the running loop: " + to_loop);
          LogEvent(EventKind::kStateChange, kNoModule, "reload: in effect in the running loop: " + to_loop);
        } else if (cycle->live_settings_refused() != refused) {
          // Refused as a whole (final: the loop has consumed the request). The running
          // configuration keeps what the loop runs with.
          *result.mutable_safety() = o.config.safety();
          result.mutable_estimator()->set_rate_divider(o.config.estimator().rate_divider());
          result.mutable_gaits()->set_max_joint_velocity_rad_s(o.config.gaits().max_joint_velocity_rad_s());
          log.Error(why + ": the control loop refused " + to_loop + " (out of range); they stay as they were");
        } else {
          // Still queued: the loop takes the request at its next cycle, so it is the running
          // configuration; the watchdog covers a loop that has stopped.
          log.Warning(why + ": the control loop has not confirmed " + to_loop +
                      " within 1 s; it takes them at its next cycle");
        }
      }
      if (result.cli().mode() != o.config.cli().mode() || result.cli().group() != o.config.cli().group()) {
        cli->SetPermissions(ParseSocketMode(result.cli().mode()), result.cli().group());
      }
      tlog->SetRetention(result.log().max_age_days() * 86400.0, RetentionRows(result.log().max_size_mb()));
      o.config = result;
    } catch (const std::exception& e) {
      log.Error(why + ": the new configuration is refused, the running one stays: " + std::string(e.what()));
    }
    notifier.Ready();
  }

  std::string StatusLine() {
    const TelemetrySnapshot s = telemetry.Read();
    const LoopStatistics l = loop->statistics();
    std::ostringstream out;
    out << ToString(static_cast<LifecycleState>(s.lifecycle_state)) << ", "
        << (s.gait_running ? std::string(gaits::ToString(gaits::KindOf(s.gait))) : std::string("no gait")) << ", "
        << l.cycles << " cycles, " << l.overruns << " overruns, p99 period error "
        << Fixed(static_cast<double>(l.period_error_p99_ns) * 1e-3, 0) << " us, estimator "
        << (s.estimator_healthy ? "healthy" : "unhealthy");
    return out.str();
  }

  // ---------------------------------------------------------------------------------------
  int Run() {
    SignalSet signals;  // before any thread: they all inherit the blocked mask
    const auto& cfg = o.config;
    std::string names;
    for (const auto& c : cfg.chains()) names += (names.empty() ? "'" : ", '") + c.name() + "'";
    log.Notice("starting: " + std::to_string(cfg.control().rate_hz()) + " Hz, " +
               (cfg.chains_size() == 1 ? "chain " : "one snake on chains ") + names);
    notifier.Status("starting: opening the telemetry log");
    try {
      std::filesystem::create_directories(cfg.log().directory());
      db_path = (std::filesystem::path(cfg.log().directory()) / "telemetry.sqlite").string();
      TelemetryLogOptions to;
      to.path = db_path;
      to.retention.max_age_s = cfg.log().max_age_days() * 86400.0;
      // Size cap as rows per table (about 100 bytes a row with its indexes).
      to.retention.max_rows = RetentionRows(cfg.log().max_size_mb());
      if (cfg.log().raw_can()) {
        to.candump_path = (std::filesystem::path(cfg.log().directory()) / "can.log").string();
        // One file for every CAN chain; each line names its own bus's interface.
        to.can_interfaces = CandumpInterfaces(cfg);
        if (to.can_interfaces.empty()) to.can_interfaces = {"vcan_sim"};  // no CAN chain: the file stays empty
      }
      tlog = std::make_unique<TelemetryLog>(to);
      if (tlog->migrated_from_version() != 0) {
        log.Notice("telemetry log " + to.path + ": schema version " + std::to_string(tlog->migrated_from_version()) +
                   " migrated to " + std::to_string(kTelemetrySchemaVersion) + " (feedback gained the IMU columns)");
      }
      LogEvent(EventKind::kStateChange, kNoModule, "configuring");
      int can_bus_index = 0;  // the candump log's bus of the next CAN chain
      for (int k = 0; k < cfg.chains_size(); ++k) {
        notifier.Status("discovering chain '" + cfg.chains(k).name() + "'");
        chains.push_back(OpenChain(cfg, k, [this](std::string_view line) { log.Notice(std::string(line)); },
                                   cfg.log().raw_can() ? tlog.get() : nullptr, can_bus_index));
        can_bus_index += OnCan(cfg.chains(k)) ? 1 : 0;
        ChainConnection& chain = *chains.back();
        chain.first_module = module_total;  // the chains before it hold the snake's first modules
        if (cfg.log().raw_can() && !chain.can_bus) {
          log.Warning("log.raw_can: chain '" + chain.name + "' is not on CAN; its frames are not in the raw CAN log");
        }
        module_total += chain.expected_modules;
        io_divider = std::max(io_divider, chain.io_divider);
        if (!chain.manifest.may_arm()) log.Warning(chain.ManifestMismatch());  // before any other thread
      }
      if (chains.size() == 1) {
        group_io = chains[0]->group.get();
      } else {
        std::vector<drivers::GroupIo*> parts;
        std::vector<drivers::SegmentEnds> ends;
        for (const auto& c : chains) {
          parts.push_back(c->group.get());
          ends.push_back(c->ends);
        }
        drivers::SegmentedGroup::Options so;
        so.name = "snake";
        segmented = std::make_unique<drivers::SegmentedGroup>(parts, so);
        group_io = segmented.get();
        joins = drivers::SegmentJoins(ends);
        if (joins.empty()) {
          log.Notice("the " + std::to_string(chains.size()) + " chains join into one snake of " +
                     std::to_string(module_total) + " modules in the configured order");
        } else {
          log.Warning("the chains do not join as configured, so the snake is not armed: " + joins);
        }
        if (io_divider > 1) {
          log.Notice("the chains are exchanged together every " + std::to_string(io_divider) +
                     " control cycles (the slowest chain's cycle_divider): one sample of the whole body");
        }
      }
      tlog->WriteManifest(Now(), ManifestEntries());
      ControlCycleOptions cco = ControlCycleOptionsFromConfig(cfg);
      cco.estimator_thread = true;
      cycle = std::make_unique<ControlCycle>(cco);
      fb.assign(static_cast<std::size_t>(module_total), drivers::JointFeedback{});
      logged_rx_ns.assign(fb.size(), 0);
      cmd.assign(static_cast<std::size_t>(module_total), drivers::JointCommand{});
      ControlLoopOptions lo;
      lo.rate_hz = cfg.control().rate_hz();
      lo.realtime_priority = static_cast<int>(cfg.control().realtime_priority());
      lo.require_realtime_above_hz =
          cfg.control().require_realtime_above_hz() == 0 ? 1e9 : cfg.control().require_realtime_above_hz();
      lo.require_realtime_above_hz = std::max(lo.require_realtime_above_hz, 0.0);
      loop = std::make_unique<ControlLoop>(lo, drivers::MonotonicClock::Instance());
      const double rate = cfg.control().rate_hz();
      gait_divider = std::max(1, static_cast<int>(std::lround(rate / 10)));
      stats_divider = std::max(1, static_cast<int>(std::lround(rate)));
      control_beat = health.Register("control", std::max<int64_t>(100'000'000, 20 * loop->period_ns()));
      mission_beat = health.Register("mission", 1'000'000'000);
      cli_view = std::make_unique<MissionHost>(schema, telemetry, cli_view_queue);
      CliServerOptions co = CliServerOptions::FromConfig(cfg.cli());
      co.log = [this](std::string_view line) { log.Info("cli: " + std::string(line)); };
      std::filesystem::create_directories(std::filesystem::path(co.socket_path).parent_path().empty()
                                              ? std::filesystem::path(".")
                                              : std::filesystem::path(co.socket_path).parent_path());
      cli = std::make_unique<CliServer>(co, *this);
    } catch (const std::exception& e) {
      log.Error(std::string("start-up failed: ") + e.what());
      notifier.Status(std::string("start-up failed: ") + e.what());
      if (tlog) tlog->Close();
      return 1;
    }
    cycle->supervisor().ConfigureDone();
    cycle->supervisor().DiscoveryDone();
    start_ns = drivers::MonotonicClock::Instance().NowNs();
    cycle->StartEstimatorThread();
    const RealtimeStatus rt = loop->Start([this](int64_t d, uint64_t i) { return ControlStep(d, i); });
    log.Notice("control loop: " + rt.scheduler + "; " + rt.memory);
    mission_thread = std::thread([this] { MissionLoop(); });
    try {
      cli->Start();
      log.Notice("CLI socket " + cli->socket_path());
    } catch (const std::exception& e) {
      log.Error(std::string("the CLI socket cannot be opened: ") + e.what());
      stop_requested = true;
      stop_cause = "start-up failed";
      startup_failed = true;
    }

    // Arm once the estimator is healthy, then run the mission given.
    const double arm_deadline = Now() + o.arm_timeout_s;
    bool arm_tried = false;
    WatchdogGate gate(&notifier, &health);
    const auto wd = Notifier::WatchdogInterval();
    const double wd_period_s = wd ? std::chrono::duration<double>(*wd).count() / 2 : 1.0;
    double next_wd = 0, next_status = 0;
    const double run_until = o.run_for_s > 0 ? Now() + o.run_for_s : 1e300;
    while (!stop_requested) {
      if (auto sig = signals.Wait(std::chrono::milliseconds(20))) {
        switch (sig->action) {
          case SignalAction::kStop:
            stop_cause = std::string("signal ") + (sig->signal == SIGTERM ? "SIGTERM" : "SIGINT");
            stop_requested = true;
            break;
          case SignalAction::kEStop:
            RequestEStop();
            log.Warning("e-stop from SIGUSR1 (pid " + std::to_string(sig->sender_pid) + ")");
            break;
          case SignalAction::kReload: Reload("SIGHUP"); break;
          case SignalAction::kReport: log.Notice("status: " + StatusLine()); break;
        }
      }
      DrainSupervisorEvents();
      const double now = Now();
      if (!arm_tried) {
        const TelemetrySnapshot s = telemetry.Read();
        if ((s.estimator_healthy && s.cycle > 10) || now > arm_deadline) {
          arm_tried = true;
          const std::string why = EnsureArmed();
          if (why.empty()) {
            notifier.Ready();
            ready_sent = true;
          } else {
            log.Warning("not armed: " + why);
            // Ready all the same: the daemon runs and answers; motion waits for the reason to go.
            notifier.Ready();
            ready_sent = true;
          }
          if (!o.mission_path.empty()) StartGivenMission();
        }
      }
      if (now >= next_wd) {
        next_wd = now + wd_period_s;
        if (wd) gate.Tick(drivers::MonotonicClock::Instance().NowNs());
      }
      if (now >= next_status) {
        next_status = now + 5;
        notifier.Status(StatusLine());
        const TelemetryStats ts = tlog->stats();
        events_overflowed = ts.events_overflowed;
      }
      if (now >= run_until) {
        stop_cause = "--run-for elapsed";
        stop_requested = true;
      }
    }
    return Shutdown();
  }

  void StartGivenMission() {
    auto job = std::make_unique<MissionJob>();
    std::ifstream in(o.mission_path);
    if (!in) {
      log.Error(o.mission_path + ": cannot be read");
      std::lock_guard<std::mutex> lock(mission_mutex);
      mission_given_finished = true;
      if (o.exit_after_mission) stop_requested = true;
      return;
    }
    std::ostringstream ss;
    ss << in.rdbuf();
    job->file = {o.mission_path, ss.str()};
    if (auto bad = CompileJob(job.get(), false)) {
      log.Error(bad->error().message() + "\n" + bad->error().diagnostics());
      std::fputs(bad->error().diagnostics().c_str(), stderr);
      std::lock_guard<std::mutex> lock(mission_mutex);
      mission_given_finished = true;
      mission_result = "refused: " + bad->error().message();
      if (o.exit_after_mission) stop_requested = true;
      return;
    }
    job->who = "the command line";
    const std::string why = Submit(std::move(job));
    if (!why.empty()) log.Error("mission " + o.mission_path + ": " + why);
  }

  int Shutdown() {
    const auto begin = Clock::now();
    log.Notice("shutting down (" + stop_cause + ")");
    notifier.Stopping();
    LogEvent(EventKind::kStateChange, kNoModule, "shutting down: " + stop_cause);
    // 1. The mission's abort handler (bounded by the interpreter's handler budget).
    StopMission("shutdown (" + stop_cause + ")");
    for (int i = 0; i < 300 && mission_running; ++i) {
      DrainSupervisorEvents();
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    shutting_down = true;
    mission_cv.notify_all();
    if (mission_thread.joinable()) mission_thread.join();
    // 2. Stop the gait and disarm: the modules hold, then their lifetimes run out.
    stop_motion = true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    cycle->supervisor().RequestDisarm();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    cycle->supervisor().RequestShutdown();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    DrainSupervisorEvents();
    const LoopStatistics stats = loop->statistics();
    loop->Stop();
    cycle->StopEstimatorThread();
    cli->Stop();
    // 3. Flush the log.
    const TelemetryStats ts = tlog->stats();
    tlog->Close();
    const double took = std::chrono::duration<double>(Clock::now() - begin).count();
    log.Notice("stopped in " + Fixed(took, 2) + " s");
    if (o.print_summary) PrintSummary(stats, ts);
    segmented.reset();
    group_io = nullptr;
    chains.clear();
    if (startup_failed) return 1;
    std::lock_guard<std::mutex> lock(mission_mutex);
    if (!o.mission_path.empty() && !mission_given_completed) return 3;
    return 0;
  }

  void PrintSummary(const LoopStatistics& l, const TelemetryStats& ts) {
    const EstimateView est = cycle->estimate();
    const TelemetrySnapshot s = telemetry.Read();
    int present = 0;
    for (int i = 0; i < s.module_count; ++i) present += s.modules[static_cast<std::size_t>(i)].present;
    const uint64_t ioc = io_cycles.load();
    std::ostringstream out;
    out << "\n== snaked summary\n";
    for (const auto& chain : chains) {
      out << "chain '" << chain->name << "' over " << chain->transport << ": " << chain->registry.Ordered().size()
          << " modules discovered and numbered in " << Fixed(chain->discovery_s * 1e3, 0) << " ms\n";
      out << "manifest " << chain->manifest_path << ": " << (chain->manifest.may_arm() ? "agrees" : "DIFFERS") << "\n";
    }
    if (chains.size() > 1) {
      out << "one snake of " << module_total << " modules on " << chains.size() << " chains: "
          << (joins.empty() ? "they join in the configured order" : "they do NOT join as configured: " + joins) << "\n";
    }
    out << present << " of " << module_total << " modules answering at the end\n";
    out << "control loop: " << o.config.control().rate_hz() << " Hz, " << l.cycles << " cycles, " << l.overruns
        << " overruns; period error p50 " << Fixed(static_cast<double>(l.period_error_p50_ns) * 1e-3, 0) << " us, p99 "
        << Fixed(static_cast<double>(l.period_error_p99_ns) * 1e-3, 0) << " us, max "
        << Fixed(static_cast<double>(l.period_error_max_ns) * 1e-3, 0) << " us; cycle time p50 "
        << Fixed(static_cast<double>(l.cycle_time_p50_ns) * 1e-3, 0) << " us, p99 "
        << Fixed(static_cast<double>(l.cycle_time_p99_ns) * 1e-3, 0) << " us; " << loop->realtime().scheduler << "\n";
    int64_t rt50 = 0, rt99 = 0, rtmax = 0;
    for (int i = 0; i < group_io->size(); ++i) {
      const drivers::LatencyHistogram& h = group_io->link_stats(i).round_trip;
      rt50 = std::max(rt50, h.QuantileNs(0.5));
      rt99 = std::max(rt99, h.QuantileNs(0.99));
      rtmax = std::max(rtmax, h.max_ns());
    }
    out << "command to feedback (request sent to reply received), worst module: p50 "
        << Fixed(static_cast<double>(rt50) * 1e-3, 0) << " us, p99 " << Fixed(static_cast<double>(rt99) * 1e-3, 0)
        << " us, max " << Fixed(static_cast<double>(rtmax) * 1e-3, 0) << " us\n";
    rusage ru{};
    ::getrusage(RUSAGE_SELF, &ru);
    const double cpu_s = static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                         static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) * 1e-6;
    out << "CPU: " << Fixed(100.0 * cpu_s / Now(), 1) << " % of one core over " << Fixed(Now(), 1)
        << " s (the whole process" << (!chains.empty() && chains[0]->emulator ? ", the emulator included" : "") << ")\n";
    out << "feedback missed: "
        << Fixed(ioc > 0 ? 100.0 * static_cast<double>(io_missing.load()) / (static_cast<double>(ioc) * static_cast<double>(fb.size())) : 0.0, 3)
        << " % of " << ioc << " group cycles\n";
    out << "estimator (" << estimators::PoseFilterKindName(cycle->options().pose.kind) << "): "
        << (s.estimator_healthy ? "healthy" : "unhealthy: " + std::string(cycle->estimator_reason())) << ", "
        << est.resets << " resets, " << est.outliers_total << " outliers flagged, " << est.inputs_dropped
        << " inputs dropped (its thread was busy)\n";
    if (const estimators::ThermalEstimator* th = cycle->thermal()) {
      out << "thermal model: hottest winding " << Fixed(th->MaxWinding_C(), 1) << " degC, lowest torque derating "
          << Fixed(th->MinDerating(), 2) << " (" << th->count(estimators::ThermalStatus::kRejectedNaN) +
                                                        th->count(estimators::ThermalStatus::kRejectedDt) +
                                                        th->count(estimators::ThermalStatus::kRejectedDuplicateTimestamp)
          << " samples refused)\n";
    }
    {
      std::lock_guard<std::mutex> lock(mission_mutex);
      out << "mission: " << (mission_name.empty() ? "none" : mission_name + " " + mission_result) << "\n";
    }
    out << "telemetry log " << db_path << ": " << ts.feedback.rows_written << " feedback, " << ts.commands.rows_written
        << " command, " << ts.estimates.rows_written << " estimate, " << ts.events.rows_written << " event rows; "
        << (ts.feedback.dropped + ts.commands.dropped + ts.estimates.dropped) << " samples dropped\n";
    std::fputs(out.str().c_str(), stdout);
    std::fflush(stdout);
  }
};

Daemon::Daemon(DaemonOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}
Daemon::~Daemon() = default;
int Daemon::Run() { return impl_->Run(); }

}  // namespace snake::daemon
