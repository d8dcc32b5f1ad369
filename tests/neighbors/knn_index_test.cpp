#include "tessera/neighbors/knn_index.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>

#include "neighbors/grid_knn_detail.hpp"
#include "support/support.hpp"
#include "tessera/io/io.hpp"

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

// The Morton order by its definition (21 bits per axis over the bounding cube, bits
// interleaved x lowest, ties by index), by a plain std::sort of (code, index).
std::vector<std::uint32_t> brute_spatial_order(const Eigen::Matrix3Xd& pts) {
  const Eigen::Vector3d lo = pts.rowwise().minCoeff(), hi = pts.rowwise().maxCoeff();
  const double scale = static_cast<double>((1u << 21) - 1) / std::max((hi - lo).maxCoeff(), 1e-300);
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed;
  for (Eigen::Index j = 0; j < pts.cols(); ++j) {
    const Eigen::Vector3d q = (pts.col(j) - lo) * scale;
    std::uint64_t code = 0;
    for (int b = 0; b < 21; ++b) {
      for (int a = 0; a < 3; ++a) code |= ((static_cast<std::uint64_t>(q(a)) >> b) & 1u) << (3 * b + a);
    }
    keyed.emplace_back(code, static_cast<std::uint32_t>(j));
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<std::uint32_t> order;
  for (const auto& kv : keyed) order.push_back(kv.second);
  return order;
}

// The radix sort against the definition: several of its chunks, exact duplicates (ties by
// index across chunks), a flat axis (digits that never differ are skipped), one point.
TEST(SpatialOrder, EqualsTheSortByCodeThenIndex) {
  Eigen::Matrix3Xd pts = random_points(100000, 42);  // seed 42
  for (Eigen::Index j = 0; j < pts.cols(); j += 7) pts.col(j) = pts.col((j * 31) % pts.cols());  // duplicates
  const auto expected = brute_spatial_order(pts);
  EXPECT_EQ(spatial_order(pts, 1), expected);
  EXPECT_EQ(spatial_order(pts, 2), expected);
  Eigen::Matrix3Xd flat = (random_points(70000, 43) * 8.0).array().round().matrix();  // seed 43, many ties
  flat.row(2).setConstant(3.0);
  EXPECT_EQ(spatial_order(flat, 2), brute_spatial_order(flat));
  const Eigen::Matrix3Xd same = Eigen::Matrix3Xd::Constant(3, 40000, 1.5);  // every code equal: identity
  EXPECT_EQ(spatial_order(same, 2), brute_spatial_order(same));
  EXPECT_EQ(spatial_order(random_points(1, 44), 1), std::vector<std::uint32_t>{0});
  // Already in order (the identity, found without sorting), and out of order only across a
  // chunk boundary or in one pair.
  Eigen::Matrix3Xd in_order(3, pts.cols());
  for (std::size_t s = 0; s < expected.size(); ++s) in_order.col(static_cast<Eigen::Index>(s)) = pts.col(expected[s]);
  std::vector<std::uint32_t> identity(expected.size());
  for (std::size_t s = 0; s < identity.size(); ++s) identity[s] = static_cast<std::uint32_t>(s);
  EXPECT_EQ(spatial_order(in_order, 2), identity);
  for (Eigen::Index at : {Eigen::Index{32767}, Eigen::Index{50001}}) {
    Eigen::Matrix3Xd swapped = in_order;
    swapped.col(at).swap(swapped.col(at + 1));
    const auto order = spatial_order(swapped, 2);
    EXPECT_EQ(order, brute_spatial_order(swapped));
    EXPECT_NE(order, identity);
  }
}

// Without stored distances: the same indices (grid and kd-tree paths), dist_sq empty; the
// relabelled graph from the points alone equals the one from an index.
TEST(KnnGraph, WithoutDistancesSameIndices) {
  std::vector<Eigen::Matrix3Xd> clouds = {random_points(20000, 45)};  // seed 45
  Eigen::Matrix3Xd outliers = random_points(5000, 46);                // seed 46; the grid declines it
  for (Eigen::Index j = 0; j < 5; ++j) outliers.col(j * 1000) *= 1e6;
  clouds.push_back(outliers);
  for (const Eigen::Matrix3Xd& pts : clouds) {
    const KnnIndex index(pts, 2);
    const auto& order = index.spatial_order();
    std::vector<std::uint32_t> rank(order.size());
    for (std::size_t s = 0; s < order.size(); ++s) rank[order[s]] = static_cast<std::uint32_t>(s);
    for (bool grid : {true, false}) {
      const auto with = knn_graph(index, {.k = 15, .threads = 2, .use_grid = grid});
      const auto without = knn_graph(index, {.k = 15, .threads = 2, .use_grid = grid, .distances = false});
      EXPECT_EQ(without.indices, with.indices);
      EXPECT_TRUE(without.dist_sq.empty());
      EXPECT_EQ(without.order, with.order);
      const auto relabelled = detail::knn_graph_relabelled(index, rank, {.k = 15, .threads = 2, .use_grid = grid});
      for (int threads : {1, 2}) {
        const auto from_points = detail::knn_graph_relabelled(
            pts, order, rank, {.k = 15, .threads = threads, .use_grid = grid, .distances = false});
        EXPECT_EQ(from_points.indices, relabelled.indices);
        EXPECT_TRUE(from_points.dist_sq.empty());
        const auto with_d = detail::knn_graph_relabelled(pts, order, rank, {.k = 15, .threads = threads, .use_grid = grid});
        EXPECT_EQ(with_d.dist_sq, relabelled.dist_sq);
      }
      // Row rank[i] of the relabelled graph is row i of the plain one, renamed.
      for (std::size_t i = 0; i < order.size(); i += 97) {
        for (std::size_t t = 0; t < 15; ++t) ASSERT_EQ(relabelled.indices[rank[i] * 15 + t], rank[with.indices[i * 15 + t]]);
      }
    }
  }
}

// The same points in Morton order (the order the CLI pipelines hand to the graph).
Eigen::Matrix3Xd morton_sorted(const Eigen::Matrix3Xd& pts) {
  const auto order = spatial_order(pts, 1);
  Eigen::Matrix3Xd out(3, pts.cols());
  for (std::size_t s = 0; s < order.size(); ++s) out.col(static_cast<Eigen::Index>(s)) = pts.col(order[s]);
  return out;
}

// Every row, re-evaluated from the positions with knn_dist_sq(): strictly ascending by
// (double distance, index), self excluded, stored floats the rounded doubles, and nothing
// outside the row nearer than its last entry (brute force over all points).
void expect_rows_match_brute_force(const Eigen::Matrix3Xd& pts, const KnnGraph& g, std::size_t stride) {
  const auto n = static_cast<std::size_t>(pts.cols());
  for (std::size_t i = 0; i < n; i += stride) {
    std::vector<std::pair<double, std::uint32_t>> all;
    for (std::size_t j = 0; j < n; ++j) {
      if (j != i) all.emplace_back(knn_dist_sq(pts.col(static_cast<Eigen::Index>(i)).data(), pts.col(static_cast<Eigen::Index>(j)).data()),
                                   static_cast<std::uint32_t>(j));
    }
    std::partial_sort(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(g.k), all.end());
    for (std::size_t t = 0; t < g.k; ++t) {
      ASSERT_EQ(g.indices[i * g.k + t], all[t].second) << "row " << i << " rank " << t;
      ASSERT_EQ(g.dist_sq[i * g.k + t], static_cast<float>(all[t].first)) << "row " << i << " rank " << t;
    }
  }
}

// Distances that are distinct in double but equal once rounded to float (a unit lattice
// moved by ~1e-9): the grid's float ranking must notice the ties and decide in double.
TEST(KnnGraph, GridDecidesFloatTiesInDouble) {
  std::mt19937_64 rng(61);  // seed 61
  std::uniform_real_distribution<double> jitter(-1e-9, 1e-9);
  Eigen::Matrix3Xd pts(3, 10 * 10 * 10);
  Eigen::Index j = 0;
  for (int x = 0; x < 10; ++x)
    for (int y = 0; y < 10; ++y)
      for (int z = 0; z < 10; ++z, ++j) pts.col(j) = Eigen::Vector3d(x + jitter(rng), y + jitter(rng), z + jitter(rng));
  const KnnIndex index(pts);
  for (std::size_t k : {std::size_t{6}, std::size_t{18}, std::size_t{26}}) {
    const auto grid = knn_graph(index, {.k = k, .threads = 2, .use_grid = true});
    const auto tree = knn_graph(index, {.k = k, .threads = 1, .use_grid = false});
    EXPECT_EQ(grid.indices, tree.indices) << "k " << k;
    EXPECT_EQ(grid.dist_sq, tree.dist_sq) << "k " << k;
    expect_rows_match_brute_force(pts, grid, 37);
  }
}

// Sparse and clustered clouds: tiny blocks (a few points per cell block, so the k nearest
// often lie beyond it) and clusters far apart, for small and large k.
TEST(KnnGraph, GridPathEqualsBruteForceOnClusters) {
  std::mt19937_64 rng(62);  // seed 62
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd pts(3, 3000);
  for (Eigen::Index c = 0; c < 1000; ++c) {  // 1,000 clusters of 3 points, 1e-3 wide
    const Eigen::Vector3d centre(u(rng), u(rng), u(rng));
    for (Eigen::Index t = 0; t < 3; ++t) pts.col(3 * c + t) = centre + 1e-3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  }
  const KnnIndex index(pts);
  for (std::size_t k : {std::size_t{1}, std::size_t{2}, std::size_t{3}, std::size_t{7}, std::size_t{33}}) {
    const auto grid = knn_graph(index, {.k = k, .threads = 2});
    expect_rows_match_brute_force(pts, grid, 7);
    const auto one = knn_graph(index, {.k = k, .threads = 1});
    EXPECT_EQ(grid.indices, one.indices) << "k " << k;
    EXPECT_EQ(grid.dist_sq, one.dist_sq) << "k " << k;
  }
}

// Real range scans (uneven density, holes, duplicates): grid = kd-tree, raw and Morton
// order, k from 1 to the LDT pipeline's 32, any thread count.
TEST(KnnGraph, GridPathEqualsKdTreePathOnRealScans) {
  for (const char* name : {"bunny_scan000.points.ply", "srb_anchor_scan.points.ply"}) {
    TESSERA_REQUIRE_DATA(path, name);
    const Eigen::Matrix3Xd raw = read_point_cloud(path).positions;
    for (const Eigen::Matrix3Xd& pts : {raw, morton_sorted(raw)}) {
      const KnnIndex index(pts);
      for (std::size_t k : {std::size_t{1}, std::size_t{6}, std::size_t{15}, std::size_t{32}}) {
        const auto grid = knn_graph(index, {.k = k, .threads = 1, .use_grid = true});
        const auto grid2 = knn_graph(index, {.k = k, .threads = 2, .use_grid = true});
        const auto tree = knn_graph(index, {.k = k, .threads = 2, .use_grid = false});
        EXPECT_EQ(grid.indices, tree.indices) << name << " k " << k;
        EXPECT_EQ(grid.dist_sq, tree.dist_sq) << name << " k " << k;
        EXPECT_EQ(grid2.indices, grid.indices) << name << " k " << k;
        EXPECT_EQ(grid2.dist_sq, grid.dist_sq) << name << " k " << k;
      }
    }
  }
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
