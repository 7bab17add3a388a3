#include "snake/drivers/segmented_group.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace snake::drivers {
namespace {

// One segment's result into the group's: counts add up, a refused send is remembered, the
// group's cycle ends with its last segment.
void Accumulate(const CycleResult& e, CycleResult* r) {
  r->fresh += e.fresh;
  r->missing += e.missing;
  r->expired_commands += e.expired_commands;
  r->reboots_detected += e.reboots_detected;
  r->finished_ns = std::max(r->finished_ns, e.finished_ns);
  r->any_send_failed = r->any_send_failed || e.status == CycleStatus::kSendFailed || e.any_send_failed;
}

}  // namespace

SegmentedGroup::SegmentedGroup(std::vector<GroupIo*> segments, const Options& options, TimeSource& time)
    : options_(options), time_(time) {
  if (segments.empty()) throw std::invalid_argument("segmented group '" + options.name + "': no segments");
  for (std::size_t k = 0; k < segments.size(); ++k) {
    GroupIo* g = segments[k];
    const std::string which = "segmented group '" + options.name + "': segment " + std::to_string(k);
    if (g == nullptr) throw std::invalid_argument(which + " is null");
    if (!g->SupportsSplitPhase()) {
      throw std::invalid_argument(which + " (" + g->name() +
                                  ") has no split phase, so it cannot collect together with the others");
    }
    Segment s;
    s.group = g;
    s.offset = size_;
    s.size = g->size();
    size_ += s.size;
    supports_gains_ = supports_gains_ && g->SupportsGains();
    segments_.push_back(s);
  }
  if (size_ > 64) {
    throw std::invalid_argument("segmented group '" + options.name + "': " + std::to_string(size_) +
                                " modules in all; at most 64");
  }
  if (options_.collect_slice_ns <= 0) {
    throw std::invalid_argument("segmented group '" + options.name + "': collect_slice_ns must be positive");
  }
}

CycleResult SegmentedGroup::Cycle(std::span<const JointCommand> commands, int64_t deadline_ns,
                                  std::span<JointFeedback> feedback) {
  const CycleResult r = Begin(commands, feedback);
  if (!open_) return r;
  Collect(deadline_ns, feedback);
  return End(feedback);
}

CycleResult SegmentedGroup::Begin(std::span<const JointCommand> commands, std::span<JointFeedback> feedback) {
  if (open_) End(feedback);
  CycleResult r;
  r.started_ns = time_.NowNs();
  r.finished_ns = r.started_ns;
  if (commands.size() != static_cast<std::size_t>(size_) || feedback.size() != static_cast<std::size_t>(size_)) {
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  started_ns_ = r.started_ns;
  bool any_open = false;
  for (Segment& s : segments_) {
    s.begun = s.group->Begin(Part(commands, s), Part(feedback, s));
    s.open = s.begun.status == CycleStatus::kOk;
    s.complete = false;
    any_open = any_open || s.open;
  }
  open_ = any_open;
  if (!any_open) {
    // No segment began (each was flushed or refused its sends): their failures together (a
    // refused send counted its modules missed).
    for (const Segment& s : segments_) Accumulate(s.begun, &r);
    r.status = r.any_send_failed ? CycleStatus::kSendFailed : CycleStatus::kNotConfigured;
    return r;
  }
  r.status = CycleStatus::kOk;  // End() gives the verdict
  r.finished_ns = time_.NowNs();
  return r;
}

bool SegmentedGroup::Collect(int64_t deadline_ns, std::span<JointFeedback> feedback) {
  if (!open_ || feedback.size() != static_cast<std::size_t>(size_)) return false;
  for (;;) {
    int left = 0;
    for (const Segment& s : segments_) left += s.open && !s.complete;
    if (left == 0) return true;
    const int64_t now = time_.NowNs();
    // Each segment in turn takes what arrived, waiting a slice at most while others wait too;
    // a segment alone waits for the deadline. Past the deadline every segment still takes what
    // is there once (its Collect returns at once), and the cycle ends.
    const int64_t slice_end = left == 1 ? deadline_ns : std::min(deadline_ns, now + options_.collect_slice_ns);
    for (Segment& s : segments_) {
      if (!s.open || s.complete) continue;
      s.complete = s.group->Collect(slice_end, Part(feedback, s));
    }
    if (now >= deadline_ns) {
      for (const Segment& s : segments_) {
        if (s.open && !s.complete) return false;
      }
      return true;
    }
  }
}

CycleResult SegmentedGroup::End(std::span<JointFeedback> feedback) {
  CycleResult r;
  if (!open_ || feedback.size() != static_cast<std::size_t>(size_)) {
    r.status = CycleStatus::kNotConfigured;
    return r;
  }
  open_ = false;
  r.started_ns = started_ns_;
  r.finished_ns = started_ns_;
  bool any_sent = false;
  for (Segment& s : segments_) {
    // A segment whose Begin() failed: that result (a refused send has counted its modules as
    // missed; a flushed segment counted nothing and requested nothing).
    const CycleResult e = s.open ? s.group->End(Part(feedback, s)) : s.begun;
    s.open = false;
    Accumulate(e, &r);  // End() reports what its Begin() counted too
    any_sent = any_sent || (e.status != CycleStatus::kSendFailed && e.status != CycleStatus::kNotConfigured);
  }
  if (!any_sent) {
    r.status = CycleStatus::kSendFailed;
  } else if (r.missing == 0) {
    r.status = CycleStatus::kOk;
  } else {
    r.status = r.fresh > 0 ? CycleStatus::kPartial : CycleStatus::kNoFeedback;
  }
  return r;
}

bool SegmentedGroup::SetGains(const GainsRequest& gains) {
  // Checked first, as the segments check it, so that none refuses after another has taken it.
  if (!supports_gains_ || !gains.valid()) return false;
  for (Segment& s : segments_) {
    if (!s.group->SetGains(gains)) return false;
  }
  return true;
}

int SegmentedGroup::GainsPending() const {
  int n = 0;
  for (const Segment& s : segments_) n += s.group->GainsPending();
  return n;
}

int SegmentedGroup::GainsFailed() const {
  int n = 0;
  for (const Segment& s : segments_) n += s.group->GainsFailed();
  return n;
}

void SegmentedGroup::Flush() {
  for (Segment& s : segments_) s.group->Flush();
}

void SegmentedGroup::Resume() {
  for (Segment& s : segments_) s.group->Resume();
}

const ModuleLinkStats& SegmentedGroup::link_stats(int index) const {
  for (const Segment& s : segments_) {
    if (index < s.offset + s.size) return s.group->link_stats(index - s.offset);
  }
  // GroupIo's contract: index < size(). Out of it, the last module's (never out of bounds).
  return segments_.back().group->link_stats(segments_.back().size - 1);
}

}  // namespace snake::drivers
