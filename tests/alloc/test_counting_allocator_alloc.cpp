// The counting allocator itself (tests/alloc/counting_allocator.hpp): every replaced entry
// point counts exactly once, allocations made inside the standard library and glibc are
// seen, Eigen's dynamic-size allocations are seen, and code that does not allocate reads
// zero. Without these an allocation test could pass because the counter counts nothing.

#include "counting_allocator.hpp"  // the one translation unit of this executable that does

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <new>
#include <string>
#include <vector>

namespace sidestep::alloc_testing {
namespace {

// Stores a pointer where the optimiser must assume it is read, so that no allocation under
// test is elided as unused.
void* volatile g_sink = nullptr;
void escape(const void* pointer) { g_sink = const_cast<void*>(pointer); }

struct alignas(64) CacheLine {
  double values[8];
};

TEST(CountingAllocator, VectorPushBackInsideAGuardCounts) {
  std::vector<int> values;
  AllocationGuard guard;
  values.push_back(42);
  escape(values.data());
  EXPECT_GE(guard.allocations(), 1u);
  EXPECT_GE(guard.operator_news(), 1u);
  EXPECT_GE(guard.bytes(), sizeof(int));
}

TEST(CountingAllocator, EachOperatorNewOverloadCountsExactlyOnceAndEachDeleteOnce) {
  struct Case {
    const char* name;
    void* (*allocate)();
    void (*release)(void*);
  };
  const Case cases[] = {
      {"new", [] { return ::operator new(24); }, [](void* p) { ::operator delete(p); }},
      {"new[]", [] { return ::operator new[](24); }, [](void* p) { ::operator delete[](p); }},
      {"new nothrow", [] { return ::operator new(24, std::nothrow); },
       [](void* p) { ::operator delete(p, std::nothrow); }},
      {"new[] nothrow", [] { return ::operator new[](24, std::nothrow); },
       [](void* p) { ::operator delete[](p, std::nothrow); }},
      {"new sized delete", [] { return ::operator new(24); },
       [](void* p) { ::operator delete(p, std::size_t{24}); }},
      {"new[] sized delete", [] { return ::operator new[](24); },
       [](void* p) { ::operator delete[](p, std::size_t{24}); }},
      {"new align", [] { return ::operator new(24, std::align_val_t{64}); },
       [](void* p) { ::operator delete(p, std::align_val_t{64}); }},
      {"new[] align", [] { return ::operator new[](24, std::align_val_t{64}); },
       [](void* p) { ::operator delete[](p, std::align_val_t{64}); }},
      {"new align nothrow", [] { return ::operator new(24, std::align_val_t{64}, std::nothrow); },
       [](void* p) { ::operator delete(p, std::align_val_t{64}, std::nothrow); }},
      {"new[] align nothrow",
       [] { return ::operator new[](24, std::align_val_t{64}, std::nothrow); },
       [](void* p) { ::operator delete[](p, std::align_val_t{64}, std::nothrow); }},
      {"new align sized delete", [] { return ::operator new(24, std::align_val_t{64}); },
       [](void* p) { ::operator delete(p, std::size_t{24}, std::align_val_t{64}); }},
      {"new[] align sized delete", [] { return ::operator new[](24, std::align_val_t{64}); },
       [](void* p) { ::operator delete[](p, std::size_t{24}, std::align_val_t{64}); }},
  };
  for (const Case& c : cases) {
    AllocationGuard guard;
    void* pointer = c.allocate();
    escape(pointer);
    EXPECT_EQ(guard.allocations(), 1u) << c.name;
    EXPECT_EQ(guard.operator_news(), 1u) << c.name;
    EXPECT_EQ(guard.bytes(), 24u) << c.name;
    EXPECT_EQ(AllocationGuard::last_size(), 24u) << c.name;
    ASSERT_NE(pointer, nullptr) << c.name;
    c.release(pointer);
    EXPECT_EQ(guard.deallocations(), 1u) << c.name;
  }
}

TEST(CountingAllocator, OverAlignedNewExpressionsUseTheAlignedOverloadAndAreAligned) {
  AllocationGuard guard;
  auto one = std::make_unique<CacheLine>();
  auto many = std::make_unique<CacheLine[]>(3);
  escape(one.get());
  escape(many.get());
  EXPECT_EQ(guard.allocations(), 2u);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(one.get()) % 64, 0u);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(many.get()) % 64, 0u);
  one.reset();
  many.reset();
  EXPECT_EQ(guard.deallocations(), 2u);
}

TEST(CountingAllocator, ImpossibleRequestsFailAsTheStandardSaysAndCountNoBlock) {
  // volatile: keeps the compiler from warning about (or folding) the impossible size.
  volatile std::size_t huge = std::numeric_limits<std::size_t>::max() / 2;
  AllocationGuard guard;
  EXPECT_EQ(::operator new(huge, std::nothrow), nullptr);
  EXPECT_EQ(::operator new[](huge, std::align_val_t{64}, std::nothrow), nullptr);
  EXPECT_THROW(escape(::operator new(huge)), std::bad_alloc);
  const std::uint64_t during = guard.allocations();
  // The bad_alloc above is itself an exception object, which libstdc++ mallocs.
  EXPECT_LE(during, kCountsMalloc ? 1u : 0u);
  EXPECT_EQ(guard.operator_news(), 0u);
}

