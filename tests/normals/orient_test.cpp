// Orientation: components, outward vote, sign repair, errors, determinism, policy.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <numeric>
#include <random>
#include <tuple>

#include "normals/analytic.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/graph.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {
namespace {

using test::Analytic;

// Truth normals with random signs: orientation must recover the outward ones exactly.
PointCloud scrambled(const PointCloud& truth, std::uint64_t seed) {
  PointCloud c = truth;
  std::mt19937_64 rng(seed);
  for (Eigen::Index i = 0; i < c.normals.cols(); ++i) {
    if (rng() & 1) c.normals.col(i) *= -1.0;
    c.normals.col(i) *= 0.5 + static_cast<double>(rng() % 100) / 50.0;  // not unit: must be normalised
  }
  return c;
}

TEST(Orient, RecoversOutwardNormalsFromRandomSigns) {
  for (Analytic s : {Analytic::kSphere, Analytic::kTorus}) {
    const auto truth = test::analytic_cloud(s, 5000, 7);
    const auto res = orient_normals(scrambled(truth, 8), {.k = 12, .threads = 2, .progress = {}});
    ASSERT_EQ(res.components, 1u);
    EXPECT_TRUE(res.orientable);
    EXPECT_EQ(res.inconsistent_edges, 0u);
    for (Eigen::Index i = 0; i < truth.normals.cols(); ++i) {
      ASSERT_NEAR(res.normals.col(i).dot(truth.normals.col(i)), 1.0, 1e-12) << test::name(s) << " " << i;
    }
  }
}

TEST(Orient, SeparateSpheresAreSeparateComponentsEachOutward) {
  // A big sphere and a small one far apart: two components, ids by size, both outward.
  const auto big = test::analytic_cloud(Analytic::kSphere, 3000, 1);
  const auto small = test::analytic_cloud(Analytic::kSphere, 1000, 2);
  PointCloud both;
  both.positions.resize(3, 4000);
  both.normals.resize(3, 4000);
  both.positions << small.positions.array() * 0.5 + 4.0, big.positions;  // small first (lower indices)
  both.normals << small.normals, big.normals;
  const auto res = orient_normals(scrambled(both, 3), {.k = 10, .threads = 1, .progress = {}});
  ASSERT_EQ(res.components, 2u);
  EXPECT_EQ(res.bridges, 0u);
  for (Eigen::Index i = 0; i < 4000; ++i) {
    EXPECT_EQ(res.component[static_cast<std::size_t>(i)], i < 1000 ? 1u : 0u);
    ASSERT_GT(res.normals.col(i).dot(both.normals.col(i)), 0.999);
  }
}

TEST(Orient, FlatSheetPointsAlongPlusOfItsDominantAxis) {
  const auto disc = test::analytic_cloud(Analytic::kDisc, 3000, 5);
  auto in = scrambled(disc, 6);
  const auto res = orient_normals(in, {.k = 10, .threads = 1, .progress = {}});
  for (Eigen::Index i = 0; i < in.normals.cols(); ++i) ASSERT_GT(res.normals(2, i), 0.999);
  in.normals *= -1.0;
  EXPECT_EQ(orient_normals(in, {.k = 10, .threads = 1, .progress = {}}).normals, res.normals);
}

TEST(Orient, SplitSurfaceIsBridged) {
  // Two halves of a plane with a gap wider than the kNN reach of most points but within
  // the bridge reach: one surface, so one component and one consistent side.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0, 1);
  PointCloud c;
  c.positions.resize(3, 2000);
  c.normals.resize(3, 2000);
  for (Eigen::Index i = 0; i < 2000; ++i) {
    const double x = u(rng), y = u(rng);
    // Two halves with a 0.1 gap at x = 0.5 (spacing ≈ 0.022, 6th-neighbour distance ≈ 0.03).
    c.positions.col(i) = Eigen::Vector3d(x < 0.5 ? x : 0.6 + (x - 0.5), y, 0.0);
    c.normals.col(i) = Eigen::Vector3d(0.0, 0.0, (rng() & 1) ? 1.0 : -1.0);
  }
  const auto res = orient_normals(c, {.k = 6, .bridge_factor = 4.0, .threads = 2, .progress = {}});
  EXPECT_EQ(res.components, 1u);
  EXPECT_GE(res.bridges, 1u);
  for (Eigen::Index i = 0; i < 2000; ++i) ASSERT_GT(res.normals(2, i), 0.0);
  // With bridging off, the kNN graph really is split at the gap.
  const auto off = orient_normals(c, {.k = 6, .bridge_factor = 0.0, .threads = 2, .progress = {}});
  EXPECT_GE(off.components, 2u);
  std::printf("[normals] split plane: %zu components unbridged, %zu bridges\n", off.components, res.bridges);
}

TEST(Orient, MobiusIsReportedNonOrientable) {
  const auto strip = test::analytic_cloud(Analytic::kMobius, 8000, 9);
  const auto res = orient_normals(scrambled(strip, 10), {.k = 15, .threads = 2, .progress = {}});
  EXPECT_FALSE(res.orientable);
  ASSERT_EQ(res.non_orientable_components.size(), 1u);
  EXPECT_GT(res.inconsistent_edges, 0u);
  const auto torus = orient_normals(scrambled(test::analytic_cloud(Analytic::kTorus, 8000, 9), 10), {});
  EXPECT_TRUE(torus.orientable);
  EXPECT_EQ(torus.largest_seam, 0u);
}

// Kruskal's scan of the sorted keys and a breadth-first walk of its forest from each
// component's lowest point: the oracle for the parallel Borůvka forest and its parity signs.
struct ForestOracle {
  std::vector<std::uint8_t> in_tree;
  std::vector<std::int8_t> sign;
  std::vector<std::uint32_t> component;
};

ForestOracle kruskal_oracle(const UndirectedEdges& edges, const std::vector<std::uint64_t>& keys, const Eigen::Matrix3Xd& normals) {
  const auto n = static_cast<std::size_t>(normals.cols());
  ForestOracle o;
  o.in_tree.assign(edges.size(), 0);
  std::vector<std::uint64_t> sorted;
  for (const auto key : keys) {
    if (key != ~std::uint64_t{0}) sorted.push_back(key);
  }
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<std::vector<std::uint32_t>> adj(n);
  for (const auto key : sorted) {
    const auto e = static_cast<std::size_t>(key & 0xffffffffu);
    const std::uint32_t a = find(edges.u[e]), b = find(edges.v[e]);
    if (a == b) continue;
    parent[a] = b;
    o.in_tree[e] = 1;
    adj[edges.u[e]].push_back(edges.v[e]);
    adj[edges.v[e]].push_back(edges.u[e]);
  }
  o.sign.assign(n, 0);
  o.component.assign(n, 0);
  std::uint32_t comps = 0;
  for (std::uint32_t root = 0; root < n; ++root) {
    if (o.sign[root] != 0) continue;
    o.sign[root] = 1;
    o.component[root] = comps;
    std::vector<std::uint32_t> queue{root};
    for (std::size_t h = 0; h < queue.size(); ++h) {
      const std::uint32_t p = queue[h];
      const Eigen::Vector3d np = static_cast<double>(o.sign[p]) * normals.col(p);
      for (const std::uint32_t q : adj[p]) {
        if (o.sign[q] != 0) continue;
        o.sign[q] = np.dot(normals.col(q)) < 0.0 ? -1 : 1;
        o.component[q] = comps;
        queue.push_back(q);
      }
    }
    ++comps;
  }
  return o;
}

// Random multigraphs on three clusters of points (so several components), weights drawn
// from four values (many exact ties, broken by the edge index), a tenth of the edges left
// out; the light share 0 (all heavy), 2 per point and all edges (all light).
TEST(Orient, SpanningForestIsKruskalsWithPropagatedSigns) {
  std::mt19937_64 rng(71);  // seed 71
  for (std::size_t n : {std::size_t{1}, std::size_t{2}, std::size_t{500}, std::size_t{6000}}) {
    Eigen::Matrix3Xd normals(3, static_cast<Eigen::Index>(n));
    std::normal_distribution<double> g(0.0, 1.0);
    for (Eigen::Index i = 0; i < normals.cols(); ++i) normals.col(i) = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    UndirectedEdges edges;
    const std::size_t third = std::max<std::size_t>(1, n / 3);
    for (std::size_t t = 0; t < 4 * n && n > 1; ++t) {
      const std::size_t base = (rng() % 3) * third;
      const std::size_t span = std::min(third, n - std::min(n, base));
      if (span < 2) continue;
      auto a = static_cast<std::uint32_t>(base + rng() % span), b = static_cast<std::uint32_t>(base + rng() % span);
      if (a == b) continue;
      edges.u.push_back(std::min(a, b));
      edges.v.push_back(std::max(a, b));
    }
    std::vector<std::uint64_t> keys(edges.size());
    const float weights[] = {0.0f, 0.125f, 0.5f, 1.25f};
    for (std::size_t e = 0; e < keys.size(); ++e) {
      keys[e] = rng() % 10 == 0 ? ~std::uint64_t{0}
                                : (std::uint64_t{std::bit_cast<std::uint32_t>(weights[rng() % 4])} << 32) | e;
    }
    const ForestOracle want = kruskal_oracle(edges, keys, normals);
    for (std::size_t light : {std::size_t{0}, 2 * n, keys.size()}) {
      for (int threads : {1, 3}) {
        std::vector<std::uint8_t> in_tree;
        std::vector<std::int8_t> sign;
        std::vector<std::uint32_t> component;
        ASSERT_TRUE(detail::spanning_forest_signs(edges, keys, normals, light, threads, in_tree, sign, component));
        EXPECT_EQ(in_tree, want.in_tree) << n << " " << light << " " << threads;
        EXPECT_EQ(sign, want.sign) << n << " " << light << " " << threads;
        EXPECT_EQ(component, want.component) << n << " " << light << " " << threads;
      }
    }
    if (n < 500) continue;
    // Exactly perpendicular normals on the lightest edge (surely a tree edge): the signs
    // are not a parity there, and the function says so.
    keys[0] = std::uint64_t{0};
    normals.col(edges.u[0]) = Eigen::Vector3d(1.0, 0.0, 0.0);
    normals.col(edges.v[0]) = Eigen::Vector3d(0.0, 1.0, 0.0);
    std::vector<std::uint8_t> in_tree;
    std::vector<std::int8_t> sign;
    std::vector<std::uint32_t> component;
    EXPECT_FALSE(detail::spanning_forest_signs(edges, keys, normals, 2 * n, 2, in_tree, sign, component));
    EXPECT_EQ(in_tree, kruskal_oracle(edges, keys, normals).in_tree);
  }
}

// The orientation's own forest (rows in blocks: Kruskal's scan per block, Borůvka across)
// is Kruskal's on its keys: a flat lattice with equal normals (every weight 0, so all ties,
// broken by the edge order), a noisy torus with PCA normals under random signs (seeds 91,
// 92), each with the graph's spatial row order and without it; blocks of 64, 192 and 4096
// rows (many, a few and one block: edges between blocks and left-uncertain local ones), 1
// and 2 threads.
TEST(Orient, BlockForestIsKruskals) {
  std::vector<PointCloud> clouds;
  {
    PointCloud lattice;
    constexpr int kSide = 90;
    lattice.positions.resize(3, kSide * kSide);
    lattice.normals.resize(3, kSide * kSide);
    for (int y = 0; y < kSide; ++y) {
      for (int x = 0; x < kSide; ++x) {
        lattice.positions.col(y * kSide + x) = Eigen::Vector3d(0.01 * x, 0.01 * y, 0.0);
        lattice.normals.col(y * kSide + x) = Eigen::Vector3d(0.0, 0.0, 1.0);
      }
    }
    clouds.push_back(lattice);
  }
  {
    PointCloud torus = test::analytic_cloud(Analytic::kTorus, 9000, 91, 0.003);
    torus.normals = estimate_normals(torus, {.k = 15, .threads = 2, .progress = {}}).normals;
    std::mt19937_64 rng(92);
    for (Eigen::Index i = 0; i < torus.normals.cols(); ++i) {
      if (rng() & 1) torus.normals.col(i) *= -1.0;
    }
    clouds.push_back(torus);
  }
  for (std::size_t c = 0; c < clouds.size(); ++c) {
    const PointCloud& cloud = clouds[c];
    const KnnIndex index(cloud.positions);
    KnnGraph graph = knn_graph(index, {.k = 15, .threads = 2});
    for (const bool spatial : {true, false}) {
      if (!spatial) graph.order.clear();
      const UndirectedEdges edges = symmetric_edges(graph, {.threads = 2, .k = 15});
      std::vector<std::uint64_t> want_keys;
      std::vector<std::uint8_t> in_tree;
      detail::orientation_forest(cloud.positions, cloud.normals, graph, 15, 0.25, 4096, 1, want_keys, in_tree);
      ASSERT_EQ(want_keys.size(), edges.size());
      const ForestOracle want = kruskal_oracle(edges, want_keys, cloud.normals);
      const auto tree_edges = std::count(want.in_tree.begin(), want.in_tree.end(), std::uint8_t{1});
      EXPECT_GT(tree_edges, static_cast<std::ptrdiff_t>(cloud.size() * 9 / 10)) << c;
      for (const std::size_t block_rows : {std::size_t{64}, std::size_t{192}, std::size_t{4096}}) {
        for (int threads : {1, 2}) {
          std::vector<std::uint64_t> keys;
          detail::orientation_forest(cloud.positions, cloud.normals, graph, 15, 0.25, block_rows, threads, keys, in_tree);
          EXPECT_EQ(keys, want_keys) << c << " " << spatial << " " << block_rows << " " << threads;
          EXPECT_EQ(in_tree, want.in_tree) << c << " " << spatial << " " << block_rows << " " << threads;
        }
      }
    }
  }
  std::vector<std::uint64_t> keys;
  std::vector<std::uint8_t> in_tree;
  const KnnGraph graph = knn_graph(KnnIndex(clouds[0].positions), {.k = 15, .threads = 1});
  EXPECT_THROW(detail::orientation_forest(clouds[0].positions, clouds[0].normals, graph, 15, 0.25, 100, 1, keys, in_tree), Error);
}

// A cube with its exact face normals under random signs: edges across two faces have
// exactly perpendicular normals, so the propagation is not a parity there and walks the
// tree instead. (Such edges carry no sign information, so the faces' sides are not
// recovered; what must hold is one component, ± the input normals, thread independence.)
TEST(Orient, ExactlyPerpendicularNormalsAcrossCubeEdges) {
  const auto truth = test::analytic_cloud(Analytic::kCube, 6000, 13);
  for (Eigen::Index i = 0; i < truth.normals.cols(); ++i) ASSERT_EQ(truth.normals.col(i).cwiseAbs().maxCoeff(), 1.0);
  const auto in = scrambled(truth, 14);
  const auto one = orient_normals(in, {.k = 12, .threads = 1, .progress = {}});
  const auto three = orient_normals(in, {.k = 12, .threads = 3, .progress = {}});
  EXPECT_EQ(one.components, 1u);
  EXPECT_EQ(one.normals, three.normals);
  EXPECT_EQ(one.component, three.component);
  EXPECT_EQ(one.flipped, three.flipped);
  for (Eigen::Index i = 0; i < truth.normals.cols(); ++i) ASSERT_EQ(std::abs(one.normals.col(i).dot(truth.normals.col(i))), 1.0);
}

// Two halves of equal size split by a gap: two equally large kNN components, so the one
// that does not propose bridges is chosen by the union–find representative Kruskal's scan
// leaves; bridged into one consistent component, the same for any thread count.
TEST(Orient, EqualHalvesAreBridgedTheSameForAnyThreadCount) {
  std::mt19937_64 rng(17);  // seed 17
  std::uniform_real_distribution<double> u(0, 1);
  PointCloud c;
  c.positions.resize(3, 2000);
  c.normals.resize(3, 2000);
  for (Eigen::Index i = 0; i < 2000; ++i) {
    const double x = 0.5 * u(rng), y = u(rng);
    c.positions.col(i) = Eigen::Vector3d(i % 2 == 0 ? x : 0.57 + x, y, 0.0);  // 1000 per half, gap 0.07
    c.normals.col(i) = Eigen::Vector3d(0.0, 0.0, (rng() & 1) ? 1.0 : -1.0);
  }
  const auto one = orient_normals(c, {.k = 6, .bridge_factor = 4.0, .threads = 1, .progress = {}});
  const auto three = orient_normals(c, {.k = 6, .bridge_factor = 4.0, .threads = 3, .progress = {}});
  EXPECT_EQ(one.components, 1u);
  EXPECT_GE(one.bridges, 1u);
  for (Eigen::Index i = 0; i < 2000; ++i) ASSERT_GT(one.normals(2, i), 0.0);
  EXPECT_EQ(one.normals, three.normals);
  EXPECT_EQ(one.bridges, three.bridges);
  EXPECT_EQ(orient_normals(c, {.k = 6, .bridge_factor = 0.0, .threads = 1, .progress = {}}).components, 2u);
}

// The orientation walks the graph's rows in graph.order (the edges' slots follow it): on a
// shuffled noisy torus (no exact weight ties, seed 43), the graph with its spatial order and
// the same rows without one give the same orientation, for 1 and 2 threads; and it recovers
// the outward normals.
TEST(Orient, RowOrderOfTheGraphDoesNotChangeTheResult) {
  const auto truth = test::analytic_cloud(Analytic::kTorus, 12000, 43, 0.002);
  std::vector<std::uint32_t> perm(truth.size());
  std::iota(perm.begin(), perm.end(), 0u);
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(44));  // seed 44
  const PointCloud shuffled = select_points(truth, perm);
  const auto est = estimate_normals(shuffled, {.k = 15, .threads = 2, .progress = {}});
  PointCloud in = shuffled;
  in.normals = est.normals;
  const KnnIndex index(in.positions);
  const KnnGraph ordered = knn_graph(index, {.k = 15, .threads = 2});
  ASSERT_EQ(ordered.order.size(), in.size());
  KnnGraph plain = ordered;
  plain.order.clear();
  const auto want = orient_normals_with_graph(in, plain, {.k = 15, .threads = 1, .progress = {}});
  for (int threads : {1, 2}) {
    const auto got = orient_normals_with_graph(in, ordered, {.k = 15, .threads = threads, .progress = {}});
    EXPECT_EQ(got.normals, want.normals) << threads;
    EXPECT_EQ(got.component, want.component);
    EXPECT_EQ(got.flipped, want.flipped);
    EXPECT_EQ(got.inconsistent_edges, want.inconsistent_edges);
  }
  std::size_t outward = 0;
  for (Eigen::Index i = 0; i < in.positions.cols(); ++i) outward += want.normals.col(i).dot(shuffled.normals.col(i)) > 0.0 ? 1 : 0;
  EXPECT_GT(outward, in.size() * 999 / 1000);
}

