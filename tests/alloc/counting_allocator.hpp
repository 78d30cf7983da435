#pragma once
// A counting global allocator for the allocation tests (tests/alloc/).
//
// INCLUDE THIS HEADER FROM EXACTLY ONE .cpp PER EXECUTABLE. It *defines* (does not just
// declare) the replacement global operator new / delete and, on glibc, malloc and friends;
// the language forbids those replacements to be inline, so a second including translation
// unit in the same program is a duplicate-symbol link error. tests/CMakeLists.txt builds
// every tests/alloc/*.cpp as its own executable for that reason.
//
// What is counted, once per allocation event (never twice: the replacements forward to the
// C library's own allocator entry points, not to each other):
//   - every replaceable global operator new of C++17/20: plain, [], nothrow, [] nothrow,
//     std::align_val_t, [] align_val_t, and their nothrow forms (std::vector, std::string,
//     std::function, make_unique, ...);
//   - on glibc (kCountsMalloc): malloc, calloc, realloc, posix_memalign, aligned_alloc,
//     memalign. Eigen's dynamic-size matrices allocate with std::malloc (aligned_malloc),
//     not with operator new, so this is what catches an Eigen::VectorXd temporary. The
//     interposition is process-wide: it also sees allocations made inside the compiled
//     sidestep library, libstdc++ and glibc itself, which a per-translation-unit check such
//     as Eigen's EIGEN_RUNTIME_NO_MALLOC (an eigen_assert, inert under NDEBUG, and only in
//     the translation units that define the macro) cannot.
// Frees and deletes are counted separately.
//
// Usage:
//   sidestep::alloc_testing::AllocationGuard guard;
//   controller.step(...);
//   EXPECT_EQ(guard.allocations(), 0u);
// A guard reports what happened on any thread between its construction and the call (the
// counters are process-wide atomics), so keep the measured region single-threaded.
//
// Finding the culprit: run the test binary with SIDESTEP_ALLOC_ABORT=1 in the environment
// (e.g. under gdb) and the first allocation made while any AllocationGuard is alive calls
// std::abort(), so the debugger's backtrace shows the allocating line.
//
// Not for use with AddressSanitizer or another malloc replacement (tcmalloc, jemalloc):
// under ASan only operator new is counted (kCountsMalloc is false).

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <new>
// Clang's <mm_malloc.h>, which Eigen reaches through the SSE intrinsics headers, declares
// posix_memalign again without an exception specification. Clang accepts that after glibc's
// (noexcept) declaration, both in system headers, but not after this header's definition
// below: it is included first wherever it exists.
#if defined(__has_include)
#if __has_include(<mm_malloc.h>)
#include <mm_malloc.h>
#endif
#endif

#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(SIDESTEP_ALLOC_NO_MALLOC)
#define SIDESTEP_ALLOC_COUNTS_MALLOC 1
#else
#define SIDESTEP_ALLOC_COUNTS_MALLOC 0
#endif

#if SIDESTEP_ALLOC_COUNTS_MALLOC
// glibc's own allocator entry points (exported by libc.so.6 since GLIBC_2.2.5). Calling
// them, rather than malloc, lets the replacements below forward without recursing.
extern "C" {
void* __libc_malloc(std::size_t size) noexcept;
void* __libc_calloc(std::size_t count, std::size_t size) noexcept;
void* __libc_realloc(void* pointer, std::size_t size) noexcept;
void* __libc_memalign(std::size_t alignment, std::size_t size) noexcept;
void __libc_free(void* pointer) noexcept;
}
#endif

