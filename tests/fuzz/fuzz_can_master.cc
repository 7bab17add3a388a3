// The CANopen master and the CAN cyclic group fed arbitrary frames: what any node, a faulty
// one or a babbler can put on the bus. After a Start() that a tiny responder answers, the input
// is records of 12 bytes - id (2, LE, 11 bits), length (low 4 bits, at most 8; bit 7 ends the
// cycle, bit 6 then does a Flush()/Resume(), bit 5 an SDO upload between cycles), 8 data bytes,
// a time step in 10 us units - delivered to the bus in cycles.
// Properties: never crashes; every cycle returns by its deadline with fresh + missing = size;
// fresh feedback holds finite numbers; an SDO upload ends (done or aborted) within its timeout.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "fuzz_check.h"
#include "snake/drivers/can_group.h"
#include "snake/drivers/canopen_master.h"

namespace {

using namespace snake;

class ManualTime final : public drivers::TimeSource {
 public:
  int64_t NowNs() override { return now_ns += 1000; }  // every look at the clock costs 1 us
  void SleepUntilNs(int64_t t_ns) override { now_ns = std::max(now_ns, t_ns); }
  int64_t now_ns = 1'000'000'000;
};

// Delivers queued frames; answers SDO downloads (the group's Start()) like a module would.
class FuzzBus final : public drivers::CanBus {
 public:
  explicit FuzzBus(ManualTime* time) : time_(time) {}
  bool TrySend(const protocol::CanFrame& f) override {
    const uint32_t id = f.id();
    if (answer_downloads && id > 0x600 && id <= 0x67f && f.len == 8 && (f.data[0] & 0xe0) == 0x20) {
      protocol::CanFrame a;
      a.can_id = 0x580 + (id - 0x600);
      a.len = 8;
      a.data = {0x60, f.data[1], f.data[2], f.data[3], 0, 0, 0, 0};
      rx.push_back(a);
    }
    return true;
  }
  size_t Poll(std::span<drivers::CanRxFrame> out) override {
    size_t n = 0;
    while (n < out.size() && !rx.empty()) {
      out[n++] = {rx.front(), time_->now_ns};
      rx.pop_front();
    }
    return n;
  }
  size_t FlushTx() override { return 0; }
  drivers::CanBusStats stats() const override { return {}; }
  std::string name() const override { return "fuzz"; }

  std::deque<protocol::CanFrame> rx;
  bool answer_downloads = true;

 private:
  ManualTime* time_;
};

bool Finite(const drivers::JointFeedback& f) {
  for (float v : {f.position_rad, f.velocity_rad_s, f.torque_Nm, f.deflection_rad, f.motor_position_rad,
                  f.motor_current_A, f.bus_voltage_V, f.board_temperature_C, f.winding_temperature_C,
                  f.accel_m_s2[0], f.accel_m_s2[1], f.accel_m_s2[2]}) {
    if (std::isinf(v)) return false;  // NaN is "not reported"
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  constexpr int kModules = 4;
  ManualTime time;
  FuzzBus bus(&time);
  // Coarse poll steps: the frames are all there at once, and the fuzzer runs faster.
  drivers::CanopenMaster::Options mo;
  mo.poll_step_s = 500e-6;
  mo.sdo_timeout_s = 0.005;
  drivers::CanopenMaster master(bus, time, mo);
  drivers::CanGroup::Options o;
  o.node_ids = {1, 2, 3, 4};
  o.poll_step_s = 500e-6;
  drivers::CanGroup group(master, o);
  group.Start();
  bus.answer_downloads = false;
  std::vector<drivers::JointCommand> cmd(kModules);
  std::vector<drivers::JointFeedback> fb(kModules);
  drivers::CanEvent events[16];
  const int64_t period_ns = 10'000'000;
  size_t pos = 0;
  int cycles = 0;
  while (pos + 12 <= size && cycles < 64) {
    bool flush = false, upload = false;
    for (; pos + 12 <= size; pos += 12) {
      const uint8_t* r = data + pos;
      protocol::CanFrame f;
      f.can_id = static_cast<uint32_t>(r[0] | (r[1] << 8)) & 0x7ff;
      f.len = static_cast<uint8_t>(std::min(r[2] & 0x0f, 8));
      for (int k = 0; k < 8; ++k) f.data[static_cast<size_t>(k)] = r[3 + k];
      bus.rx.push_back(f);
      time.now_ns += 10'000 * r[11];
      if (r[2] & 0x80) {
        flush = (r[2] & 0x40) != 0;
        upload = (r[2] & 0x20) != 0;
        pos += 12;
        break;
      }
    }
    if (upload) {
      uint8_t out[64];
      const int64_t t0 = time.NowNs();
      const drivers::SdoResult s = master.Upload(static_cast<uint8_t>(1 + cycles % kModules), 0x1008, 0, out);
      (void)s.Describe(1, 0x1008, 0);
      // Each response may take the SDO timeout (5 ms); a segmented upload of 64 bytes has 10.
      FUZZ_CHECK(time.NowNs() - t0 < 200'000'000);
    }
    const int64_t now = time.NowNs();
    for (drivers::JointCommand& c : cmd) {
      c.position_rad = 0.1f;
      c.expires_ns = now + 5 * period_ns;
    }
    const int64_t deadline = now + period_ns / 2;
    const drivers::CycleResult res = group.Cycle(cmd, deadline, fb);
    FUZZ_CHECK(res.status != drivers::CycleStatus::kNotConfigured);
    FUZZ_CHECK(res.fresh + res.missing == kModules);
    FUZZ_CHECK(res.finished_ns >= res.started_ns);
    FUZZ_CHECK(time.now_ns <= deadline + 1'000'000);  // returns at the deadline, not later
    for (const drivers::JointFeedback& f : fb) {
      if (f.fresh) FUZZ_CHECK(Finite(f));
    }
    master.TakeEvents(events);
    if (flush) {
      group.Flush();
      FUZZ_CHECK(group.Cycle(cmd, time.NowNs() + period_ns, fb).status == drivers::CycleStatus::kNotConfigured);
      group.Resume();
    }
    time.SleepUntilNs(now + period_ns);
    ++cycles;
  }
  return 0;
}