TEST(Orient, BadInputThrows) {
  PointCloud c = test::analytic_cloud(Analytic::kSphere, 100, 1);
  c.normals.col(5).setZero();
  EXPECT_THROW(orient_normals(c), Error);
  c.normals.resize(3, 0);
  EXPECT_THROW(orient_normals(c), Error);
  c = test::analytic_cloud(Analytic::kSphere, 100, 1);
  EXPECT_THROW(orient_normals(c, {.k = 1, .threads = 1, .progress = {}}), Error);
  EXPECT_THROW(orient_normals(c, {.k = 5, .max_normal_alignment = 2.0, .threads = 1, .progress = {}}), Error);
}

TEST(Normals, BitIdenticalForAnyThreadCount) {
  const auto truth = test::analytic_cloud(Analytic::kTorus, 30000, 77, 0.002);
  PointCloud in;
  in.positions = truth.positions;
  OrientedNormals ref;
  for (int threads : {1, 2, 3, 0}) {
    auto out = compute_oriented_normals(in, {.policy = NormalsPolicy::kEstimate, .k = 15, .threads = threads, .progress = {}});
    if (threads == 1) {
      ref = std::move(out);
      continue;
    }
    EXPECT_EQ(out.graph.indices, ref.graph.indices);
    EXPECT_EQ(out.cloud.normals, ref.cloud.normals) << threads;  // exact, not approximate
    EXPECT_EQ(out.estimate.confidence, ref.estimate.confidence);
    EXPECT_EQ(out.estimate.status, ref.estimate.status);
    EXPECT_EQ(out.orientation.component, ref.orientation.component);
    EXPECT_EQ(out.orientation.inconsistent_edges, ref.orientation.inconsistent_edges);
    EXPECT_EQ(out.orientation.flipped, ref.orientation.flipped);
  }
}

