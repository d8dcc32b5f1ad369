#pragma once
// Private: branch-free helpers for the short rows of LDT (a few dozen entries per sample).
// Sorting and searching such rows with comparisons that branch on unpredictable data was a
// large share of the candidate and fan stages (perf: the insertion sorts and binary searches
// mispredicted about once per element); these do the same work without data-dependent
// branches. Results are exactly those of std::sort / std::lower_bound on the same input.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace tessera::detail {

/// Rows longer than this fall back to std::sort (the rank sort is quadratic).
constexpr std::size_t kRankSortMax = 64;

/// Number of entries of row[0, len) that are < x. Entries and x must be < 2^31 (sample ids
/// are: reconstruct_ldt refuses larger clouds), so signed lanes compare them correctly.
inline std::size_t count_less(const std::uint32_t* row, std::size_t len, std::uint32_t x) {
  std::size_t count = 0, i = 0;
#if defined(__SSE2__)
  const __m128i key = _mm_set1_epi32(static_cast<int>(x));
  __m128i acc = _mm_setzero_si128();
  for (; i + 4 <= len; i += 4) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(row + i));
    acc = _mm_sub_epi32(acc, _mm_cmplt_epi32(v, key));  // lanes: −1 where v < x
  }
  alignas(16) std::int32_t lanes[4];
  _mm_store_si128(reinterpret_cast<__m128i*>(lanes), acc);
  count = static_cast<std::size_t>(lanes[0] + lanes[1] + lanes[2] + lanes[3]);
#endif
  for (; i < len; ++i) count += row[i] < x ? 1 : 0;
  return count;
}

/// Sorts the pairwise distinct ids v[0, n) ascending (ids < 2^31), as std::sort would:
/// each entry goes straight to its rank (the number of entries below it), four ranks at a
/// time. `tmp` holds at least min(n, kRankSortMax) entries.
inline void sort_distinct_ids(std::uint32_t* v, std::size_t n, std::uint32_t* tmp) {
  if (n > kRankSortMax) {
    std::sort(v, v + n);
    return;
  }
#if defined(__SSE2__)
  // Padding lanes hold 2^31 − 1, above every id: they rank n and are not stored.
  alignas(16) std::int32_t a[kRankSortMax + 4];
  for (std::size_t i = 0; i < n; ++i) a[i] = static_cast<std::int32_t>(v[i]);
  for (std::size_t i = n; i < n + 4; ++i) a[i] = 0x7fffffff;
  alignas(16) std::int32_t rank[4];
  for (std::size_t i = 0; i < n; i += 4) {
    const __m128i vi = _mm_load_si128(reinterpret_cast<const __m128i*>(a + i));
    __m128i acc = _mm_setzero_si128();
    for (std::size_t j = 0; j < n; ++j) acc = _mm_sub_epi32(acc, _mm_cmpgt_epi32(vi, _mm_set1_epi32(a[j])));
    _mm_store_si128(reinterpret_cast<__m128i*>(rank), acc);
    for (std::size_t l = 0; l < 4 && i + l < n; ++l) tmp[rank[l]] = v[i + l];
  }
#else
  for (std::size_t i = 0; i < n; ++i) tmp[count_less(v, n, v[i])] = v[i];
#endif
  std::copy(tmp, tmp + n, v);
}

}  // namespace tessera::detail
