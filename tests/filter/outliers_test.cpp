// Statistical outlier removal: exact answers on a hand-made case, stray points around a
// sampled torus found against the analytic surface, nothing removed from clean samples,
// determinism across thread counts, and the errors.
#include <gtest/gtest.h>

#include <random>

#include "tessera/core/error.hpp"
#include "tessera/filter/outliers.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

TEST(Outliers, HandMadeGridWithOneFarPoint) {
  // A 10 × 10 unit grid and one point 50 units above it: with k = 4 the 64 interior grid
  // points have four neighbours at distance 1 exactly (mean 1, the median), boundary rows
  // means up to 1.6 (corners: 1, 1, √2, 2), the far point about 50.
  Eigen::Matrix3Xd p(3, 101);
  for (int i = 0; i < 100; ++i) p.col(i) = Eigen::Vector3d(i % 10, i / 10, 0.0);
  p.col(100) = Eigen::Vector3d(4.5, 4.5, 50.0);
  const OutlierResult r = find_statistical_outliers(p, {.neighbors = 4});
  EXPECT_EQ(r.removed, 1u);
  EXPECT_EQ(r.outlier[100], 1);
  ASSERT_EQ(r.kept.size(), 100u);
  for (std::uint32_t i = 0; i < 100; ++i) EXPECT_EQ(r.kept[i], i);
  EXPECT_DOUBLE_EQ(r.median, 1.0);
  EXPECT_DOUBLE_EQ(r.spread, 0.0);     // 64 of 101 means are exactly the median
  EXPECT_DOUBLE_EQ(r.threshold, 2.5);  // so the floor: 2.5 × the median
  EXPECT_EQ(r.candidates, 1u);
}

struct Noisy {
  PointCloud cloud;
  std::size_t surface = 0;  ///< the first `surface` points are on the torus
};

Noisy torus_with_strays(std::size_t n, std::size_t strays, std::uint64_t seed) {
  Noisy out;
  out.cloud = sample_shape(Shape::kTorus, {.n = n, .seed = seed});
  out.surface = n;
  const Eigen::AlignedBox3d box = shape_bounds(Shape::kTorus);
  const Eigen::Vector3d lo = box.min() - 0.2 * box.sizes(), hi = box.max() + 0.2 * box.sizes();
  std::mt19937_64 rng(seed + 17);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::Matrix3Xd all(3, static_cast<Eigen::Index>(n + strays));
  all.leftCols(static_cast<Eigen::Index>(n)) = out.cloud.positions;
  for (std::size_t i = 0; i < strays; ++i) {
    for (int a = 0; a < 3; ++a) all(a, static_cast<Eigen::Index>(n + i)) = lo[a] + u(rng) * (hi[a] - lo[a]);
  }
  out.cloud = PointCloud{};
  out.cloud.positions = std::move(all);
  return out;
}

TEST(Outliers, StrayPointsAroundATorus) {
  // 100 strays, 0.5% of the cloud: below the 1% group size, so removed however they cluster.
  const Noisy in = torus_with_strays(20000, 100, 5);
  const OutlierResult r = find_statistical_outliers(in.cloud.positions);
  const double diag = shape_bounds(Shape::kTorus).diagonal().norm();
  // Strays beyond 3% of the diagonal (about four mean neighbour distances) and beyond 5%;
  // nearer ones are indistinguishable from noise and may stay.
  std::size_t far3 = 0, found3 = 0, far5 = 0, found5 = 0, surface_removed = 0;
  for (std::size_t i = 0; i < in.cloud.size(); ++i) {
    if (i < in.surface) {
      surface_removed += r.outlier[i];
      continue;
    }
    const double d = distance_to_surface(Shape::kTorus, in.cloud.positions.col(static_cast<Eigen::Index>(i)));
    if (d > 0.03 * diag) ++far3, found3 += r.outlier[i];
    if (d > 0.05 * diag) ++far5, found5 += r.outlier[i];
  }
  std::printf("[outliers] strays removed: %zu of %zu beyond 3%% of the diagonal, %zu of %zu beyond 5%%; "
              "%zu of %zu surface samples removed; threshold %.4g (median %.4g)\n",
              found3, far3, found5, far5, surface_removed, in.surface, r.threshold, r.median);
  ASSERT_GT(far5, 50u);
  EXPECT_EQ(found5, far5);
  EXPECT_GE(static_cast<double>(found3), 0.95 * static_cast<double>(far3));
  EXPECT_EQ(surface_removed, 0u);
  EXPECT_EQ(r.removed + r.kept.size(), in.cloud.size());

  const PointCloud kept = remove_outliers(in.cloud, r);
  EXPECT_EQ(kept.size(), r.kept.size());
  EXPECT_EQ(kept.positions.col(0), in.cloud.positions.col(r.kept[0]));
}

