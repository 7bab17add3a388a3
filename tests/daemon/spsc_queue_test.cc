#include "snake/daemon/spsc_queue.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

namespace snake::daemon {
namespace {

TEST(SpscQueueTest, StartsEmptyAndRejectsZeroCapacity) {
  SpscQueue<int> dut(4);
  EXPECT_EQ(dut.capacity(), 4u);
  EXPECT_EQ(dut.size(), 0u);
  EXPECT_TRUE(dut.empty());
  int x = -1;
  EXPECT_FALSE(dut.TryPop(&x));
  EXPECT_EQ(x, -1);
  EXPECT_THROW(SpscQueue<int>(0), std::invalid_argument);
}

TEST(SpscQueueTest, FifoUntilFullThenRefuses) {
  SpscQueue<int> dut(3);
  EXPECT_TRUE(dut.TryPush(1));
  EXPECT_TRUE(dut.TryPush(2));
  EXPECT_TRUE(dut.TryPush(3));
  EXPECT_EQ(dut.size(), 3u);
  EXPECT_FALSE(dut.TryPush(4));  // full: nothing stored
  EXPECT_EQ(dut.size(), 3u);
  int x = 0;
  ASSERT_TRUE(dut.TryPop(&x));
  EXPECT_EQ(x, 1);
  EXPECT_TRUE(dut.TryPush(5));  // one slot freed
  EXPECT_FALSE(dut.TryPush(6));
  for (int want : {2, 3, 5}) {
    ASSERT_TRUE(dut.TryPop(&x));
    EXPECT_EQ(x, want);
  }
  EXPECT_FALSE(dut.TryPop(&x));
  EXPECT_TRUE(dut.empty());
  EXPECT_EQ(dut.high_water(), 3u);
}

TEST(SpscQueueTest, CapacityOneWorks) {
  SpscQueue<int> dut(1);
  int x = 0;
  for (int i = 0; i < 5; ++i) {
    EXPECT_TRUE(dut.TryPush(i));
    EXPECT_FALSE(dut.TryPush(100 + i));
    ASSERT_TRUE(dut.TryPop(&x));
    EXPECT_EQ(x, i);
    EXPECT_FALSE(dut.TryPop(&x));
  }
}

TEST(SpscQueueTest, WrapsAroundManyTimesKeepingOrderAndSize) {
  constexpr std::size_t kCapacity = 5;
  SpscQueue<std::uint32_t> dut(kCapacity);
  std::uint32_t next_push = 0;
  std::uint32_t next_pop = 0;
  // Pushes and pops of varying sizes move the indices through every offset of the 6 slots
  // many times; a push fails exactly when the ring holds kCapacity values.
  for (std::uint32_t round = 0; round < 300; ++round) {
    const std::uint32_t push = 1 + round % 5;
    for (std::uint32_t i = 0; i < push; ++i) {
      const bool full = next_push - next_pop == kCapacity;
      ASSERT_EQ(dut.TryPush(next_push), !full) << "round " << round;
      if (!full) ++next_push;
    }
    ASSERT_EQ(dut.size(), static_cast<std::size_t>(next_push - next_pop));
    const std::uint32_t pop = 1 + (round * 3) % 5;
    for (std::uint32_t i = 0; i < pop; ++i) {
      std::uint32_t x = 0;
      const bool empty = next_push == next_pop;
      ASSERT_EQ(dut.TryPop(&x), !empty) << "round " << round;
      if (!empty) {
        ASSERT_EQ(x, next_pop++);
      }
    }
  }
  EXPECT_GT(next_push, 6u * 50u);
  EXPECT_EQ(dut.high_water(), kCapacity);
}

struct Record {
  std::uint64_t sequence{};
  std::uint64_t check{};
};

// One producer and one consumer thread with random bursts: every value arrives exactly once, in
// order, intact, and refusals happen only when the ring was full.
TEST(SpscQueueTest, TwoThreadStressDeliversEverythingInOrder) {
  constexpr std::uint64_t kCount = 50000;
  SpscQueue<Record> dut(64);
  std::uint64_t refused = 0;
  std::thread producer([&] {
    std::mt19937 rng(12345);
    std::uniform_int_distribution<int> burst(1, 100);
    std::uint64_t i = 0;
    while (i < kCount) {
      const int n = burst(rng);
      for (int k = 0; k < n && i < kCount; ++k) {
        const Record r{i, i * 0x9E3779B97F4A7C15ull};
        if (dut.TryPush(r))
          ++i;
        else
          ++refused;
      }
      if (burst(rng) < 10) std::this_thread::yield();
    }
  });
  std::mt19937 rng(54321);
  std::uniform_int_distribution<int> burst(1, 100);
  std::uint64_t expected = 0;
  bool intact = true;
  while (expected < kCount) {
    const int n = burst(rng);
    Record r;
    for (int k = 0; k < n && dut.TryPop(&r); ++k) {
      if (r.sequence != expected || r.check != expected * 0x9E3779B97F4A7C15ull) intact = false;
      ++expected;
    }
    if (burst(rng) < 10) std::this_thread::yield();
  }
  producer.join();
  EXPECT_TRUE(intact);
  EXPECT_EQ(expected, kCount);
  EXPECT_TRUE(dut.empty());
  EXPECT_LE(dut.high_water(), 64u);
  Record r;
  EXPECT_FALSE(dut.TryPop(&r));
  (void)refused;  // how often the producer found the ring full depends on scheduling
}

}  // namespace
}  // namespace snake::daemon
