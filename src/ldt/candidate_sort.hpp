#pragma once
// Private: the sort of a candidate row P_p (ldt.cpp step 2), eight ranks at a time where the
// CPU has AVX2. The row sort was about a fifth of building the rows after the ball search
// was fused with the Q test; the SSE2 rank sort of small_sort.hpp does four at a time.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "ldt/small_sort.hpp"

// Compiled for AVX2 and for baseline x86-64, the loader picks one (GCC function
// multiversioning; integer compares only, so both clones give the same result).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_ADDRESS__)
#define TESSERA_ROW_SORT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define TESSERA_ROW_SORT_CLONES
#endif

namespace tessera::detail {

/// Sorts the pairwise distinct ids v[0, n) ascending (ids < 2^31), as std::sort would:
/// each entry goes to its rank, the number of entries below it, counted eight lanes at a
/// time. `tmp` holds at least min(n, kRankSortMax) entries. Internal linkage: each includer
/// has its own copy (and its own clone resolver).
TESSERA_ROW_SORT_CLONES static void sort_candidate_row(std::uint32_t* v, std::size_t n, std::uint32_t* tmp) {
  if (n > kRankSortMax) {
    std::sort(v, v + n);
    return;
  }
  typedef std::int32_t V8i __attribute__((vector_size(32)));
  // Padding lanes hold 2^31 − 1, above every id: they rank n and are not stored.
  alignas(32) std::int32_t a[kRankSortMax + 8];
  for (std::size_t i = 0; i < n; ++i) a[i] = static_cast<std::int32_t>(v[i]);
  for (std::size_t i = n; i < n + 8; ++i) a[i] = 0x7fffffff;
  for (std::size_t i = 0; i < n; i += 8) {
    V8i vi;
    std::memcpy(&vi, a + i, sizeof vi);
    V8i acc = {};
    for (std::size_t j = 0; j < n; ++j) {
      const V8i b = V8i{} + a[j];
      acc -= (vi > b);  // lanes: −1 where a[j] < v[i + l]
    }
    alignas(32) std::int32_t rank[8];
    std::memcpy(rank, &acc, sizeof rank);
    for (std::size_t l = 0; l < 8 && i + l < n; ++l) tmp[rank[l]] = v[i + l];
  }
  std::copy(tmp, tmp + n, v);
}

}  // namespace tessera::detail
