// symmetric_edges and its mask against a brute-force set; the Morton order is a permutation; every kNN
// graph row matches brute force by distance.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "tessera/core/error.hpp"
#include "tessera/neighbors/graph.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

Eigen::Matrix3Xd cloud(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index j = 0; j < p.cols(); ++j) p.col(j) = Eigen::Vector3d(u(rng), u(rng), 0.1 * u(rng));
  return p;
}

TEST(SymmetricEdges, EachUndirectedPairExactlyOnce) {
  auto pts = cloud(3000, 21);
  pts.col(5) = pts.col(6);  // a duplicate
  const KnnIndex index(pts);
  const auto g = knn_graph(index, {.k = 8, .threads = 2});
  std::set<std::pair<std::uint32_t, std::uint32_t>> expected;
  for (std::uint32_t i = 0; i < g.size(); ++i) {
    for (std::size_t t = 0; t < g.k; ++t) {
      const std::uint32_t j = g.indices[i * g.k + t];
      expected.insert({std::min(i, j), std::max(i, j)});
    }
  }
  const auto e1 = symmetric_edges(g, {.threads = 1});
  const auto e2 = symmetric_edges(g, {.threads = 2});
  EXPECT_EQ(e1.u, e2.u);
  EXPECT_EQ(e1.v, e2.v);
  ASSERT_EQ(e1.size(), expected.size());
  std::set<std::pair<std::uint32_t, std::uint32_t>> got;
  for (std::size_t e = 0; e < e1.size(); ++e) {
    EXPECT_LT(e1.u[e], e1.v[e]);
    got.insert({e1.u[e], e1.v[e]});
  }
  EXPECT_EQ(got, expected);
  EXPECT_EQ(symmetric_edges(KnnGraph{}).size(), 0u);
  // Prefixes whose width is not a multiple of the four entries compared at once, so the wide
  // row test reads past the prefix (entries that must not count) and, on the last rows, would
  // read past the array (the plain walk is taken there).
  for (std::size_t k : {std::size_t{3}, std::size_t{5}, std::size_t{6}}) {
    std::set<std::pair<std::uint32_t, std::uint32_t>> want, have;
    for (std::uint32_t i = 0; i < g.size(); ++i) {
      for (std::size_t t = 0; t < k; ++t) {
        const std::uint32_t j = g.indices[i * g.k + t];
        want.insert({std::min(i, j), std::max(i, j)});
      }
    }
    for (int threads : {1, 2}) {
      const auto e = symmetric_edges(g, {.threads = threads, .k = k});
      ASSERT_EQ(e.size(), want.size()) << "k = " << k;
      have.clear();
      for (std::size_t a = 0; a < e.size(); ++a) have.insert({e.u[a], e.v[a]});
      EXPECT_EQ(have, want) << "k = " << k;
    }
  }
}

// A unit lattice jittered by ~1e-10: distances to the lattice neighbours differ in double
// but round to the same float, so membership cannot be read from equal stored distances.
// Checked against the rows themselves for the full width and for a prefix (k < graph.k).
TEST(SymmetricEdges, FloatTiesDoNotDecideMembership) {
  std::mt19937_64 rng(33);
  std::uniform_real_distribution<double> jitter(-1e-10, 1e-10);
  Eigen::Matrix3Xd pts(3, 20 * 20 * 4);
  for (Eigen::Index j = 0; j < pts.cols(); ++j) {
    pts.col(j) = Eigen::Vector3d(static_cast<double>(j % 20) + jitter(rng), static_cast<double>((j / 20) % 20) + jitter(rng),
                                 static_cast<double>(j / 400) + jitter(rng));
  }
  const KnnIndex index(pts);
  const auto g = knn_graph(index, {.k = 12, .threads = 2});
  std::size_t float_ties = 0;
  for (std::size_t i = 0; i < g.size(); ++i) float_ties += g.dist_sq[i * g.k + 3] == g.dist_sq[i * g.k + 4] ? 1 : 0;
  ASSERT_GT(float_ties, g.size() / 2);  // the case this test is about
  for (std::size_t k : {std::size_t{5}, std::size_t{12}}) {
    std::set<std::pair<std::uint32_t, std::uint32_t>> expected;
    for (std::uint32_t i = 0; i < g.size(); ++i) {
      for (std::size_t t = 0; t < k; ++t) {
        const std::uint32_t j = g.indices[i * g.k + t];
        expected.insert({std::min(i, j), std::max(i, j)});
      }
    }
    const auto e = symmetric_edges(g, {.threads = 2, .k = k});
    std::set<std::pair<std::uint32_t, std::uint32_t>> got;
    for (std::size_t t = 0; t < e.size(); ++t) got.insert({e.u[t], e.v[t]});
    EXPECT_EQ(got.size(), e.size()) << "k " << k << ": a pair emitted twice";
    EXPECT_EQ(got, expected) << "k " << k;
  }
}

