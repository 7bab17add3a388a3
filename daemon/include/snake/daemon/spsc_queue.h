#pragma once

#include <atomic>
#include <cstddef>
#include <memory>
#include <new>
#include <stdexcept>
#include <type_traits>

namespace snake::daemon {

/// A bounded single-producer/single-consumer ring of trivially copyable values.
///
/// Threading contract: exactly one thread calls TryPush() (the producer) and exactly one thread
/// calls TryPop() (the consumer) at any time; the two may be the same thread. TryPush() and
/// TryPop() are real-time safe: wait-free, no allocation, no locks, no system calls, no throw.
/// The storage is allocated once, in the constructor. The producer's write becomes visible to
/// the consumer through a release store of the tail index, which the consumer loads with
/// acquire (and symmetrically for the slot the consumer frees).
///
/// size() and high_water() may be read from any thread; they are snapshots.
template <typename T>
class SpscQueue {
  static_assert(std::is_trivially_copyable_v<T>, "SpscQueue holds trivially copyable values");
  static_assert(std::is_default_constructible_v<T>, "SpscQueue preallocates default-constructed slots");

 public:
  /// Holds up to `capacity` values (capacity >= 1). Throws std::invalid_argument on 0.
  explicit SpscQueue(std::size_t capacity) : capacity_(capacity), slots_(capacity + 1), buffer_(MakeBuffer(capacity)) {}

  SpscQueue(const SpscQueue&) = delete;
  SpscQueue& operator=(const SpscQueue&) = delete;

  /// Producer only. Copies `value` in; false (and nothing stored) when the ring is full.
  [[nodiscard]] bool TryPush(const T& value) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    const std::size_t next = Next(tail);
    if (next == cached_head_) {
      cached_head_ = head_.load(std::memory_order_acquire);
      if (next == cached_head_) return false;
    }
    buffer_[tail] = value;
    tail_.store(next, std::memory_order_release);
    // A fresh (relaxed) look at the consumer's index: the cached one can be a whole ring stale.
    const std::size_t used = Distance(head_.load(std::memory_order_relaxed), next);
    if (used > high_water_.load(std::memory_order_relaxed)) high_water_.store(used, std::memory_order_relaxed);
    return true;
  }

  /// Consumer only. Moves the oldest value to `*out`; false when the ring is empty.
  [[nodiscard]] bool TryPop(T* out) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head == cached_tail_) {
      cached_tail_ = tail_.load(std::memory_order_acquire);
      if (head == cached_tail_) return false;
    }
    *out = buffer_[head];
    head_.store(Next(head), std::memory_order_release);
    return true;
  }

  /// The number of values the ring holds at most.
  std::size_t capacity() const { return capacity_; }
  /// A snapshot of the number of values held (exact when neither side is running).
  std::size_t size() const {
    return Distance(head_.load(std::memory_order_acquire), tail_.load(std::memory_order_acquire));
  }
  bool empty() const { return size() == 0; }
  /// The largest fill level the producer has seen right after a push (the consumer may have
  /// popped meanwhile, so this can exceed the true peak by the values popped during the push).
  std::size_t high_water() const { return high_water_.load(std::memory_order_relaxed); }

 private:
  static std::unique_ptr<T[]> MakeBuffer(std::size_t capacity) {
    if (capacity == 0) throw std::invalid_argument("SpscQueue: capacity must be at least 1");
    return std::make_unique<T[]>(capacity + 1);
  }
  std::size_t Next(std::size_t i) const noexcept { return i + 1 == slots_ ? 0 : i + 1; }
  std::size_t Distance(std::size_t from, std::size_t to) const noexcept {
    return to >= from ? to - from : to + slots_ - from;
  }

  // One slot stays empty so that head == tail means empty and Next(tail) == head means full.
  const std::size_t capacity_;
  const std::size_t slots_;
  const std::unique_ptr<T[]> buffer_;

  // The consumer's index and its cache of the producer's, on their own cache line.
  alignas(64) std::atomic<std::size_t> head_{0};
  std::size_t cached_tail_{0};
  // The producer's index, its cache of the consumer's and its high-water mark.
  alignas(64) std::atomic<std::size_t> tail_{0};
  std::size_t cached_head_{0};
  std::atomic<std::size_t> high_water_{0};
};

}  // namespace snake::daemon
