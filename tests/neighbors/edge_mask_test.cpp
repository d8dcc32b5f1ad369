// symmetric_edge_mask() against a brute-force mutual / one-sided kNN membership: rows sorted
// by (squared distance, index) over all other points, on clouds with many exact distance
// ties (integer lattice points, duplicates) and on a random slab; with and without the
// points (distance test vs row lookup), prefixes k < graph.k, 1 and 3 threads.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <utility>
#include <vector>

#include "tessera/neighbors/graph.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

// Each point's `k` nearest other points by (knn_dist_sq, index), by exhaustive search.
std::vector<std::vector<std::uint32_t>> brute_rows(const Eigen::Matrix3Xd& pts, std::size_t k) {
  const auto n = static_cast<std::size_t>(pts.cols());
  std::vector<std::vector<std::uint32_t>> rows(n);
  std::vector<std::pair<double, std::uint32_t>> all;
  for (std::size_t i = 0; i < n; ++i) {
    all.clear();
    for (std::size_t j = 0; j < n; ++j) {
      if (j != i) all.emplace_back(knn_dist_sq(pts.col(static_cast<Eigen::Index>(i)).data(), pts.col(static_cast<Eigen::Index>(j)).data()),
                                   static_cast<std::uint32_t>(j));
    }
    std::sort(all.begin(), all.end());
    for (std::size_t t = 0; t < k; ++t) rows[i].push_back(all[t].second);
  }
  return rows;
}

bool bit_of(const std::vector<std::uint64_t>& bits, std::size_t b) { return (bits[b >> 6] >> (b & 63)) & 1u; }

void check_cloud(const Eigen::Matrix3Xd& pts, std::size_t graph_k) {
  const KnnIndex index(pts);
  const KnnGraph g = knn_graph(index, {.k = graph_k, .threads = 2});
  const auto brute = brute_rows(pts, graph_k);
  const std::size_t n = g.size();
  ASSERT_EQ(n, brute.size());
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t t = 0; t < graph_k; ++t) ASSERT_EQ(g.indices[i * g.k + t], brute[i][t]) << "row " << i;
  }
  for (std::size_t k : {std::size_t{1}, std::size_t{4}, std::size_t{7}, graph_k}) {
    auto member = [&](std::uint32_t row, std::uint32_t p) {
      return std::find(brute[row].begin(), brute[row].begin() + static_cast<std::ptrdiff_t>(k), p) !=
             brute[row].begin() + static_cast<std::ptrdiff_t>(k);
    };
    std::size_t one_sided = 0, mutual = 0;
    for (int threads : {1, 3}) {
      const auto by_rows = symmetric_edge_mask(g, {.threads = threads, .k = k, .one_sided = true});
      const auto by_dist = symmetric_edge_mask(g, {.threads = threads, .k = k, .positions = &pts, .one_sided = true});
      const auto emit_only = symmetric_edge_mask(g, {.threads = threads, .k = k, .positions = &pts});
      ASSERT_EQ(by_dist.k, k);
      EXPECT_TRUE(emit_only.one_sided.empty());
      for (std::size_t s = 0; s < n; ++s) {
        const std::uint32_t i = g.order.size() == n ? g.order[s] : static_cast<std::uint32_t>(s);
        for (std::size_t t = 0; t < k; ++t) {
          const std::uint32_t j = brute[i][t];
          const bool both = member(j, i);
          const bool emit = j > i || !both;
          const std::size_t b = s * k + t;
          ASSERT_EQ(bit_of(by_dist.emit, b), emit) << "k " << k << " row " << i << " entry " << j;
          ASSERT_EQ(bit_of(by_dist.one_sided, b), !both) << "k " << k << " row " << i << " entry " << j;
          ASSERT_EQ(bit_of(emit_only.emit, b), emit) << "k " << k << " row " << i << " entry " << j;
          if (threads == 1) {
            one_sided += both ? 0 : 1;
            mutual += both ? 1 : 0;
          }
        }
      }
      EXPECT_EQ(by_dist.emit, by_rows.emit);
      EXPECT_EQ(by_dist.one_sided, by_rows.one_sided);
    }
    // Both kinds of pair occur, so neither branch of the test goes unchecked.
    EXPECT_GT(one_sided, 0u) << "k " << k;
    EXPECT_GT(mutual, 0u) << "k " << k;
  }
}

// Integer lattice points (exact double distances, so exact ties at most ranks, the k-th
// included) with repeats, so some points have duplicates at distance 0. Seed 61.
TEST(SymmetricEdgeMask, MatchesBruteForceOnLatticeTies) {
  std::mt19937_64 rng(61);
  std::uniform_int_distribution<int> xy(0, 11), z(0, 2);
  Eigen::Matrix3Xd pts(3, 500);
  for (Eigen::Index j = 0; j < pts.cols(); ++j) pts.col(j) = Eigen::Vector3d(xy(rng), xy(rng), z(rng));
  check_cloud(pts, 12);
}

// A random slab (distinct distances) with one duplicate pair. Seed 62.
TEST(SymmetricEdgeMask, MatchesBruteForceOnRandomSlab) {
  std::mt19937_64 rng(62);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd pts(3, 1200);
  for (Eigen::Index j = 0; j < pts.cols(); ++j) pts.col(j) = Eigen::Vector3d(u(rng), u(rng), 0.1 * u(rng));
  pts.col(9) = pts.col(10);
  check_cloud(pts, 15);
}

}  // namespace
}  // namespace tessera
