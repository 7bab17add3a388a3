// The safety supervisor in closed loop against vcan_sim's in-process chain: 16 modules follow
// a travelling wave; module 5 overheats (its firmware's over-temperature threshold is lowered
// below its winding temperature, so the module raises and latches kOverTemperature itself);
// the supervisor latches the fault and the whole chain holds where it was; after the module
// cools and its own fault is cleared the chain stays held, and only an explicit Clear and a
// new arm let the gait run again.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

#include "snake/daemon/supervisor.h"
#include "snake/protocol/fault_codes.h"
#include "snake/vcan_sim/chain.h"

namespace snake::daemon {
namespace {

constexpr int kModules = 16;
constexpr int64_t kPeriodNs = 2'000'000;  // 500 Hz: two emulator ticks per cycle

class ClosedLoop {
 public:
  ClosedLoop() : chain_(Config()), sup_(Options()), fb_(kModules), cmd_(kModules) {
    sup_.ConfigureDone();
    sup_.DiscoveryDone();
  }

  static vcan_sim::ChainConfig Config() {
    vcan_sim::ChainConfig c;
    c.num_modules = kModules;
    c.seed = 11;
    return c;
  }
  static SupervisorOptions Options() {
    SupervisorOptions o;
    o.module_count = kModules;
    o.rate_hz = 500;
    return o;
  }

  // The controller: a travelling wave of 0.4 rad at 0.5 Hz.
  static float Wave(double t_s, int i) {
    return static_cast<float>(0.4 * std::sin(2 * 3.14159265358979 * 0.5 * t_s + 0.8 * i));
  }

  // `seconds` of control cycles.
  void Run(double seconds) {
    const int cycles = static_cast<int>(std::lround(seconds * 500));
    for (int k = 0; k < cycles; ++k) {
      for (int i = 0; i < kModules; ++i) {
        const vcan_sim::FirmwareStatus s = chain_.module(i).firmware_status();
        drivers::JointFeedback& f = fb_[static_cast<std::size_t>(i)];
        f.fresh = true;
        f.missed_cycles = 0;
        f.position_rad = static_cast<float>(s.position_rad);
        f.velocity_rad_s = static_cast<float>(s.velocity_rad_s);
        f.torque_Nm = static_cast<float>(s.torque_Nm);
        f.winding_temperature_C = static_cast<float>(s.winding_C);
        f.board_temperature_C = static_cast<float>(s.housing_C);
        f.fault_flags = s.fault_mask;
        f.command_expired = s.command_expired;
        drivers::JointCommand& c = cmd_[static_cast<std::size_t>(i)];
        c = drivers::JointCommand{};
        c.position_rad = Wave(chain_.time_s(), i);
      }
      CycleInputs in;
      in.deadline_ns = deadline_ns_;
      status_ = sup_.Cycle(fb_, cmd_, in);
      for (int i = 0; i < kModules; ++i) {
        const drivers::JointCommand& c = cmd_[static_cast<std::size_t>(i)];
        if (c.expires_ns == 0) continue;
        EXPECT_EQ(c.expires_ns, deadline_ns_ + sup_.options().command_lifetime_ns);
        vcan_sim::CommandUpdate u;
        const auto set = [](float v, bool* has, double* out) {
          if (!std::isnan(v)) {
            *has = true;
            *out = static_cast<double>(v);
          }
        };
        set(c.position_rad, &u.has_position, &u.position_rad);
        set(c.velocity_rad_s, &u.has_velocity, &u.velocity_rad_s);
        double tau = 0;
        bool has_tau = false;
        set(c.torque_Nm, &has_tau, &tau);
        double ff = 0;
        bool has_ff = false;
        set(c.feedforward_torque_Nm, &has_ff, &ff);
        if (has_tau || has_ff) {
          u.has_torque = true;
          u.torque_Nm = tau + ff;
        }
        chain_.module(i).SubmitCommand(u);
      }
      chain_.Step();
      chain_.Step();
      deadline_ns_ += kPeriodNs;
      if (each_) each_();
    }
  }

