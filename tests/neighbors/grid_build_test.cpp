// The shared cell grid's layout (the radix sort by cell behind BallGrid and the grid kNN):
// with more than 2^24 cells the sort takes three 12-bit passes, a case the surface tests
// (at most two) never reach. Ball queries against brute force check the cell offsets and
// ids; the hit order (grid order) must not depend on the thread count.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <utility>
#include <vector>

#include "neighbors/grid_knn_detail.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

TEST(GridBuild, ThreeRadixPassesGiveExactBallsForAnyThreadCount) {
  // Seed 20261219: 2.5M points uniform in the unit cube; a tiny cell is widened to the
  // cap of ~8 cells per point, ~19M cells > 2^24.
  std::mt19937_64 rng(20261219);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::Matrix3Xd pts(3, 2'500'000);
  for (Eigen::Index j = 0; j < pts.size(); ++j) pts.data()[j] = u(rng);
  detail::BallGrid one, two;
  ASSERT_TRUE(one.build(pts, {}, 1e-4, 64.0, 1));
  ASSERT_TRUE(two.build(pts, {}, 1e-4, 64.0, 2));
  detail::BallGrid::Hits h1, h2;
  for (int q = 0; q < 12; ++q) {
    const double query[3] = {u(rng), u(rng), q == 0 ? 0.0 : u(rng)};  // one on the box face
    const double r_sq = 0.012 * 0.012;
    one.ball(query, r_sq, h1);
    two.ball(query, r_sq, h2);
    std::vector<std::pair<std::uint32_t, double>> got, want;
    for (std::size_t i = 0; i < h1.count; ++i) got.emplace_back(h1.ids[i], h1.d_sq[i]);
    ASSERT_EQ(h2.count, h1.count);
    for (std::size_t i = 0; i < h1.count; ++i) {
      ASSERT_EQ(h2.ids[i], h1.ids[i]) << "query " << q << " hit " << i;  // same grid order
    }
    for (Eigen::Index j = 0; j < pts.cols(); ++j) {
      const double d = knn_dist_sq(query, pts.col(j).data());
      if (d <= r_sq) want.emplace_back(static_cast<std::uint32_t>(j), d);
    }
    std::sort(got.begin(), got.end());
    ASSERT_FALSE(want.empty());
    EXPECT_EQ(got, want) << "query " << q;
  }
}

}  // namespace
}  // namespace tessera
