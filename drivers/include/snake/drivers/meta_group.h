#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "snake/drivers/group_io.h"
#include "snake/drivers/meta_link.h"
#include "snake/drivers/registry.h"
#include "snake/drivers/time_source.h"
#include "snake/v1/meta.pb.h"

// Cyclic group I/O over a meta link (UDP: one datagram per module; the serial chain: one frame
// per module, routed by destination_serial). Each cycle sends every module one meta-message
// carrying its command (when present and not expired) and a feedback request, stamped with a
// per-module sequence number and the host tx time; replies are matched by their ack_sequence,
// so late, duplicated and reordered replies are told apart from fresh ones, and a module whose
// own sequence and uptime restart has rebooted.
namespace snake::drivers {

struct MetaMember {
  MetaAddress address;
  uint32_t serial = 0;
  std::string name;  // for reports, e.g. "module 3 (127.0.0.12:7100)"
};

class MetaGroup final : public GroupIo {
 public:
  struct Options {
    uint32_t client_id = 0x534e4b44;  // "SNKD"; modules lock commands to one client at a time
    /// Send each command's remaining lifetime (expires_ns - now, in ms, at least 1) as
    /// command.command_lifetime_ms, so the module's own watchdog enforces the same expiry
    /// even if the host stops. False: the module keeps its configured lifetime.
    bool lifetime_from_expiry = true;
    /// Poll the link in a loop while collecting feedback instead of sleeping in ppoll. An idle
    /// CPU of a virtual machine can take hundreds of microseconds to wake for a datagram; this
    /// keeps the collection window short there, at the cost of the core for that window.
    bool busy_poll = false;
  };

  /// Members in chain order. The link must outlive the group.
  /// @throws std::invalid_argument for an empty group, a null link or duplicate members.
  MetaGroup(MetaLink* link, std::vector<MetaMember> members, const Options& options,
            TimeSource& time = MonotonicClock::Instance());
  MetaGroup(MetaLink* link, std::vector<MetaMember> members)
      : MetaGroup(link, std::move(members), Options{}) {}
  /// The numbered modules of `registry`, in chain order.
  /// @throws std::invalid_argument when the registry has no complete numbering.
  static std::vector<MetaMember> MembersFrom(const Registry& registry);

  int size() const override { return static_cast<int>(members_.size()); }
  CycleResult Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                    std::span<JointFeedback> feedback) override;
  /// Split phase (GroupIo): Cycle() is Begin() + Collect(deadline) + End(). Begin() sends to
  /// every module and returns at once; Collect() receives until all answered or the deadline;
  /// End() closes the cycle (a module that did not answer has missed it). A group of several
  /// chains collects from them all at once (SegmentedGroup).
  bool SupportsSplitPhase() const override { return true; }
  CycleResult Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) override;
  bool Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) override;
  CycleResult End(std::span<JointFeedback> feedback) override;
  bool SupportsGains() const override { return true; }
  bool SetGains(const GainsRequest& gains) override;
  int GainsPending() const override;
  void Flush() override;
  void Resume() override;
  const ModuleLinkStats& link_stats(int index) const override {
    return members_[static_cast<size_t>(index)].stats;
  }
  std::string name() const override { return "meta:" + link_->name(); }
  /// Replies that carried a rejection (per module), e.g. commands locked by another client.
  uint64_t rejections(int index) const { return members_[static_cast<size_t>(index)].rejections; }

 private:
  struct Member {
    MetaAddress address;
    uint32_t serial = 0;
    std::string name;
    uint32_t sequence = 0;       // of the latest request
    int64_t tx_ns = 0;           // host tx time of the latest request
    bool answered = false;       // the latest request has been answered
    bool have_module_clock = false;
    uint32_t module_sequence = 0;
    uint64_t module_tx_us = 0;
    uint64_t rejections = 0;
    bool gains_pending = false;  // the group's gains_ go with every request until acknowledged
    uint32_t gains_sent_sequence = 0;  // the latest request that carried them
    ModuleLinkStats stats;
  };

  int FindMember(const MetaRx& rx, const snake::v1::Header& h) const;
  /// Returns true when the reply is this cycle's fresh answer for member m.
  bool Accept(int m, const MetaRx& rx, JointFeedback* out, CycleResult* result);

  MetaLink* link_;
  std::vector<Member> members_;
  Options options_;
  TimeSource& time_;
  bool flushed_ = false;
  bool open_ = false;      // Begin() sent a cycle that End() has not closed
  size_t sent_ = 0;        // requests the open cycle sent
  size_t waiting_ = 0;     // of them, not yet answered
  CycleResult pending_;    // the open cycle's result so far
  GainsRequest gains_;  // the last SetGains (any(): a rebooted module gets them again)
  snake::v1::MetaMessage request_;
  snake::v1::MetaMessage reply_;
  std::vector<uint8_t> tx_;
};

}  // namespace snake::drivers
