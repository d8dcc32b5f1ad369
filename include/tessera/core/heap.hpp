#pragma once
// Process-wide heap settings for large reconstructions (opt-in: a library does not change
// the allocator behind its caller's back; `tessera reconstruct` and bench/ldt call it).

namespace tessera {

/// Sets glibc's malloc so that the pipeline's stages neither keep freed large arrays
/// resident nor hand small ones back only to fault them in again:
///  - blocks of 16 MB or more are always mapped on their own, so freeing one returns its
///    pages at once (glibc otherwise raises its mmap threshold each time such a block is
///    freed, up to 32 MB, and later ones stay resident in the heap once freed: at 1M points
///    the peak RSS was 293 MiB instead of 251);
///  - up to 16 MB free at the top of the heap stay there (fixing the mmap threshold also
///    fixes the trim threshold at 128 KB, and then every stage re-faulted the pages the one
///    before had freed: page faults cost microseconds on virtual machines, and on the
///    36k-point bunny they were a third of the run).
/// Returns false where there is nothing to set (not glibc). Safe to call more than once;
/// call it before the first large allocation.
bool tune_heap_for_large_clouds() noexcept;

/// Restarts the running program (Linux, glibc ≥ 2.35) with glibc's malloc tunable
/// glibc.malloc.hugetlb=1, which backs the heap and large blocks with transparent huge
/// pages, and returns only when it did not: GLIBC_TUNABLES already set (by the user, or by
/// the restart itself), transparent huge pages not in "madvise" mode (with "always" the
/// kernel uses them anyway, with "never" not at all), running under valgrind, or exec
/// failed. Tunables are read only at program start, hence the restart. Why: page faults
/// cost microseconds on virtual machines, and huge pages need one per 2 MB instead of one
/// per 4 KB; on the 1M-point torus the CLI made 115k faults instead of 35-49k, 6.9 s of CPU
/// instead of 5.8 (peak RSS +1-2 MB). For programs only (`tessera`, bench_ldt); argv as main
/// got it. Set GLIBC_TUNABLES (e.g. to an empty string) to opt out.
void restart_with_huge_page_heap(char** argv) noexcept;

}  // namespace tessera
