#include "snake/testing/limit_malloc.h"

#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__)
#define SNAKE_HAVE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SNAKE_HAVE_ASAN 1
#endif
#endif

namespace {

thread_local long g_allocations = 0;
thread_local bool g_active = false;

void Note() {
  if (g_active) ++g_allocations;
}

}  // namespace

#if !defined(SNAKE_HAVE_ASAN)
// glibc's own entry points, so the replacements below can forward to them.
extern "C" void* __libc_malloc(size_t);
extern "C" void* __libc_calloc(size_t, size_t);
extern "C" void* __libc_realloc(void*, size_t);

extern "C" void* malloc(size_t size) {
  Note();
  return __libc_malloc(size);
}
extern "C" void* calloc(size_t n, size_t size) {
  Note();
  return __libc_calloc(n, size);
}
extern "C" void* realloc(void* p, size_t size) {
  Note();
  return __libc_realloc(p, size);
}
#endif

namespace {
void* Allocate(size_t size) {
#if defined(SNAKE_HAVE_ASAN)
  Note();
#endif
  // With malloc replaced, malloc() already counts this allocation.
  void* p = std::malloc(size == 0 ? 1 : size);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
void* AllocateAligned(size_t size, std::align_val_t align) {
  Note();
  void* p = nullptr;
  if (posix_memalign(&p, static_cast<size_t>(align), size == 0 ? 1 : size) != 0) {
    throw std::bad_alloc();
  }
  return p;
}
}  // namespace

void* operator new(size_t size) { return Allocate(size); }
void* operator new[](size_t size) { return Allocate(size); }
void* operator new(size_t size, const std::nothrow_t&) noexcept {
  try {
    return Allocate(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](size_t size, const std::nothrow_t&) noexcept {
  try {
    return Allocate(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(size_t size, std::align_val_t a) { return AllocateAligned(size, a); }
void* operator new[](size_t size, std::align_val_t a) { return AllocateAligned(size, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, size_t) noexcept { std::free(p); }
void operator delete[](void* p, size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, size_t, std::align_val_t) noexcept { std::free(p); }

namespace snake::testing {

LimitMalloc::LimitMalloc() : start_(g_allocations), outer_active_(g_active) { g_active = true; }
LimitMalloc::~LimitMalloc() { g_active = outer_active_; }
long LimitMalloc::allocations() const { return g_allocations - start_; }

UncountedScope::UncountedScope() : outer_active_(g_active) { g_active = false; }
UncountedScope::~UncountedScope() { g_active = outer_active_; }

bool CountsMalloc() {
#if defined(SNAKE_HAVE_ASAN)
  return false;
#else
  return true;
#endif
}

}  // namespace snake::testing