TEST(CountingAllocator, MallocFamilyCountsExactlyOnceEach) {
  if (!kCountsMalloc) GTEST_SKIP() << "malloc is not interposed on this platform";
  {
    AllocationGuard guard;
    void* p = std::malloc(40);
    escape(p);
    EXPECT_EQ(guard.allocations(), 1u);
    EXPECT_EQ(guard.operator_news(), 0u);
    p = std::realloc(p, 4000);
    escape(p);
    EXPECT_EQ(guard.allocations(), 2u);
    std::free(p);
    EXPECT_EQ(guard.deallocations(), 1u);
  }
  {
    AllocationGuard guard;
    void* p = std::calloc(5, 8);
    escape(p);
    EXPECT_EQ(guard.allocations(), 1u);
    EXPECT_EQ(guard.bytes(), 40u);
    std::free(p);
  }
  {
    AllocationGuard guard;
    void* p = std::aligned_alloc(64, 128);
    escape(p);
    EXPECT_EQ(guard.allocations(), 1u);
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % 64, 0u);
    std::free(p);
  }
  {
    AllocationGuard guard;
    void* p = nullptr;
    ASSERT_EQ(posix_memalign(&p, 32, 100), 0);
    escape(p);
    EXPECT_EQ(guard.allocations(), 1u);
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % 32, 0u);
    std::free(p);
    EXPECT_EQ(posix_memalign(&p, 3, 100), EINVAL);  // not a power of two: no allocation
    EXPECT_EQ(guard.allocations(), 1u);
  }
}

TEST(CountingAllocator, SeesAllocationsMadeInsideGlibcAndLibstdcxx) {
  if (!kCountsMalloc) GTEST_SKIP() << "malloc is not interposed on this platform";
  {
    AllocationGuard guard;
    char* copy = strdup("allocated inside libc.so");  // glibc's own internal malloc call
    escape(copy);
    EXPECT_EQ(guard.allocations(), 1u);
    std::free(copy);
  }
  {
    AllocationGuard guard;
    try {
      throw 7;  // __cxa_allocate_exception in libstdc++.so mallocs the exception object
    } catch (int) {
    }
    EXPECT_GE(guard.allocations(), 1u);
  }
}

TEST(CountingAllocator, SeesEigenDynamicSizeTemporariesButNotFixedSizeArithmetic) {
  if (!kCountsMalloc) GTEST_SKIP() << "Eigen mallocs; malloc is not interposed here";
  Eigen::VectorXd a = Eigen::VectorXd::LinSpaced(50, 0.0, 1.0);
  Eigen::VectorXd b = Eigen::VectorXd::Ones(50);
  Eigen::MatrixXd m = Eigen::MatrixXd::Identity(50, 50);
  {
    AllocationGuard guard;
    Eigen::VectorXd sum = a + b;  // a new dynamic vector: one allocation
    escape(sum.data());
    EXPECT_EQ(guard.allocations(), 1u);
    EXPECT_EQ(guard.operator_news(), 0u);  // Eigen does not use operator new for this
  }
  {
    AllocationGuard guard;
    b = m * a;  // a matrix product evaluates into a temporary unless noalias()
    escape(b.data());
    EXPECT_GE(guard.allocations(), 1u);
  }
  {
    AllocationGuard guard;
    b.noalias() = m * a;  // same size, no alias: in place
    a = b;                // same size: no reallocation
    a += 2.0 * b;
    escape(a.data());
    EXPECT_EQ(guard.allocations(), 0u);
  }
  {
    Eigen::Matrix<double, 8, 8> p = Eigen::Matrix<double, 8, 8>::Identity();
    const Eigen::Matrix<double, 8, 8> f = Eigen::Matrix<double, 8, 8>::Constant(0.1) + p;
    AllocationGuard guard;
    for (int i = 0; i < 10; ++i) p = f * p * f.transpose() + p;
    escape(p.data());
    EXPECT_EQ(guard.allocations(), 0u);
    EXPECT_TRUE(p.allFinite());
  }
}

TEST(CountingAllocator, NestedGuardsEachCountTheirOwnScope) {
  std::vector<std::string> words;
  AllocationGuard outer;
  words.reserve(4);
  const std::uint64_t before_inner = outer.allocations();
  EXPECT_EQ(before_inner, 1u);
  {
    AllocationGuard inner;
    words.emplace_back(100, 'x');  // no short-string optimisation for 100 characters
    escape(words.back().data());
    EXPECT_EQ(inner.allocations(), 1u);
  }
  EXPECT_EQ(outer.allocations(), 2u);
  EXPECT_EQ(count_allocations([] {}), 0u);
  EXPECT_EQ(count_allocations([] { escape(std::make_unique<int>(3).get()); }), 1u);
}

}  // namespace
}  // namespace sidestep::alloc_testing
