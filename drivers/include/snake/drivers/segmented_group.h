#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "snake/drivers/group_io.h"
#include "snake/drivers/time_source.h"

// One snake on several chains (several buses or subnets): the chains' groups as one group,
// the first chain's modules first. A cycle begins every segment's cycle at once and collects
// from them all until the deadline, so the chains' replies wait for each other only as long
// as the slowest, and the feedback is one sample of the whole body for the estimator. Every
// segment must support split phase (MetaGroup, CanGroup). Real-time safe like its segments.
namespace snake::drivers {

class SegmentedGroup final : public GroupIo {
 public:
  struct Options {
    /// While several segments are still collecting, each waits at most this long in turn
    /// (their sockets are not polled together), so a reply waits at most about this times
    /// the number of segments before it is taken. The last segment left waits for the deadline.
    int64_t collect_slice_ns = 20'000;
    std::string name = "segments";
  };

  /// `segments` in snake order (head segment first); they must outlive this group.
  /// @throws std::invalid_argument for no segments, a null one, one without split phase, or
  /// more than 64 modules in all.
  SegmentedGroup(std::vector<GroupIo*> segments, const Options& options,
                 TimeSource& time = MonotonicClock::Instance());

  int size() const override { return size_; }
  /// Begin() + Collect(deadline) + End().
  CycleResult Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                    std::span<JointFeedback> feedback) override;
  bool SupportsSplitPhase() const override { return true; }
  /// Begins every segment's cycle; kOk when at least one segment's began (End() then gives the
  /// verdict, the others' failures included), else the first segment's failure.
  CycleResult Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) override;
  /// True once every open segment has all its replies.
  bool Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) override;
  CycleResult End(std::span<JointFeedback> feedback) override;
  /// Only when every segment can: otherwise SetGains() refuses and nothing changes anywhere.
  bool SupportsGains() const override { return supports_gains_; }
  bool SetGains(const GainsRequest& gains) override;
  int GainsPending() const override;
  int GainsFailed() const override;
  void Flush() override;
  void Resume() override;
  const ModuleLinkStats& link_stats(int index) const override;
  std::string name() const override { return options_.name; }

  int segments() const { return static_cast<int>(segments_.size()); }
  /// The snake index of segment k's module 0.
  int offset(int k) const { return segments_[static_cast<std::size_t>(k)].offset; }

 private:
  struct Segment {
    GroupIo* group = nullptr;
    int offset = 0;
    int size = 0;
    bool open = false;      // its Begin() opened a cycle that End() has not closed
    bool complete = false;  // its Collect() has every reply
    CycleResult begun;      // its Begin()'s result (a failure is folded into End()'s)
  };
  template <typename T>
  static std::span<T> Part(std::span<T> all, const Segment& s) {
    return all.subspan(static_cast<std::size_t>(s.offset), static_cast<std::size_t>(s.size));
  }

  std::vector<Segment> segments_;
  Options options_;
  TimeSource& time_;
  int size_ = 0;
  bool supports_gains_ = true;
  bool open_ = false;
  int64_t started_ns_ = 0;
};

}  // namespace snake::drivers