namespace sidestep::alloc_testing {

/// True when malloc-family calls (and so Eigen's dynamic allocations) are counted too.
inline constexpr bool kCountsMalloc = SIDESTEP_ALLOC_COUNTS_MALLOC != 0;

namespace detail {

struct Counters {
  std::atomic<std::uint64_t> allocations{0};    // every allocation event (new or malloc family)
  std::atomic<std::uint64_t> operator_news{0};  // of which through a global operator new
  std::atomic<std::uint64_t> deallocations{0};  // every non-null delete / free
  std::atomic<std::uint64_t> bytes{0};          // bytes requested by those allocations
  std::atomic<std::uint64_t> last_size{0};      // size of the latest allocation (bytes)
  std::atomic<int> guards_alive{0};             // AllocationGuards in scope
  std::atomic<bool> abort_in_guard{false};      // SIDESTEP_ALLOC_ABORT was set
};

// Constant-initialised (std::atomic's constexpr constructors), so it is usable by
// allocations made before main and during static initialisation of other objects.
inline constinit Counters counters{};

inline void record_allocation(std::size_t size) noexcept {
  counters.allocations.fetch_add(1, std::memory_order_relaxed);
  counters.bytes.fetch_add(size, std::memory_order_relaxed);
  counters.last_size.store(size, std::memory_order_relaxed);
  if (counters.abort_in_guard.load(std::memory_order_relaxed) &&
      counters.guards_alive.load(std::memory_order_relaxed) > 0) {
    std::abort();  // SIDESTEP_ALLOC_ABORT: stop at the allocating call (see the header)
  }
}

inline void record_deallocation(const void* pointer) noexcept {
  if (pointer != nullptr) counters.deallocations.fetch_add(1, std::memory_order_relaxed);
}

inline void* raw_malloc(std::size_t size) noexcept {
#if SIDESTEP_ALLOC_COUNTS_MALLOC
  return __libc_malloc(size);
#else
  return std::malloc(size);
#endif
}

inline void* raw_aligned(std::size_t alignment, std::size_t size) noexcept {
#if SIDESTEP_ALLOC_COUNTS_MALLOC
  return __libc_memalign(alignment, size);
#else
  // std::aligned_alloc wants a size that is a multiple of the alignment.
  const std::size_t rounded = (size + alignment - 1) / alignment * alignment;
  return std::aligned_alloc(alignment, rounded == 0 ? alignment : rounded);
#endif
}

inline void raw_free(void* pointer) noexcept {
#if SIDESTEP_ALLOC_COUNTS_MALLOC
  __libc_free(pointer);
#else
  std::free(pointer);
#endif
}

// One attempt: the C allocator, counted on success.
inline void* try_allocate(std::size_t size, std::size_t alignment) noexcept {
  void* pointer = alignment > alignof(std::max_align_t) ? raw_aligned(alignment, size)
                                                        : raw_malloc(size);
  if (pointer != nullptr) {
    counters.operator_news.fetch_add(1, std::memory_order_relaxed);
    record_allocation(size);
  }
  return pointer;
}

// [new.delete.single]: retry after the new-handler, throw std::bad_alloc without one.
inline void* operator_new_impl(std::size_t size, std::size_t alignment) {
  if (size == 0) size = 1;
  for (;;) {
    if (void* pointer = try_allocate(size, alignment)) return pointer;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}

// The nothrow forms: as above, but nullptr where that would throw (no exception is made, so
// a failed request allocates nothing).
inline void* operator_new_nothrow_impl(std::size_t size, std::size_t alignment) noexcept {
  if (size == 0) size = 1;
  for (;;) {
    if (void* pointer = try_allocate(size, alignment)) return pointer;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) return nullptr;
    try {
      handler();
    } catch (...) {
      return nullptr;
    }
  }
}

inline void operator_delete_impl(void* pointer) noexcept {
  record_deallocation(pointer);
  raw_free(pointer);
}

}  // namespace detail

/// Allocation events since the start of the process (monotonic).
inline std::uint64_t allocation_count() noexcept {
  return detail::counters.allocations.load(std::memory_order_relaxed);
}
/// Of those, the ones made through a global operator new.
inline std::uint64_t operator_new_count() noexcept {
  return detail::counters.operator_news.load(std::memory_order_relaxed);
}
/// Non-null deletes and frees since the start of the process (monotonic).
inline std::uint64_t deallocation_count() noexcept {
  return detail::counters.deallocations.load(std::memory_order_relaxed);
}
/// Bytes requested by all allocations since the start of the process.
inline std::uint64_t allocated_bytes() noexcept {
  return detail::counters.bytes.load(std::memory_order_relaxed);
}

/// RAII scope: counts what is allocated and freed between its construction and a query.
/// Allocation-free itself; guards may nest.
class AllocationGuard {
 public:
  AllocationGuard() noexcept
      : allocations_(allocation_count()),
        operator_news_(operator_new_count()),
        deallocations_(deallocation_count()),
        bytes_(allocated_bytes()) {
    // getenv does not allocate; read every time so a test can set it before a guard.
    detail::counters.abort_in_guard.store(std::getenv("SIDESTEP_ALLOC_ABORT") != nullptr,
                                          std::memory_order_relaxed);
    detail::counters.guards_alive.fetch_add(1, std::memory_order_relaxed);
  }
  ~AllocationGuard() { detail::counters.guards_alive.fetch_sub(1, std::memory_order_relaxed); }
  AllocationGuard(const AllocationGuard&) = delete;
  AllocationGuard& operator=(const AllocationGuard&) = delete;

