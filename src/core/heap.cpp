#include "tessera/core/heap.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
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

}  // namespace tessera