TEST(Outliers, CleanSamplesLoseNothing) {
  for (Shape s : {Shape::kSphere, Shape::kDisc, Shape::kCube, Shape::kPlaneWithHoles}) {
    for (Distribution d : {Distribution::kBlueNoise, Distribution::kUniform}) {
      const PointCloud c = sample_shape(s, {.n = 10000, .seed = 2, .distribution = d});
      const OutlierResult r = find_statistical_outliers(c.positions);
      EXPECT_EQ(r.removed, 0u) << to_string(s) << " " << to_string(d) << ": threshold " << r.threshold << ", median " << r.median;
    }
  }
}

TEST(Outliers, TheSparseSideOfAnUnevenScanStays) {
  // Half the torus at a fifth of the density: its means are about √5 × the median, many of
  // them above the threshold, but that side is one connected sixth of the cloud.
  const PointCloud full = sample_shape(Shape::kTorus, {.n = 30000, .seed = 3});
  std::vector<std::uint32_t> ids;
  for (std::uint32_t i = 0; i < full.size(); ++i) {
    if (full.positions(0, i) < 0.0 || i % 5 == 0) ids.push_back(i);
  }
  const PointCloud uneven = select_points(full, ids);
  const OutlierResult r = find_statistical_outliers(uneven.positions);
  std::printf("[outliers] uneven torus: %zu candidates, %zu removed of %zu\n", r.candidates, r.removed, uneven.size());
  EXPECT_GT(r.candidates, 100u);  // 269 points of the sparse side a global test alone removes
  EXPECT_EQ(r.removed, 0u);
}

TEST(Outliers, ACoarselySampledPatchStays) {
  // Mesh vertices: a 100 × 100 grid of spacing 1 where an 18 × 18 square is tessellated
  // coarsely, 6 × 6 vertices of spacing 3 (big flat triangles, a ninth of the density). Those
  // points are sparse — above the global threshold — but no more isolated than their own
  // neighbours, and nearer than far_factor × the median. (A patch far coarser than that is
  // indistinguishable from a cluster of strays.)
  Eigen::Matrix3Xd p(3, 10000);
  Eigen::Index m = 0;
  for (int i = 0; i < 100; ++i) {
    for (int j = 0; j < 100; ++j) {
      const bool inside = i >= 40 && i < 58 && j >= 40 && j < 58;
      if (!inside) p.col(m++) = Eigen::Vector3d(i, j, 0.0);
    }
  }
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) p.col(m++) = Eigen::Vector3d(40.5 + 3 * i, 40.5 + 3 * j, 0.0);
  }
  p.conservativeResize(3, m);
  const OutlierResult r = find_statistical_outliers(p);
  std::printf("[outliers] coarse patch: %zu candidates, %zu removed\n", r.candidates, r.removed);
  EXPECT_GT(r.candidates, 0u);
  EXPECT_EQ(r.removed, 0u);
}

TEST(Outliers, SameAnswerForAnyThreadCount) {
  const Noisy in = torus_with_strays(8000, 100, 9);
  const OutlierResult a = find_statistical_outliers(in.cloud.positions, {.threads = 1});
  const OutlierResult b = find_statistical_outliers(in.cloud.positions, {.threads = 2});
  EXPECT_EQ(a.outlier, b.outlier);
  EXPECT_EQ(a.threshold, b.threshold);
}

TEST(Outliers, ErrorsAreReported) {
  Eigen::Matrix3Xd p = Eigen::Matrix3Xd::Random(3, 50);
  EXPECT_THROW(find_statistical_outliers(p, {.neighbors = 0}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.neighbors = 300}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.ratio = 0.0}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.ratio = std::nan("")}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.min_factor = 0.5}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.max_group_fraction = 0.0}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.link_factor = 3.0}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.local_ratio = 0.5}), Error);
  EXPECT_THROW(find_statistical_outliers(p, {.far_factor = 2.0}), Error);
  EXPECT_THROW(find_statistical_outliers(Eigen::Matrix3Xd(3, 1)), Error);
  Eigen::Matrix3Xd bad = p;
  bad(1, 7) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(find_statistical_outliers(bad), Error);
  const Eigen::Matrix3Xd same = Eigen::Matrix3Xd::Ones(3, 40);
  try {
    find_statistical_outliers(same);
    ADD_FAILURE() << "coincident points accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kDegenerate);
  }
  // Fewer points than neighbours: k shrinks to n − 1.
  const OutlierResult small = find_statistical_outliers(p.leftCols(5));
  EXPECT_EQ(small.outlier.size(), 5u);
  PointCloud wrong;
  wrong.positions = p.leftCols(4);
  EXPECT_THROW(remove_outliers(wrong, small), Error);
}

}  // namespace
}  // namespace tessera
