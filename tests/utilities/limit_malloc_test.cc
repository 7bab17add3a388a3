// The guard itself must be able to fail, or every "allocates nothing" test proves nothing.
#include "snake/testing/limit_malloc.h"

#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace snake::testing {
namespace {

TEST(LimitMallocTest, CountsOperatorNew) {
  LimitMalloc guard;
  auto p = std::make_unique<int>(3);
  EXPECT_EQ(guard.allocations(), 1);
}

TEST(LimitMallocTest, CountsVectorGrowth) {
  std::vector<int> v;
  LimitMalloc guard;
  for (int i = 0; i < 100; ++i) v.push_back(i);
  EXPECT_GT(guard.allocations(), 0);
}

TEST(LimitMallocTest, CountsMallocWhenNotUnderAsan) {
  if (!CountsMalloc()) GTEST_SKIP() << "AddressSanitizer owns malloc; only operator new is counted";
  LimitMalloc guard;
  void* volatile p = std::malloc(64);
  std::free(p);
  EXPECT_EQ(guard.allocations(), 1);
}

TEST(LimitMallocTest, ZeroWhenNothingIsAllocated) {
  std::vector<int> v;
  v.reserve(100);
  LimitMalloc guard;
  for (int i = 0; i < 100; ++i) v.push_back(i);
  EXPECT_EQ(guard.allocations(), 0);
}

TEST(LimitMallocTest, NestedGuardsCountIndependently) {
  LimitMalloc outer;
  auto a = std::make_unique<int>(1);
  {
    LimitMalloc inner;
    auto b = std::make_unique<int>(2);
    EXPECT_EQ(inner.allocations(), 1);
  }
  EXPECT_EQ(outer.allocations(), 2);
}

TEST(LimitMallocTest, UncountedScopeSuspendsCounting) {
  LimitMalloc guard;
  {
    UncountedScope pause;
    auto a = std::make_unique<int>(1);
  }
  EXPECT_EQ(guard.allocations(), 0);
  auto b = std::make_unique<int>(2);
  EXPECT_EQ(guard.allocations(), 1);  // counting resumes after the scope
}

}  // namespace
}  // namespace snake::testing
