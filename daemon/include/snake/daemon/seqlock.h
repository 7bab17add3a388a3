#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <type_traits>

// A single-writer sequence lock for small trivially copyable snapshots (loop statistics, the
// telemetry a mission reads): the writer never waits, readers retry while a write is under way.
// The payload is held in relaxed atomic words, so the copy is not a data race.
namespace snake::daemon {

template <class T>
class SeqLock {
  static_assert(std::is_trivially_copyable_v<T>, "SeqLock holds trivially copyable snapshots");

 public:
  SeqLock() { Write(T{}); }

  /// One writer thread only. Wait-free.
  void Write(const T& value) noexcept {
    std::array<uint64_t, kWords> words{};
    std::memcpy(words.data(), &value, sizeof(T));
    const uint64_t s = sequence_.load(std::memory_order_relaxed);
    sequence_.store(s + 1, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    for (std::size_t i = 0; i < kWords; ++i) words_[i].store(words[i], std::memory_order_relaxed);
    sequence_.store(s + 2, std::memory_order_release);
  }

  /// Any number of readers; retries while the writer is inside Write().
  T Read() const noexcept {
    std::array<uint64_t, kWords> words{};
    while (true) {
      const uint64_t before = sequence_.load(std::memory_order_acquire);
      if ((before & 1U) != 0U) continue;
      for (std::size_t i = 0; i < kWords; ++i) words[i] = words_[i].load(std::memory_order_relaxed);
      std::atomic_thread_fence(std::memory_order_acquire);
      if (sequence_.load(std::memory_order_relaxed) == before) break;
    }
    T out;
    std::memcpy(static_cast<void*>(&out), words.data(), sizeof(T));
    return out;
  }

  /// At most `attempts` tries, for a real-time reader whose writer may be preempted by it
  /// mid-write (on the same CPU it would spin until the writer runs again): false, and `out`
  /// untouched, when every try met a write under way.
  bool TryRead(T* out, int attempts) const noexcept {
    std::array<uint64_t, kWords> words{};
    for (int a = 0; a < attempts; ++a) {
      const uint64_t before = sequence_.load(std::memory_order_acquire);
      if ((before & 1U) != 0U) continue;
      for (std::size_t i = 0; i < kWords; ++i) words[i] = words_[i].load(std::memory_order_relaxed);
      std::atomic_thread_fence(std::memory_order_acquire);
      if (sequence_.load(std::memory_order_relaxed) != before) continue;
      std::memcpy(static_cast<void*>(out), words.data(), sizeof(T));
      return true;
    }
    return false;
  }

 private:
  static constexpr std::size_t kWords = (sizeof(T) + sizeof(uint64_t) - 1) / sizeof(uint64_t);
  std::atomic<uint64_t> sequence_{0};
  std::array<std::atomic<uint64_t>, kWords> words_{};
};

}  // namespace snake::daemon
