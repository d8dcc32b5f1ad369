// The 16-bit candidate graph (candidate_graph.hpp) against the rows it was built from.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <set>
#include <vector>

#include "ldt/candidate_graph.hpp"

namespace tessera::detail {
namespace {

// Rows over 200k ids: mostly near ids (within ±40k, so some escape), a few anywhere, some
// empty; every id's row read back by at() and row(), every member found at its position,
// and non-members (near, far, just past the 16-bit range) not found.
TEST(CandidateGraph, FarEntriesReadAndFoundLikeNearOnes) {
  constexpr std::uint32_t n = 200000;
  std::mt19937 rng(7);
  std::vector<std::vector<std::uint32_t>> rows(n);
  std::size_t far = 0;
  for (std::uint32_t p = 0; p < n; p += 1 + rng() % 97) {
    std::set<std::uint32_t> row;
    const int count = static_cast<int>(rng() % 40);
    for (int k = 0; k < count; ++k) {
      const std::int64_t q = rng() % 8 == 0 ? std::int64_t(rng() % n) : std::int64_t(p) + std::int64_t(rng() % 80001) - 40000;
      if (q >= 0 && q < n && q != p) row.insert(static_cast<std::uint32_t>(q));
    }
    // The edges of the 16-bit range, both sides.
    for (std::int64_t d : {-32768, -32767, 32766, 32767}) {
      if (rng() % 2 && std::int64_t(p) + d >= 0 && std::int64_t(p) + d < n) row.insert(static_cast<std::uint32_t>(p + d));
    }
    rows[p].assign(row.begin(), row.end());
    for (std::uint32_t q : rows[p]) far += (std::int64_t(q) - std::int64_t(p) < -32767 || std::int64_t(q) - std::int64_t(p) > 32766);
  }
  const CandidateGraph g = CandidateGraph::from_rows(rows);
  ASSERT_EQ(g.size(), n);
  EXPECT_EQ(g.far.size(), far);
  EXPECT_GT(far, 1000u);
  std::size_t entries = 0;
  for (std::uint32_t p = 0; p < n; ++p) {
    ASSERT_EQ(g.row(p), rows[p]) << "row " << p;
    entries += rows[p].size();
    for (std::size_t j = 0; j < rows[p].size(); ++j) {
      ASSERT_EQ(g.at(p, g.offsets[p] + j), rows[p][j]);
      ASSERT_EQ(g.find(p, rows[p][j]), g.offsets[p] + j) << p << " -> " << rows[p][j];
    }
    const std::set<std::uint32_t> member(rows[p].begin(), rows[p].end());
    for (std::int64_t d : {-100000, -32768, -32767, -5, 1, 7, 32766, 32767, 32768, 150000}) {
      const std::int64_t q = std::int64_t(p) + d;
      if (q < 0 || q >= n || member.count(static_cast<std::uint32_t>(q))) continue;
      ASSERT_EQ(g.find(p, static_cast<std::uint32_t>(q)), CandidateGraph::kNotFound) << p << " -> " << q;
    }
  }
  EXPECT_EQ(g.entries(), entries);
}

TEST(CandidateGraph, EmptyGraphAndEmptyRows) {
  const CandidateGraph none;
  EXPECT_EQ(none.size(), 0u);
  EXPECT_EQ(none.entries(), 0u);
  const std::vector<std::vector<std::uint32_t>> rows = {{}, {0, 70000}, {}};
  const CandidateGraph g = CandidateGraph::from_rows(rows);
  EXPECT_EQ(g.find(0, 1), CandidateGraph::kNotFound);
  EXPECT_EQ(g.find(0, 60000), CandidateGraph::kNotFound);
  EXPECT_EQ(g.find(1, 0), g.offsets[1]);
  EXPECT_EQ(g.find(1, 70000), g.offsets[1] + 1);
  EXPECT_EQ(g.at(1, g.offsets[1] + 1), 70000u);
}

}  // namespace
}  // namespace tessera::detail