// Membership re-evaluated from the points (double distances; the stored floats cleared)
// gives exactly the edges decided on the stored distances: on a random slab with a
// duplicate, and on a lattice jittered by ~1e-10 (float ties everywhere, exact double ties
// where the jitter cancels is unlikely but the row lookup covers it), full width and prefixes.
TEST(SymmetricEdges, PositionsGiveTheSameEdgesWithoutStoredDistances) {
  std::mt19937_64 rng(35);  // seed 35
  std::uniform_real_distribution<double> jitter(-1e-10, 1e-10);
  Eigen::Matrix3Xd lattice(3, 12 * 12 * 3);
  for (Eigen::Index j = 0; j < lattice.cols(); ++j) {
    lattice.col(j) = Eigen::Vector3d(static_cast<double>(j % 12) + jitter(rng), static_cast<double>((j / 12) % 12) + jitter(rng),
                                     static_cast<double>(j / 144) + jitter(rng));
  }
  auto slab = cloud(2500, 36);
  slab.col(7) = slab.col(8);  // a duplicate
  for (const Eigen::Matrix3Xd* pts : {&lattice, &slab}) {
    const KnnIndex index(*pts);
    const auto g = knn_graph(index, {.k = 12, .threads = 2});
    KnnGraph bare = g;
    bare.dist_sq.clear();
    for (std::size_t k : {std::size_t{0}, std::size_t{5}, std::size_t{12}}) {
      const auto want = symmetric_edges(g, {.threads = 1, .k = k});
      for (int threads : {1, 3}) {
        const auto got = symmetric_edges(bare, {.threads = threads, .k = k, .positions = pts});
        EXPECT_EQ(got.u, want.u) << k << " " << threads;
        EXPECT_EQ(got.v, want.v) << k << " " << threads;
      }
    }
  }
  const Eigen::Matrix3Xd wrong = slab.leftCols(10);
  const auto g = knn_graph(KnnIndex(slab), {.k = 4, .threads = 1});
  EXPECT_THROW(symmetric_edges(g, {.threads = 1, .k = 0, .positions = &wrong}), Error);
}