// A wider shared graph (graph_k > k) must not change the normals: estimation and orientation
// read only the first k of each row. Coordinates snapped to a coarse lattice make distance
// ties common, the case where a non-canonical kNN set at the k-th distance would differ.
TEST(Normals, WiderGraphGivesIdenticalNormals) {
  const auto truth = test::analytic_cloud(Analytic::kTorus, 20000, 91, 0.0);  // seed 91
  PointCloud in;
  in.positions = (truth.positions * 64.0).array().round().matrix() / 64.0;
  auto base = compute_oriented_normals(in, {.policy = NormalsPolicy::kEstimate, .k = 15, .threads = 2, .progress = {}});
  ASSERT_TRUE(base.index.has_value());
  EXPECT_EQ(base.index->size(), in.size());
  EXPECT_EQ(base.graph.k, 15u);
  for (std::size_t graph_k : {std::size_t{8}, std::size_t{15}, std::size_t{16}, std::size_t{32}}) {
    const auto wide = compute_oriented_normals(
        in, {.policy = NormalsPolicy::kEstimate, .k = 15, .graph_k = graph_k, .threads = 2, .progress = {}});
    ASSERT_EQ(wide.graph.k, std::max<std::size_t>(15, graph_k));
    EXPECT_EQ(wide.cloud.normals, base.cloud.normals) << graph_k;  // exact
    EXPECT_EQ(wide.estimate.confidence, base.estimate.confidence);
    EXPECT_EQ(wide.estimate.status, base.estimate.status);
    EXPECT_EQ(wide.orientation.component, base.orientation.component);
    EXPECT_EQ(wide.orientation.flipped, base.orientation.flipped);
    EXPECT_EQ(wide.orientation.inconsistent_edges, base.orientation.inconsistent_edges);
    // The graph's rows extend the k = 15 rows.
    const std::size_t kw = wide.graph.k;
    for (std::size_t i = 0; i < in.size(); i += 97) {
      for (std::size_t t = 0; t < 15; ++t) ASSERT_EQ(wide.graph.indices[i * kw + t], base.graph.indices[i * 15 + t]);
    }
  }
  // The lower-level entry points take a wider graph too.
  const auto wide_graph = knn_graph(*base.index, {.k = 24, .threads = 2});
  const auto est = estimate_normals_with_graph(in, wide_graph, {.k = 15, .threads = 1, .progress = {}});
  EXPECT_EQ(est.confidence, base.estimate.confidence);
  PointCloud unoriented = in;
  unoriented.normals = est.normals;
  const auto ori = orient_normals_with_graph(unoriented, wide_graph, {.k = 15, .threads = 1, .progress = {}});
  EXPECT_EQ(ori.normals, base.cloud.normals);
  EXPECT_THROW(estimate_normals_with_graph(in, wide_graph, {.k = 1, .threads = 1, .progress = {}}), Error);
}

