// Transparent huge pages for the solvers' large arrays (H, L, the scatter map, the sparse
// inverse). The machine's THP mode is "madvise": a fresh anonymous allocation is faulted in 4 KB
// at a time, and on the 1-hour log those first touches (~290 k page faults for ~1.1 GB) were a
// sixth of the CPU of `ofsfuse smooth` (bench/README.md). Advising a large, not yet touched
// array with MADV_HUGEPAGE lets the kernel fault it in 2 MB at a time. Values and results do
// not depend on it (memory layout only); a no-op off Linux, for small arrays, or when the
// kernel refuses.
#pragma once

#include <cstddef>

namespace ofsfuse::solver {

// Advises the 2 MB-aligned interior of [p, p + bytes) (nothing below 4 MB).
void AdviseHugePages(const void* p, size_t bytes);

// For a process about to build a large problem (`ofsfuse smooth` on a long log): the small
// objects of the store (a cost function, a factor, a deque node per reading: millions of
// allocations of 30-200 B) come from glibc's main heap, which grows by brk and is faulted in 4 KB
// at a time. This grows that heap once by `bytes` of address space (in chunks below the mmap
// threshold, then freed: nothing is touched, RSS does not change), advises it for huge pages,
// and keeps it off the heap's top (so glibc does not trim it); the mmap threshold is fixed at
// 32 MB, glibc's own ceiling, so arrays below it reuse the heap as with the dynamic threshold. What glibc's
// GLIBC_TUNABLES=glibc.malloc.hugetlb=1 does, without an environment variable. Once per process;
// a no-op without glibc, under a sanitizer's allocator, or when bytes is 0.
void ReserveHugePageHeap(size_t bytes);

template <class T>
void AdviseHugePagesFor(const T* p, size_t count) {
  AdviseHugePages(p, count * sizeof(T));
}

}  // namespace ofsfuse::solver
