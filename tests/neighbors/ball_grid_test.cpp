// BallGrid (the LDT candidate balls) against brute force: the exact set of points with
// knn_dist_sq(query, q) ≤ r_sq, boundary points included, with the very same distances.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <utility>
#include <vector>

#include "neighbors/grid_knn_detail.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

using Hit = std::pair<std::uint32_t, double>;

std::vector<Hit> brute_ball(const Eigen::Matrix3Xd& pts, const double* q, double r_sq) {
  std::vector<Hit> out;
  for (Eigen::Index j = 0; j < pts.cols(); ++j) {
    const double d = knn_dist_sq(q, pts.col(j).data());
    if (d <= r_sq) out.emplace_back(static_cast<std::uint32_t>(j), d);
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Hit> grid_ball(const detail::BallGrid& grid, const double* q, double r_sq, detail::BallGrid::Hits& hits) {
  grid.ball(q, r_sq, hits);
  std::vector<Hit> out;
  for (std::size_t i = 0; i < hits.count; ++i) out.emplace_back(hits.ids[i], hits.d_sq[i]);
  std::sort(out.begin(), out.end());
  return out;
}

// Samples of a torus (a surface: the case the grid is built for), seed printed in the name.
Eigen::Matrix3Xd torus_points(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 6.283185307179586);
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index j = 0; j < p.cols(); ++j) {
    const double a = u(rng), b = u(rng);
    p.col(j) = Eigen::Vector3d((1.0 + 0.3 * std::cos(b)) * std::cos(a), (1.0 + 0.3 * std::cos(b)) * std::sin(a), 0.3 * std::sin(b));
  }
  return p;
}

TEST(BallGrid, EqualsBruteForceOnASurfaceSeed11) {
  const Eigen::Matrix3Xd pts = torus_points(20000, 11);
  const std::vector<std::uint32_t> order = spatial_order(pts);
  detail::BallGrid::Hits hits;
  // Cells much smaller than, about equal to and larger than the balls.
  for (double cell : {0.004, 0.02, 0.1}) {
    detail::BallGrid grid;
    ASSERT_TRUE(grid.build(pts, order, cell, 1e9, 2)) << cell;
    for (Eigen::Index j = 0; j < pts.cols(); j += 97) {
      for (double r_sq : {0.0, 1e-4, 4e-4, 3e-3}) {
        const double* q = pts.col(j).data();
        ASSERT_EQ(grid_ball(grid, q, r_sq, hits), brute_ball(pts, q, r_sq)) << "cell " << cell << " point " << j << " r_sq " << r_sq;
      }
    }
  }
}

TEST(BallGrid, BoundaryPointsAndDuplicatesAreIn) {
  // Integer coordinates: every squared distance is an exact integer, so points lie exactly
  // on the ball's boundary; each point appears twice (exact duplicates).
  Eigen::Matrix3Xd pts(3, 2 * 11 * 11 * 3);
  Eigen::Index at = 0;
  for (int z = 0; z < 3; ++z) {
    for (int y = 0; y < 11; ++y) {
      for (int x = 0; x < 11; ++x) {
        for (int copy = 0; copy < 2; ++copy) pts.col(at++) = Eigen::Vector3d(x, y, z);
      }
    }
  }
  detail::BallGrid::Hits hits;
  for (double cell : {0.5, 1.0, 2.5}) {
    detail::BallGrid grid;
    ASSERT_TRUE(grid.build(pts, {}, cell, 1e9, 1));
    for (Eigen::Index j = 0; j < pts.cols(); j += 7) {
      for (double r_sq : {0.0, 1.0, 2.0, 4.0, 5.0, 9.0}) {
        const double* q = pts.col(j).data();
        const auto got = grid_ball(grid, q, r_sq, hits);
        ASSERT_EQ(got, brute_ball(pts, q, r_sq)) << "cell " << cell << " point " << j << " r_sq " << r_sq;
        ASSERT_GE(got.size(), 2u);  // the query and its copy
      }
    }
  }
}

TEST(BallGrid, QueriesOffThePointsAndOutsideTheBox) {
  const Eigen::Matrix3Xd pts = torus_points(5000, 12);
  detail::BallGrid grid;
  ASSERT_TRUE(grid.build(pts, spatial_order(pts), 0.05, 1e9, 1));
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  detail::BallGrid::Hits hits;
  for (int t = 0; t < 300; ++t) {
    const Eigen::Vector3d q(u(rng), u(rng), 0.5 * u(rng));
    for (double r_sq : {0.01, 0.25, 9.0}) ASSERT_EQ(grid_ball(grid, q.data(), r_sq, hits), brute_ball(pts, q.data(), r_sq)) << t;
  }
}

TEST(BallGrid, DeclinesWhatItCannotServe) {
  const Eigen::Matrix3Xd pts = torus_points(1000, 14);
  detail::BallGrid grid;
  EXPECT_FALSE(grid.build(pts, {}, 0.0, 1e9, 1));
  EXPECT_FALSE(grid.build(pts, {}, std::numeric_limits<double>::infinity(), 1e9, 1));
  EXPECT_TRUE(grid.empty());
  // One far outlier stretches the box: the capped cells then hold most points together.
  Eigen::Matrix3Xd stretched = pts;
  stretched.col(0) = Eigen::Vector3d(1e6, 1e6, 1e6);
  EXPECT_FALSE(grid.build(stretched, {}, 0.05, 16.0, 1));
  EXPECT_TRUE(grid.empty());
  detail::BallGrid::Hits hits;
  grid.ball(pts.col(1).data(), 1.0, hits);  // an empty grid finds nothing
  EXPECT_EQ(hits.count, 0u);
  EXPECT_TRUE(grid.build(pts, {}, 0.05, 16.0, 1));
  EXPECT_FALSE(grid.empty());
}

}  // namespace
}  // namespace tessera