// estimate_normals works on a spatially sorted copy of an unsorted cloud and maps the results
// back: it must equal, bit for bit, estimating on the cloud as given (the graph in the
// caller's order). Shuffled (seed 5), noisy open hemisphere (boundary points take the 2-ring
// path) and a lattice-snapped torus (distance ties).
TEST(Normals, SortedCopyIsBitIdenticalToTheGivenOrder) {
  for (const auto& [shape, noise, snap] : {std::tuple{Analytic::kHemisphere, 0.004, false}, std::tuple{Analytic::kTorus, 0.0, true}}) {
    const auto truth = test::analytic_cloud(shape, 12000, 17, noise);
    std::vector<std::uint32_t> perm(truth.size());
    std::iota(perm.begin(), perm.end(), 0u);
    std::shuffle(perm.begin(), perm.end(), std::mt19937_64(5));
    PointCloud in;
    in.positions = select_points(truth, perm).positions;
    if (snap) in.positions = (in.positions * 64.0).array().round().matrix() / 64.0;
    const KnnIndex index(in.positions);
    ASSERT_NE(index.spatial_order()[0] + 1, index.spatial_order()[1]);  // really unsorted
    const auto given = estimate_normals_with_graph(in, knn_graph(index, {.k = 15, .threads = 1}), {.k = 15, .threads = 1, .progress = {}});
    for (int threads : {1, 2}) {
      const auto fast = estimate_normals(in, {.k = 15, .threads = threads, .progress = {}});
      EXPECT_EQ(fast.normals, given.normals) << name(shape) << " threads " << threads;
      EXPECT_EQ(fast.confidence, given.confidence);
      EXPECT_EQ(fast.status, given.status);
      EXPECT_EQ(fast.flagged, given.flagged);
      EXPECT_EQ(fast.outliers, given.outliers);
    }
  }
}