  /// Allocation events (operator new and, with kCountsMalloc, the malloc family) so far.
  std::uint64_t allocations() const noexcept { return allocation_count() - allocations_; }
  /// Of those, through a global operator new.
  std::uint64_t operator_news() const noexcept { return operator_new_count() - operator_news_; }
  /// Non-null deletes and frees so far.
  std::uint64_t deallocations() const noexcept { return deallocation_count() - deallocations_; }
  /// Bytes requested so far.
  std::uint64_t bytes() const noexcept { return allocated_bytes() - bytes_; }
  /// Size of the latest allocation in the process (bytes); meaningful when allocations() > 0.
  static std::uint64_t last_size() noexcept {
    return detail::counters.last_size.load(std::memory_order_relaxed);
  }

 private:
  std::uint64_t allocations_;
  std::uint64_t operator_news_;
  std::uint64_t deallocations_;
  std::uint64_t bytes_;
};

/// Runs f() and returns the allocation events it made.
template <class F>
std::uint64_t count_allocations(F&& f) {
  const AllocationGuard guard;
  static_cast<F&&>(f)();
  return guard.allocations();
}

}  // namespace sidestep::alloc_testing

// ---- the replacements (one definition per program: see the top of this file) ----

void* operator new(std::size_t size) {
  return sidestep::alloc_testing::detail::operator_new_impl(size, 0);
}
void* operator new[](std::size_t size) {
  return sidestep::alloc_testing::detail::operator_new_impl(size, 0);
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  return sidestep::alloc_testing::detail::operator_new_nothrow_impl(size, 0);
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  return sidestep::alloc_testing::detail::operator_new_nothrow_impl(size, 0);
}
void* operator new(std::size_t size, std::align_val_t alignment) {
  return sidestep::alloc_testing::detail::operator_new_impl(size,
                                                            static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return sidestep::alloc_testing::detail::operator_new_impl(size,
                                                            static_cast<std::size_t>(alignment));
}
void* operator new(std::size_t size, std::align_val_t alignment, const std::nothrow_t&) noexcept {
  return sidestep::alloc_testing::detail::operator_new_nothrow_impl(
      size, static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment,
                     const std::nothrow_t&) noexcept {
  return sidestep::alloc_testing::detail::operator_new_nothrow_impl(
      size, static_cast<std::size_t>(alignment));
}

void operator delete(void* pointer) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete(void* pointer, std::size_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer, std::size_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete(void* pointer, const std::nothrow_t&) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer, const std::nothrow_t&) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete(void* pointer, std::align_val_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer, std::align_val_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete(void* pointer, std::size_t, std::align_val_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer, std::size_t, std::align_val_t) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete(void* pointer, std::align_val_t, const std::nothrow_t&) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}
void operator delete[](void* pointer, std::align_val_t, const std::nothrow_t&) noexcept {
  sidestep::alloc_testing::detail::operator_delete_impl(pointer);
}

#if SIDESTEP_ALLOC_COUNTS_MALLOC
// The C allocator, interposed for the whole process (the executable's definitions take
// precedence over libc.so's for every shared library too). memalign is declared here, since
// only <malloc.h> declares it.
extern "C" {
void* memalign(std::size_t alignment, std::size_t size) noexcept;

void* malloc(std::size_t size) noexcept {
  void* pointer = __libc_malloc(size);
  if (pointer != nullptr) sidestep::alloc_testing::detail::record_allocation(size);
  return pointer;
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  void* pointer = __libc_calloc(count, size);
  if (pointer != nullptr) sidestep::alloc_testing::detail::record_allocation(count * size);
  return pointer;
}
// A realloc may move the block, so every one counts as an allocation (a shrink too).
void* realloc(void* pointer, std::size_t size) noexcept {
  void* result = __libc_realloc(pointer, size);
  if (result != nullptr) sidestep::alloc_testing::detail::record_allocation(size);
  return result;
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  void* pointer = __libc_memalign(alignment, size);
  if (pointer != nullptr) sidestep::alloc_testing::detail::record_allocation(size);
  return pointer;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  return memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
  // POSIX: a power of two that is a multiple of sizeof(void*).
  if (alignment % sizeof(void*) != 0 || (alignment & (alignment - 1)) != 0) return EINVAL;
  void* pointer = memalign(alignment, size);
  if (pointer == nullptr) return ENOMEM;
  *out = pointer;
  return 0;
}
void free(void* pointer) noexcept {
  sidestep::alloc_testing::detail::record_deallocation(pointer);
  __libc_free(pointer);
}
}
#endif
