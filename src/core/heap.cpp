#include "tessera/core/heap.hpp"

#include <cstdio>
#include <cstdlib>
#include <cstring>

#if defined(__GLIBC__)
#include <malloc.h>
#endif
#if defined(__linux__)
#include <unistd.h>
#endif

namespace tessera {

bool tune_heap_for_large_clouds() noexcept {
#if defined(__GLIBC__)
  // 1, 4 and 16 MB mmap thresholds measured the same peak; the larger, the fewer maps and
  // page faults. Trim thresholds of 4 / 16 / 32 MB: 2,000 / 860 / 920 page faults per bunny
  // run (3,600 at 128 KB); 1M uniform torus CLI: 244k page faults and 255 MiB peak at 128 KB,
  // 104k and 267-270 MiB at 16 MB.
  constexpr int kMapped = 16 << 20;
  const bool ok = mallopt(M_MMAP_THRESHOLD, kMapped) == 1;
  return mallopt(M_TRIM_THRESHOLD, kMapped) == 1 && ok;
#else
  return false;
#endif
}

void restart_with_huge_page_heap(char** argv) noexcept {
#if defined(__linux__) && defined(__GLIBC__) && __GLIBC_PREREQ(2, 35)
  if (argv == nullptr || argv[0] == nullptr || std::getenv("GLIBC_TUNABLES") != nullptr) return;
  // valgrind runs the program through its own preloaded core: an exec would leave it.
  if (const char* pre = std::getenv("LD_PRELOAD"); pre != nullptr && std::strstr(pre, "vgpreload") != nullptr) return;
  char mode[128] = {};
  if (std::FILE* f = std::fopen("/sys/kernel/mm/transparent_hugepage/enabled", "r")) {
    const std::size_t got = std::fread(mode, 1, sizeof(mode) - 1, f);
    mode[got] = '\0';
    std::fclose(f);
  }
  if (std::strstr(mode, "[madvise]") == nullptr) return;
  if (setenv("GLIBC_TUNABLES", "glibc.malloc.hugetlb=1", 0) != 0) return;
  execv("/proc/self/exe", argv);
  unsetenv("GLIBC_TUNABLES");  // exec failed: carry on as we are
#else
  (void)argv;
#endif
}

}  // namespace tessera
