#include "snake/common/stack_thread.h"

#include <atomic>
#include <cstring>
#include <string>
#include <system_error>

#include <gtest/gtest.h>

namespace snake {
namespace {

// The stack the running thread has, from its own attributes.
std::size_t OwnStackBytes() {
  pthread_attr_t attr;
  std::size_t bytes = 0;
  if (pthread_getattr_np(pthread_self(), &attr) == 0) {
    pthread_attr_getstacksize(&attr, &bytes);
    pthread_attr_destroy(&attr);
  }
  return bytes;
}

// Touches `bytes` of this frame's stack, so that a thread with less would fault.
__attribute__((noinline)) int UseStack(std::size_t bytes) {
  volatile char* block = static_cast<volatile char*>(__builtin_alloca(bytes));
  for (std::size_t i = 0; i < bytes; i += 4096) block[i] = static_cast<char>(i);
  return block[bytes / 2];
}

TEST(StackThreadTest, RunsTheBodyOnAStackOfTheRequestedSize) {
  std::atomic<std::size_t> seen{0};
  std::atomic<int> used{-1};
  StackThread t(StackThread::kEstimatorStackBytes, [&] {
    seen = OwnStackBytes();
    used = UseStack(std::size_t{10} << 20);  // more than std::thread's 8 MiB default could hold
  });
  ASSERT_TRUE(t.joinable());
  t.join();
  EXPECT_FALSE(t.joinable());
  EXPECT_GE(seen.load(), StackThread::kEstimatorStackBytes);
  EXPECT_NE(used.load(), -1);
}

TEST(StackThreadTest, MovesAndRefusesBadUse) {
  std::atomic<int> runs{0};
  StackThread a(std::size_t{1} << 20, [&] { ++runs; });
  StackThread b(std::move(a));
  EXPECT_FALSE(a.joinable());  // NOLINT(bugprone-use-after-move): the moved-from state is specified
  EXPECT_TRUE(b.joinable());
  b.join();
  EXPECT_EQ(runs.load(), 1);
  EXPECT_THROW(b.join(), std::system_error);
  // A stack below PTHREAD_STACK_MIN is refused, with the size in the message.
  try {
    StackThread tiny(16, [] {});
    tiny.join();
    ADD_FAILURE() << "a 16-byte stack was accepted";
  } catch (const std::system_error& e) {
    EXPECT_NE(std::string(e.what()).find("16-byte stack"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace snake
