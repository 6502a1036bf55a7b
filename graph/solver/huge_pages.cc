#include "graph/solver/huge_pages.h"

#include <cstdint>
#include <cstdlib>
#include <mutex>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__) || defined(__SANITIZE_MEMORY__)
#define OFSFUSE_SANITIZED_ALLOCATOR 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define OFSFUSE_SANITIZED_ALLOCATOR 1
#endif
#endif

namespace ofsfuse::solver {

void AdviseHugePages(const void* p, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr uintptr_t kHuge = uintptr_t{2} << 20;
  if (p == nullptr || bytes < 2 * kHuge) return;
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(p) + bytes) & ~(kHuge - 1);
  if (end <= begin) return;
  // Advice only: a failure (EINVAL without THP support) leaves the default pages.
  (void)madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#else
  (void)p;
  (void)bytes;
#endif
}

void ReserveHugePageHeap(size_t bytes) {
#if defined(__linux__) && defined(__GLIBC__) && defined(MADV_HUGEPAGE) && \
    !defined(OFSFUSE_SANITIZED_ALLOCATOR)
  static std::once_flag once;
  std::call_once(once, [bytes] {
    if (bytes == 0) return;
    constexpr size_t kThreshold = size_t{32} << 20, kChunk = kThreshold / 2;
    mallopt(M_MMAP_THRESHOLD, static_cast<int>(kThreshold));
    void* const start = sbrk(0);
    std::vector<void*> chunks;
    chunks.reserve(bytes / kChunk + 2);
    for (size_t got = 0; got <= bytes; got += kChunk) {
      void* p = std::malloc(kChunk);  // below the threshold: from the heap, untouched
      if (p == nullptr) break;
      chunks.push_back(p);
    }
    void* const end = sbrk(0);
    // All but the last one freed: they coalesce into one free chunk that the small allocations
    // are carved from, and the last one (never touched, so no RSS) keeps it off the heap's top,
    // where glibc would trim it back.
    for (size_t i = 0; i + 1 < chunks.size(); ++i) std::free(chunks[i]);
    if (start != reinterpret_cast<void*>(-1) && end > start) {
      AdviseHugePages(start, static_cast<size_t>(static_cast<char*>(end) -
                                                 static_cast<char*>(start)));
    }
  });
#else
  (void)bytes;
#endif
}

}  // namespace ofsfuse::solver
