// The branch-free row helpers of LDT (src/ldt/small_sort.hpp) against the standard library:
// the candidate graph's rows, and with them every mesh, depend on these being exact.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "ldt/small_sort.hpp"

namespace {

using tessera::detail::count_less;
using tessera::detail::kRankSortMax;
using tessera::detail::sort_distinct_ids;

/// n distinct ids below `range` (< 2^31), in random order.
std::vector<std::uint32_t> distinct_ids(std::mt19937& rng, std::size_t n, std::uint32_t range) {
  std::vector<std::uint32_t> v;
  while (v.size() < n) {
    const std::uint32_t x = static_cast<std::uint32_t>(rng() % range);
    if (std::find(v.begin(), v.end(), x) == v.end()) v.push_back(x);
  }
  return v;
}

TEST(SmallSort, RankSortEqualsStdSort) {
  std::mt19937 rng(20261215);  // fixed seed
  std::vector<std::uint32_t> tmp(kRankSortMax);
  // Every length up to past the rank-sort limit (the std::sort fallback), small and large ids
  // (incl. the largest allowed, 2^31 − 2, next to the padding value 2^31 − 1).
  for (std::size_t n = 0; n <= kRankSortMax + 8; ++n) {
    for (int trial = 0; trial < 40; ++trial) {
      const std::uint32_t range = trial % 3 == 0 ? static_cast<std::uint32_t>(n + 3) : 0x7fffffffu;
      std::vector<std::uint32_t> v = distinct_ids(rng, n, range);
      if (trial % 5 == 1 && n > 0) v[rng() % n] = 0x7ffffffeu;
      std::sort(v.begin(), v.end());
      v.erase(std::unique(v.begin(), v.end()), v.end());
      std::shuffle(v.begin(), v.end(), rng);
      std::vector<std::uint32_t> want = v;
      std::sort(want.begin(), want.end());
      sort_distinct_ids(v.data(), v.size(), tmp.data());
      ASSERT_EQ(v, want) << "n = " << v.size() << ", trial " << trial;
    }
  }
}

TEST(SmallSort, CountLessEqualsLowerBound) {
  std::mt19937 rng(7);  // fixed seed
  for (std::size_t n = 0; n <= 70; ++n) {
    std::vector<std::uint32_t> row = distinct_ids(rng, n, 200);
    std::sort(row.begin(), row.end());
    for (std::uint32_t x = 0; x < 202; ++x) {
      const auto want = static_cast<std::size_t>(std::lower_bound(row.begin(), row.end(), x) - row.begin());
      ASSERT_EQ(count_less(row.data(), row.size(), x), want) << "n = " << n << ", x = " << x;
    }
  }
  // Unsorted rows too: the count does not depend on the order.
  const std::vector<std::uint32_t> mixed = {9, 1, 7, 3, 5, 0x7ffffffeu, 2};
  EXPECT_EQ(count_less(mixed.data(), mixed.size(), 6), 4u);
  EXPECT_EQ(count_less(mixed.data(), mixed.size(), 0x7fffffffu), 7u);
  EXPECT_EQ(count_less(mixed.data(), mixed.size(), 0), 0u);
}

}  // namespace
