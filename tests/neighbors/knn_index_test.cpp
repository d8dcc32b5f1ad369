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
  EXPECT_DOUBLE_EQ(g1.dist_sq[10 * 10], 0.0);
}

}  // namespace
}  // namespace tessera