// The mask names exactly symmetric_edges' list, in its order, rows taken in graph.order (a
// random slab is not in Morton order, so that order is not the identity); a one-sided bit
// is set exactly where the neighbour's own first k entries miss the row's point. With a
// duplicate point and a prefix k < graph.k (seed 41), 1 and 3 threads.
TEST(SymmetricEdges, MaskListsTheEdgesAndTheOneSidedOnes) {
  auto pts = cloud(2500, 41);
  pts.col(3) = pts.col(4);  // a duplicate
  const KnnIndex index(pts);
  const auto g = knn_graph(index, {.k = 12, .threads = 2});
  ASSERT_EQ(g.order.size(), g.size());
  const std::size_t n = g.size();
  for (std::size_t k : {std::size_t{5}, std::size_t{7}, std::size_t{12}}) {
    const auto edges = symmetric_edges(g, {.threads = 1, .k = k});
    auto lists = [&](std::uint32_t row, std::uint32_t p) {
      for (std::size_t t = 0; t < k; ++t) {
        if (g.indices[row * g.k + t] == p) return true;
      }
      return false;
    };
    for (int threads : {1, 3}) {
      const auto mask = symmetric_edge_mask(g, {.threads = threads, .k = k, .one_sided = true});
      ASSERT_EQ(mask.k, k);
      std::size_t e = 0, one_sided = 0;
      for (std::size_t s = 0; s < n; ++s) {
        const std::uint32_t i = g.order[s];
        for (std::size_t t = 0; t < k; ++t) {
          const std::size_t bit = s * k + t;
          const std::uint32_t j = g.indices[i * g.k + t];
          const bool set = (mask.emit[bit >> 6] >> (bit & 63)) & 1u;
          const bool only = (mask.one_sided[bit >> 6] >> (bit & 63)) & 1u;
          if (!set) {
            EXPECT_FALSE(only);
            continue;
          }
          ASSERT_LT(e, edges.size());
          EXPECT_EQ(edges.u[e], std::min(i, j)) << "edge " << e;
          EXPECT_EQ(edges.v[e], std::max(i, j)) << "edge " << e;
          ++e;
          EXPECT_EQ(only, !lists(j, i)) << i << " " << j;
          one_sided += only ? 1 : 0;
        }
      }
      EXPECT_EQ(e, edges.size());
      EXPECT_GT(one_sided, 0u);
      EXPECT_TRUE(symmetric_edge_mask(g, {.threads = threads, .k = k}).one_sided.empty());
      EXPECT_EQ(symmetric_edge_mask(g, {.threads = threads, .k = k}).emit, mask.emit);
    }
  }
}

TEST(KnnIndex, SpatialOrderIsAPermutationAndGraphRowsMatchBruteForce) {
  const auto pts = cloud(1500, 5);
  const KnnIndex index(pts);
  auto order = index.spatial_order();
  ASSERT_EQ(order.size(), 1500u);
  std::vector<std::uint32_t> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (std::uint32_t i = 0; i < 1500; ++i) ASSERT_EQ(sorted[i], i);
  EXPECT_NE(order, sorted);  // a random cloud is not already in Morton order
  const auto g = knn_graph(index, {.k = 12, .threads = 2});
  EXPECT_EQ(g.order, order);
  for (Eigen::Index i = 0; i < pts.cols(); ++i) {
    std::vector<double> brute;
    for (Eigen::Index j = 0; j < pts.cols(); ++j)
      if (j != i) brute.push_back((pts.col(j) - pts.col(i)).squaredNorm());
    std::partial_sort(brute.begin(), brute.begin() + 12, brute.end());
    for (std::size_t t = 0; t < 12; ++t) {
      const auto row = static_cast<std::size_t>(i) * 12 + t;
      // Stored rounded to float (KnnGraph::dist_sq).
      ASSERT_EQ(g.dist_sq[row], static_cast<float>(brute[t]));
      ASSERT_EQ(static_cast<float>((pts.col(g.indices[row]) - pts.col(i)).squaredNorm()), g.dist_sq[row]);
    }
  }
}

TEST(KnnIndex, RadiusResultsAreCallerIndices) {
  const auto pts = cloud(2000, 9);
  const KnnIndex index(pts);
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  index.radius(pts.col(17), 0.2, idx, d2);
  ASSERT_FALSE(idx.empty());
  EXPECT_EQ(idx[0], 17u);
  for (std::size_t t = 0; t < idx.size(); ++t) EXPECT_DOUBLE_EQ((pts.col(idx[t]) - pts.col(17)).squaredNorm(), d2[t]);
}

}  // namespace
}  // namespace tessera
