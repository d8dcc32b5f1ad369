// BallGrid (the LDT candidate balls) against brute force: the exact set of points with
// knn_dist_sq(query, q) ≤ r_sq, boundary points included, with the very same distances.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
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

// The fused test's oracle: LDT's passes() arithmetic, h = n·(q − p) by Eigen's dot.
std::vector<Hit> brute_tested(const Eigen::Matrix3Xd& pts, const double* q, const Eigen::Vector3d& n, double r_sq,
                              std::size_t& in_ball) {
  std::vector<Hit> out;
  in_ball = 0;
  const Eigen::Vector3d p(q[0], q[1], q[2]);
  for (Eigen::Index j = 0; j < pts.cols(); ++j) {
    const double d = knn_dist_sq(q, pts.col(j).data());
    if (d > r_sq) continue;
    ++in_ball;
    const Eigen::Vector3d dq = pts.col(j) - p;
    const double h = n.dot(dq);
    double v = d;
    v += h * h;
    if (v <= r_sq) out.emplace_back(static_cast<std::uint32_t>(j), d);
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Hit> sorted_hits(const detail::BallGrid::Hits& hits) {
  std::vector<Hit> out;
  for (std::size_t i = 0; i < hits.count; ++i) out.emplace_back(hits.ids[i], hits.d_sq[i]);
  std::sort(out.begin(), out.end());
  return out;
}

TEST(BallGrid, TestedBallEqualsBruteForceSeed15) {
  const Eigen::Matrix3Xd pts = torus_points(20000, 15);
  const std::vector<std::uint32_t> order = spatial_order(pts);
  std::mt19937_64 rng(15);
  std::normal_distribution<double> g(0.0, 1.0);
  detail::BallGrid::Hits hits;
  for (double cell : {0.004, 0.014, 0.1}) {
    detail::BallGrid grid;
    ASSERT_TRUE(grid.build(pts, order, cell, 1e9, 2)) << cell;
    // One block carried through the sweep in spatial order (as LDT uses it), so that it is
    // both reused and refilled; radii vary so that queries need other boxes.
    detail::BallGrid::Block block;
    for (std::size_t t = 0; t < order.size(); t += 7) {
      const std::uint32_t j = order[t];
      const double* q = pts.col(j).data();
      const Eigen::Vector3d n = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
      const double r_sq = std::array<double, 4>{0.0, 1e-4, 4e-4, 2e-3}[t % 4];
      std::size_t want_in = 0;
      const auto want = brute_tested(pts, q, n, r_sq, want_in);
      ASSERT_EQ(grid.ball_tested(q, n.data(), r_sq, hits, block), want_in) << "cell " << cell << " point " << j;
      ASSERT_EQ(sorted_hits(hits), want) << "cell " << cell << " point " << j;
      ASSERT_EQ(grid.ball_tested(q, n.data(), r_sq, hits), want_in) << "cell " << cell << " point " << j;
      ASSERT_EQ(sorted_hits(hits), want) << "cell " << cell << " point " << j;
      // Without a normal: the plain ball.
      ASSERT_EQ(grid.ball_tested(q, nullptr, r_sq, hits, block), want_in);
      ASSERT_EQ(sorted_hits(hits), brute_ball(pts, q, r_sq));
    }
  }
}

TEST(BallGrid, TestedBallBoundaryIsIn) {
  // Lattice points and axis normals: d and h are exact integers, so many points sit exactly
  // on the test's boundary d + h² = r_sq.
  Eigen::Matrix3Xd pts(3, 9 * 9 * 9);
  Eigen::Index at = 0;
  for (int z = 0; z < 9; ++z) {
    for (int y = 0; y < 9; ++y) {
      for (int x = 0; x < 9; ++x) pts.col(at++) = Eigen::Vector3d(x, y, z);
    }
  }
  detail::BallGrid::Hits hits;
  for (double cell : {0.7, 1.0, 2.5}) {
    detail::BallGrid grid;
    ASSERT_TRUE(grid.build(pts, {}, cell, 1e9, 1));
    detail::BallGrid::Block block;
    for (Eigen::Index j = 0; j < pts.cols(); j += 5) {
      for (double r_sq : {1.0, 2.0, 4.0, 5.0, 8.0}) {
        const Eigen::Vector3d n = Eigen::Vector3d::Unit(static_cast<Eigen::Index>(j % 3));
        std::size_t want_in = 0;
        const auto want = brute_tested(pts, pts.col(j).data(), n, r_sq, want_in);
        ASSERT_EQ(grid.ball_tested(pts.col(j).data(), n.data(), r_sq, hits, block), want_in) << j << " " << r_sq;
        ASSERT_EQ(sorted_hits(hits), want) << "cell " << cell << " point " << j << " r_sq " << r_sq;
      }
    }
  }
}

TEST(BallGrid, FusedDotRoundsAsEigen) {
  // ball_tested evaluates (n_x·d_x + n_y·d_y) + n_z·d_z; LDT's test uses Eigen's dot.
  std::mt19937_64 rng(16);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int t = 0; t < 100000; ++t) {
    const Eigen::Vector3d n(u(rng), u(rng), u(rng)), d(u(rng), u(rng), u(rng));
    const double fused = (n.x() * d.x() + n.y() * d.y()) + n.z() * d.z();
    ASSERT_EQ(fused, n.dot(d)) << t;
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
