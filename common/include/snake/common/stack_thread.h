#pragma once

#include <cstddef>
#include <functional>

#include <pthread.h>

namespace snake {

/// A joinable thread with a stack of a chosen size. std::thread takes the process default,
/// which is RLIMIT_STACK, or 2 MiB on x86-64 when that is unlimited. The pose filter's Eigen
/// products keep their blocking buffers on the stack (EIGEN_STACK_ALLOCATION_LIMIT, so that the
/// cycle does not allocate), and at 64 modules the UKF's step needs between 2 and 3 MiB of it.
class StackThread {
 public:
  /// The stack of the threads that run the estimators (16 MiB: the 4 MiB buffer limit twice,
  /// with room for the frames).
  static constexpr std::size_t kEstimatorStackBytes = std::size_t{16} << 20;

  StackThread() = default;
  /// Starts `body` on a new thread with `stack_bytes` of stack.
  /// @throws std::system_error naming the stack size if the thread cannot be created.
  StackThread(std::size_t stack_bytes, std::function<void()> body);
  /// Like std::thread: std::terminate if still joinable.
  ~StackThread();
  StackThread(StackThread&& other) noexcept;
  StackThread& operator=(StackThread&& other) noexcept;
  StackThread(const StackThread&) = delete;
  StackThread& operator=(const StackThread&) = delete;

  bool joinable() const { return joinable_; }
  void join();

 private:
  pthread_t thread_{};
  bool joinable_ = false;
};

}  // namespace snake
