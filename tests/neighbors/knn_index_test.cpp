#include "tessera/neighbors/knn_index.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

namespace tessera {
namespace {

Eigen::Matrix3Xd random_points(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index j = 0; j < p.cols(); ++j) p.col(j) = Eigen::Vector3d(u(rng), u(rng), u(rng));
  return p;
}

std::vector<double> brute_sorted_dist_sq(const Eigen::Matrix3Xd& pts, const Eigen::Vector3d& q) {
  std::vector<double> d;
  for (Eigen::Index j = 0; j < pts.cols(); ++j) d.push_back((pts.col(j) - q).squaredNorm());
  std::sort(d.begin(), d.end());
  return d;
}

TEST(KnnIndex, KnnDistancesMatchBruteForce) {
  const auto pts = random_points(2000, 7);
  KnnIndex index(pts);
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  const auto queries = random_points(50, 8);
  for (Eigen::Index q = 0; q < queries.cols(); ++q) {
    index.knn(queries.col(q), 17, idx, d2);
    const auto brute = brute_sorted_dist_sq(pts, queries.col(q));
    ASSERT_EQ(d2.size(), 17u);
    for (std::size_t i = 0; i < d2.size(); ++i) {
      EXPECT_DOUBLE_EQ(d2[i], brute[i]);
      EXPECT_DOUBLE_EQ((pts.col(idx[i]) - queries.col(q)).squaredNorm(), d2[i]);
    }
  }
}

TEST(KnnIndex, RadiusTakesUnsquaredRadius) {
  const auto pts = random_points(3000, 9);
  KnnIndex index(pts);
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  const Eigen::Vector3d q(0.1, -0.2, 0.3);
  const double r = 0.25;
  index.radius(q, r, idx, d2);
  const auto brute = brute_sorted_dist_sq(pts, q);
  const auto expected = static_cast<std::size_t>(std::count_if(brute.begin(), brute.end(), [&](double d) { return d <= r * r; }));
  EXPECT_EQ(idx.size(), expected);
  EXPECT_GT(expected, 10u);
  for (std::size_t i = 0; i < d2.size(); ++i) EXPECT_DOUBLE_EQ(d2[i], brute[i]);
}

TEST(KnnIndex, EmptyAndTinySets) {
  KnnIndex empty(Eigen::Matrix3Xd(3, 0));
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  empty.knn(Eigen::Vector3d::Zero(), 5, idx, d2);
  EXPECT_TRUE(idx.empty());
  EXPECT_EQ(knn_graph(empty).size(), 0u);
  KnnIndex one(Eigen::Matrix3Xd::Zero(3, 1));
  one.knn(Eigen::Vector3d::Ones(), 5, idx, d2);
  ASSERT_EQ(idx.size(), 1u);
  EXPECT_DOUBLE_EQ(d2[0], 3.0);
}

TEST(KnnGraph, ExcludesSelfAndIsThreadCountIndependent) {
  auto pts = random_points(5000, 11);
  pts.col(10) = pts.col(20);  // an exact duplicate
  KnnIndex index(pts);
  const auto g1 = knn_graph(index, {.k = 10, .threads = 1});
  const auto g2 = knn_graph(index, {.k = 10, .threads = 2});
  ASSERT_EQ(g1.size(), 5000u);
  EXPECT_EQ(g1.indices, g2.indices);
  EXPECT_EQ(g1.dist_sq, g2.dist_sq);
  for (std::size_t i = 0; i < g1.size(); ++i) {
    for (std::size_t j = 0; j < g1.k; ++j) EXPECT_NE(g1.indices[i * g1.k + j], i);
  }
  EXPECT_EQ(g1.indices[10 * 10], 20u);
  EXPECT_EQ(g1.dist_sq[10 * 10], 0.0f);
}

// Integer lattice points: almost every query has many neighbours tied at the k-th distance.
// The contract fixes the set too (lowest indices among ties), so indices compare exactly
// against a brute-force (distance, index) sort; the distances are computed like the tree does.
TEST(KnnIndex, TiesAtTheKthDistanceTakeTheLowestIndices) {
  std::mt19937_64 rng(21);  // seed 21: shuffled lattice
  std::vector<Eigen::Vector3d> lattice;
  for (int x = 0; x < 12; ++x)
    for (int y = 0; y < 12; ++y)
      for (int z = 0; z < 6; ++z) lattice.emplace_back(x, y, z);
  std::shuffle(lattice.begin(), lattice.end(), rng);
  Eigen::Matrix3Xd pts(3, static_cast<Eigen::Index>(lattice.size()));
  for (std::size_t i = 0; i < lattice.size(); ++i) pts.col(static_cast<Eigen::Index>(i)) = lattice[i];
  const KnnIndex index(pts);
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  for (Eigen::Index q = 0; q < pts.cols(); q += 7) {
    std::vector<std::pair<double, std::uint32_t>> brute;
    for (Eigen::Index j = 0; j < pts.cols(); ++j) {
      const Eigen::Vector3d d = pts.col(q) - pts.col(j);
      brute.emplace_back(d.x() * d.x() + d.y() * d.y() + d.z() * d.z(), static_cast<std::uint32_t>(j));
    }
    std::sort(brute.begin(), brute.end());
    for (std::size_t k : {std::size_t{7}, std::size_t{16}, std::size_t{27}}) {
      index.knn(pts.col(q), k, idx, d2);
      ASSERT_EQ(idx.size(), k);
      for (std::size_t t = 0; t < k; ++t) {
        ASSERT_EQ(idx[t], brute[t].second) << "query " << q << " k " << k << " rank " << t;
        ASSERT_EQ(d2[t], brute[t].first);
      }
    }
  }
  // Prefix property of the graph: rows of a wider graph extend the narrower ones.
  const auto g8 = knn_graph(index, {.k = 8, .threads = 2});
  const auto g20 = knn_graph(index, {.k = 20, .threads = 1});
  for (std::size_t i = 0; i < g8.size(); ++i)
    for (std::size_t t = 0; t < 8; ++t) ASSERT_EQ(g20.indices[i * 20 + t], g8.indices[i * 8 + t]);
}

TEST(KnnGraph, DuplicatesBeyondKKeepThePrefixProperty) {
  Eigen::Matrix3Xd pts = random_points(300, 31);  // seed 31
  for (Eigen::Index j = 0; j < 12; ++j) pts.col(40 + j) = pts.col(5);  // 13 coincident points
  const KnnIndex index(pts);
  const auto g4 = knn_graph(index, {.k = 4, .threads = 1});
  const auto g16 = knn_graph(index, {.k = 16, .threads = 2});
  for (std::size_t i = 0; i < g4.size(); ++i)
    for (std::size_t t = 0; t < 4; ++t) ASSERT_EQ(g16.indices[i * 16 + t], g4.indices[i * 4 + t]) << i;
  // Point 5's 12 duplicates come first, by index.
  for (std::size_t t = 0; t < 12; ++t) EXPECT_EQ(g16.indices[5 * 16 + t], 40u + t);
}

TEST(SpatialOrder, FreeFunctionMatchesTheIndexForAnyThreadCount) {
  const auto pts = random_points(100000, 41);  // seed 41; above the parallel-sort threshold
  const KnnIndex index(pts);
  EXPECT_EQ(spatial_order(pts, 1), index.spatial_order());
  EXPECT_EQ(spatial_order(pts, 2), index.spatial_order());
  EXPECT_EQ(spatial_order(pts), index.spatial_order());
  EXPECT_TRUE(spatial_order(Eigen::Matrix3Xd(3, 0)).empty());
}

// The grid path of knn_graph must give exactly the kd-tree's graph: on a surface (its
// intended case), a volume, a tie-heavy lattice with duplicates, and a cloud whose far
// outliers make a grid unbalanced (there the tree is used; same result anyway).
TEST(KnnGraph, GridPathEqualsKdTreePath) {
  std::mt19937_64 rng(51);  // seed 51
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::vector<std::pair<const char*, Eigen::Matrix3Xd>> clouds;
  {
    Eigen::Matrix3Xd torus(3, 30000);
    for (Eigen::Index j = 0; j < torus.cols(); ++j) {
      const double u = 6.283185307179586 * std::generate_canonical<double, 53>(rng);
      const double v = 6.283185307179586 * std::generate_canonical<double, 53>(rng);
      torus.col(j) = Eigen::Vector3d((1.0 + 0.3 * std::cos(v)) * std::cos(u), (1.0 + 0.3 * std::cos(v)) * std::sin(u),
                                     0.3 * std::sin(v));
    }
    clouds.emplace_back("torus", torus);
    Eigen::Matrix3Xd snapped = (torus * 40.0).array().round().matrix() / 40.0;  // many ties and duplicates
    clouds.emplace_back("snapped torus", snapped);
  }
  clouds.emplace_back("cube volume", random_points(20000, 52));
  {
    Eigen::Matrix3Xd outliers = random_points(5000, 53);
    for (Eigen::Index j = 0; j < 5; ++j) outliers.col(j * 1000) *= 1e6;
    clouds.emplace_back("far outliers", outliers);
    Eigen::Matrix3Xd plane(3, 4096);  // an axis-aligned lattice plane: every distance ties
    for (Eigen::Index j = 0; j < plane.cols(); ++j) plane.col(j) = Eigen::Vector3d(j % 64, j / 64, 0.0) * 0.5;
    clouds.emplace_back("lattice plane", plane);
  }
  for (const auto& [name, pts] : clouds) {
    const KnnIndex index(pts);
    for (std::size_t k : {std::size_t{1}, std::size_t{15}, std::size_t{40}}) {
      const auto grid = knn_graph(index, {.k = k, .threads = 2, .use_grid = true});
      const auto tree = knn_graph(index, {.k = k, .threads = 2, .use_grid = false});
      ASSERT_EQ(grid.k, tree.k);
      EXPECT_EQ(grid.indices, tree.indices) << name << " k " << k;
      EXPECT_EQ(grid.dist_sq, tree.dist_sq) << name << " k " << k;
      EXPECT_EQ(grid.order, tree.order);
    }
  }
}

}  // namespace
}  // namespace tessera