// compute_oriented_normals on an unsorted cloud runs on the sorted copy and maps back: the
// estimate equals estimate_normals bit for bit, the graph equals knn_graph of the returned
// index, and (no exact ties on a noisy cloud) the oriented normals equal those computed on
// the sorted cloud itself, mapped back. Two equal spheres check the component tie rule.
TEST(Normals, OrientedNormalsOfAnUnsortedCloud) {
  const auto torus = test::analytic_cloud(Analytic::kTorus, 15000, 23, 0.002);  // seed 23
  const auto sphere = test::analytic_cloud(Analytic::kSphere, 3000, 24);         // seed 24
  PointCloud truth;
  truth.positions.resize(3, 21000);
  truth.normals.resize(3, 21000);
  truth.positions << torus.positions, sphere.positions.array() * 0.3 + 5.0, sphere.positions.array() * 0.3 - 5.0;
  truth.normals << torus.normals, sphere.normals, sphere.normals;
  std::vector<std::uint32_t> perm(truth.size());
  std::iota(perm.begin(), perm.end(), 0u);
  std::shuffle(perm.begin(), perm.end(), std::mt19937_64(8));  // seed 8
  const PointCloud shuffled_truth = select_points(truth, perm);
  PointCloud in;
  in.positions = shuffled_truth.positions;
  const auto out = compute_oriented_normals(in, {.policy = NormalsPolicy::kEstimate, .k = 15, .graph_k = 20, .threads = 2, .progress = {}});
  ASSERT_TRUE(out.index.has_value());
  const auto est = estimate_normals(in, {.k = 15, .threads = 1, .progress = {}});
  EXPECT_EQ(out.estimate.normals, est.normals);
  EXPECT_EQ(out.estimate.confidence, est.confidence);
  EXPECT_EQ(out.estimate.status, est.status);
  const auto graph = knn_graph(*out.index, {.k = 20, .threads = 1});
  EXPECT_EQ(out.graph.k, graph.k);
  EXPECT_EQ(out.graph.indices, graph.indices);
  EXPECT_EQ(out.graph.dist_sq, graph.dist_sq);
  EXPECT_EQ(out.graph.order, graph.order);
  std::size_t agree = 0;
  for (Eigen::Index i = 0; i < in.positions.cols(); ++i) agree += out.cloud.normals.col(i).dot(shuffled_truth.normals.col(i)) > 0.0 ? 1 : 0;
  EXPECT_EQ(agree, in.size());
  ASSERT_EQ(out.orientation.components, 3u);
  // The spheres tie in size: id 1 goes to the one holding the lower caller index.
  std::uint32_t first_sphere = 0;
  while (out.orientation.component[first_sphere] == 0) ++first_sphere;
  EXPECT_EQ(out.orientation.component[first_sphere], 1u);
  // Against the sorted cloud itself: the same signs everywhere; the normals differ at most
  // in the last bits (a 2-ring is summed in caller-index order here, sorted-index order there).
  const auto& order = out.index->spatial_order();
  const auto sorted = compute_oriented_normals(select_points(in, order), {.policy = NormalsPolicy::kEstimate, .k = 15, .threads = 1, .progress = {}});
  for (std::size_t s = 0; s < order.size(); ++s) {
    ASSERT_LT((out.cloud.normals.col(order[s]) - sorted.cloud.normals.col(static_cast<Eigen::Index>(s))).norm(), 1e-12) << s;
  }
  EXPECT_EQ(out.orientation.flipped, sorted.orientation.flipped);
}

