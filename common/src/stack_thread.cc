#include "snake/common/stack_thread.h"

#include <cerrno>
#include <exception>
#include <memory>
#include <string>
#include <system_error>
#include <utility>

namespace snake {
namespace {

void* Trampoline(void* arg) {
  const std::unique_ptr<std::function<void()>> body(static_cast<std::function<void()>*>(arg));
  (*body)();
  return nullptr;
}

}  // namespace

StackThread::StackThread(std::size_t stack_bytes, std::function<void()> body) {
  pthread_attr_t attr;
  int rc = pthread_attr_init(&attr);
  if (rc == 0) rc = pthread_attr_setstacksize(&attr, stack_bytes);
  auto owned = std::make_unique<std::function<void()>>(std::move(body));
  if (rc == 0) rc = pthread_create(&thread_, &attr, Trampoline, owned.get());
  pthread_attr_destroy(&attr);
  if (rc != 0) {
    throw std::system_error(rc, std::generic_category(),
                            "StackThread: cannot start a thread with a " + std::to_string(stack_bytes) + "-byte stack");
  }
  owned.release();  // the thread owns it now
  joinable_ = true;
}

StackThread::~StackThread() {
  if (joinable_) std::terminate();
}

StackThread::StackThread(StackThread&& other) noexcept
    : thread_(other.thread_), joinable_(std::exchange(other.joinable_, false)) {}

StackThread& StackThread::operator=(StackThread&& other) noexcept {
  if (joinable_) std::terminate();
  thread_ = other.thread_;
  joinable_ = std::exchange(other.joinable_, false);
  return *this;
}

void StackThread::join() {
  if (!joinable_) throw std::system_error(EINVAL, std::generic_category(), "StackThread::join: not joinable");
  const int rc = pthread_join(thread_, nullptr);
  if (rc != 0) throw std::system_error(rc, std::generic_category(), "StackThread::join");
  joinable_ = false;
}

}  // namespace snake
