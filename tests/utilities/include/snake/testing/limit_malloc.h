#pragma once

// A guard that counts heap allocations made by the current thread while it is alive (after
// Drake's test_utilities/limit_malloc.h). Real-time code is wrapped in one and the test expects
// a count of zero:
//
//   snake::testing::LimitMalloc guard;
//   dut.RtCycle();
//   EXPECT_EQ(guard.allocations(), 0);
//
// It replaces the global operator new family (all builds) and malloc/calloc/realloc (builds
// without AddressSanitizer, whose allocator must stay in charge of malloc).
namespace snake::testing {

class LimitMalloc {
 public:
  LimitMalloc();
  ~LimitMalloc();
  LimitMalloc(const LimitMalloc&) = delete;
  LimitMalloc& operator=(const LimitMalloc&) = delete;

  /// Allocations on this thread since construction.
  long allocations() const;

 private:
  long start_;
  bool outer_active_;
};

/// Inside a LimitMalloc, suspends counting on this thread while alive: for code the test does
/// not hold to the rule, such as the emulator advancing simulated time from inside a
/// TimeSource, or an emulated transport. Outside a LimitMalloc it does nothing.
class UncountedScope {
 public:
  UncountedScope();
  ~UncountedScope();
  UncountedScope(const UncountedScope&) = delete;
  UncountedScope& operator=(const UncountedScope&) = delete;

 private:
  bool outer_active_;
};

/// True when malloc() itself is counted (false under AddressSanitizer: only operator new is).
bool CountsMalloc();

}  // namespace snake::testing