TEST(Normals, PolicyAutoInputEstimate) {
  const auto truth = test::analytic_cloud(Analytic::kSphere, 2000, 3);
  PointCloud with = truth;
  with.normals *= 3.0;
  const auto a = compute_oriented_normals(with, {});
  EXPECT_FALSE(a.estimated);
  EXPECT_FALSE(a.index.has_value());
  EXPECT_EQ(a.graph.size(), 0u);
  EXPECT_TRUE(a.cloud.normals.isApprox(truth.normals, 1e-14));
  EXPECT_EQ(a.cloud.attributes.count("confidence"), 0u);

  PointCloud without;
  without.positions = truth.positions;
  const auto b = compute_oriented_normals(without, {});
  EXPECT_TRUE(b.estimated);
  ASSERT_EQ(b.cloud.attributes.at("confidence").size(), 2000u);
  ASSERT_EQ(b.cloud.attributes.at("normal_status").size(), 2000u);
  for (Eigen::Index i = 0; i < 2000; ++i) ASSERT_GT(b.cloud.normals.col(i).dot(truth.normals.col(i)), 0.9);

  EXPECT_THROW(compute_oriented_normals(without, {.policy = NormalsPolicy::kInput, .k = 15, .threads = 0, .progress = {}}),
               Error);
  PointCloud inward = truth;
  inward.normals *= -1.0;
  const auto c = compute_oriented_normals(inward, {.policy = NormalsPolicy::kEstimate, .k = 15, .threads = 0, .progress = {}});
  EXPECT_TRUE(c.estimated);
  EXPECT_GT(c.cloud.normals.col(0).dot(truth.normals.col(0)), 0.9);
  // auto falls back to estimation when an input normal is unusable; input refuses it.
  PointCloud broken = truth;
  broken.normals.col(7).setZero();
  EXPECT_TRUE(compute_oriented_normals(broken, {}).estimated);
  EXPECT_THROW(compute_oriented_normals(broken, {.policy = NormalsPolicy::kInput, .k = 15, .threads = 0, .progress = {}}),
               Error);
  EXPECT_EQ(with_oriented_normals(without).normals, b.cloud.normals);

  EXPECT_EQ(parse_normals_policy("estimate"), NormalsPolicy::kEstimate);
  EXPECT_EQ(parse_normals_policy("bogus"), std::nullopt);
  EXPECT_EQ(to_string(NormalsPolicy::kInput), "input");
}

}  // namespace
}  // namespace tessera