  std::vector<double> Angles() {
    std::vector<double> q(kModules);
    for (int i = 0; i < kModules; ++i) q[static_cast<std::size_t>(i)] = chain_.module(i).firmware_status().position_rad;
    return q;
  }

  vcan_sim::Chain& chain() { return chain_; }
  Supervisor& sup() { return sup_; }
  const SupervisorStatus& status() const { return status_; }
  void set_each(std::function<void()> f) { each_ = std::move(f); }

 private:
  vcan_sim::Chain chain_;
  Supervisor sup_;
  std::vector<drivers::JointFeedback> fb_;
  std::vector<drivers::JointCommand> cmd_;
  SupervisorStatus status_;
  int64_t deadline_ns_ = 1'000'000'000;
  std::function<void()> each_;
};

// The largest joint movement over `seconds` of the loop.
double LargestMotion(ClosedLoop* loop, double seconds, int skip_module = -1) {
  const std::vector<double> start = loop->Angles();
  double largest = 0;
  loop->set_each([&] {
    const std::vector<double> q = loop->Angles();
    for (int i = 0; i < kModules; ++i) {
      if (i == skip_module) continue;
      largest = std::max(largest, std::abs(q[static_cast<std::size_t>(i)] - start[static_cast<std::size_t>(i)]));
    }
  });
  loop->Run(seconds);
  loop->set_each(nullptr);
  return largest;
}

TEST(SupervisorEmulatorTest, AnOverheatedModuleHoldsTheChainUntilAnExplicitClear) {
  ClosedLoop loop;
  ASSERT_EQ(loop.sup().RequestArm({}), "");
  loop.Run(1.0);
  ASSERT_EQ(loop.status().state, LifecycleState::kArmed) << loop.status().reason_text();
  EXPECT_GT(LargestMotion(&loop, 1.0), 0.3);  // the gait moves the joints

  // Module 5 overheats: its firmware raises and latches over_temperature.
  loop.chain().module(5).WithConfig([](vcan_sim::FirmwareConfig* c) {
    c->thermal_max_C = 20;
    c->thermal_clear_C = 18;
  });
  loop.Run(0.02);
  EXPECT_EQ(loop.status().state, LifecycleState::kFaulted);
  EXPECT_TRUE(loop.status().chain_held);
  EXPECT_EQ(loop.status().fault_mask, uint64_t{1} << 5);
  EXPECT_EQ(loop.status().reason_text(), "module 5: fault over_temperature (the chain holds until clear)");
  loop.Run(1.0);  // the hold settles (the series-elastic joints stop from about 1.3 rad/s)
  EXPECT_LT(LargestMotion(&loop, 1.0, /*skip_module=*/5), 0.01);  // held, while the gait would move 0.4 rad

  // It cools: the module clears its own fault. No implicit resume.
  loop.chain().module(5).WithConfig([](vcan_sim::FirmwareConfig* c) {
    c->thermal_max_C = 100;
    c->thermal_clear_C = 80;
  });
  EXPECT_EQ(loop.chain().module(5).ClearFaultsNow(), 0u);
  loop.Run(0.5);  // module 5 coasted while faulted; it accepts the hold again now
  EXPECT_LT(LargestMotion(&loop, 1.0), 0.01);
  EXPECT_EQ(loop.status().state, LifecycleState::kFaulted);
  EXPECT_EQ(loop.status().fault_mask, uint64_t{1} << 5);

  // Arming is refused until the explicit clear; then the gait runs again.
  EXPECT_EQ(loop.sup().RequestArm({}), "");
  loop.Run(0.01);
  EXPECT_EQ(loop.status().reason_text(), "cannot arm: a latched fault awaits clear (module 5: over_temperature)");
  loop.sup().RequestClear(5);
  loop.Run(0.01);
  EXPECT_EQ(loop.status().state, LifecycleState::kReady);
  EXPECT_EQ(loop.sup().RequestArm({}), "");
  loop.Run(0.01);
  EXPECT_EQ(loop.status().state, LifecycleState::kArmed);
  EXPECT_GT(LargestMotion(&loop, 1.0), 0.3);
  EXPECT_EQ(loop.status().state, LifecycleState::kArmed);
}

}  // namespace
}  // namespace snake::daemon
