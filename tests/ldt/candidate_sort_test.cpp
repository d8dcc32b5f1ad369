// sort_candidate_row (the candidate rows' sort) against std::sort on distinct ids.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "ldt/candidate_sort.hpp"

namespace tessera {
namespace {

TEST(CandidateSort, EqualsStdSortSeed21) {
  std::mt19937 rng(21);
  std::vector<std::uint32_t> tmp(detail::kRankSortMax);
  for (std::size_t n = 0; n <= 2 * detail::kRankSortMax; ++n) {
    for (int trial = 0; trial < 50; ++trial) {
      // Distinct ids, some near 0 and some near the top of the allowed range (< 2^31).
      std::vector<std::uint32_t> ids;
      while (ids.size() < n) {
        const std::uint32_t id = trial % 2 == 0 ? rng() % (4 * n + 1) : 0x7fffffffu - rng() % (4 * n + 1);
        if (std::find(ids.begin(), ids.end(), id) == ids.end()) ids.push_back(id);
      }
      std::vector<std::uint32_t> want = ids;
      std::sort(want.begin(), want.end());
      detail::sort_candidate_row(ids.data(), ids.size(), tmp.data());
      ASSERT_EQ(ids, want) << "n " << n << " trial " << trial;
    }
  }
}

}  // namespace
}  // namespace tessera
