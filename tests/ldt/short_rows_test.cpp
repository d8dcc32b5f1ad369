// LDT steps 1–2 without a stored K-row (issue 6): a reused graph shorter than knn, one as
// long, one longer, and LDT's own graph must all give the same result, bit for bit, for every
// rule those steps have: duplicate clusters larger than the short rows (the K-row is fetched
// from the kd-tree), both spacing rules and metrics, a spacing neighbourhood longer than the
// short rows, a cut at max_candidates, complete_candidates off, and the whole-ball completion.
// A graph at least knn long is read exactly as the stored-row implementation read it.

#include <gtest/gtest.h>

#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

constexpr std::uint64_t kSeed = 21;

// A torus with clusters of 24 near-coincident copies (more than the short rows hold), exact
// copies of other points, and
// a shuffled order (the reused graph's ids then differ from LDT's spatial ones, so ties are
// ranked by the caller's index).
PointCloud cloud_with_clusters() {
  PointCloud base = sample_shape(Shape::kTorus, {.n = 6000, .seed = kSeed, .noise = 0.002, .distribution = Distribution::kUniform});
  const Eigen::Index n = base.positions.cols();
  std::vector<Eigen::Index> from;
  for (Eigen::Index i = 0; i < n; i += 250) {
    for (int c = 0; c < 24; ++c) from.push_back(i);
  }
  for (Eigen::Index i = 5; i < n; i += 9) from.push_back(i);
  const auto total = n + static_cast<Eigen::Index>(from.size());
  PointCloud all;
  all.positions.resize(3, total);
  all.normals.resize(3, total);
  all.positions.leftCols(n) = base.positions;
  all.normals.leftCols(n) = base.normals;
  for (std::size_t j = 0; j < from.size(); ++j) {
    const Eigen::Index dst = n + static_cast<Eigen::Index>(j);
    all.positions.col(dst) = base.positions.col(from[j]);
    // Cluster copies a few 1e-14 apart: duplicates still (within 1e-12 of the diagonal),
    // but ranked by distance, so the lowest index is often beyond a short row.
    if (j < 24 * 24) all.positions.col(dst) += Eigen::Vector3d(4e-14 * static_cast<double>(j % 5), 0.0, 3e-14 * static_cast<double>(j % 3));
    all.normals.col(dst) = base.normals.col(from[j]);
  }
  std::vector<Eigen::Index> perm(static_cast<std::size_t>(total));
  std::iota(perm.begin(), perm.end(), Eigen::Index{0});
  std::mt19937 rng(kSeed);
  std::shuffle(perm.begin(), perm.end(), rng);
  PointCloud out;
  out.positions.resize(3, total);
  out.normals.resize(3, total);
  for (Eigen::Index i = 0; i < total; ++i) {
    out.positions.col(i) = all.positions.col(perm[static_cast<std::size_t>(i)]);
    out.normals.col(i) = all.normals.col(perm[static_cast<std::size_t>(i)]);
  }
  return out;
}

void expect_same(const LdtResult& a, const LdtResult& b) {
  EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.representative, b.representative);
  const LdtStats &s = a.stats, &t = b.stats;
  EXPECT_EQ(s.duplicates, t.duplicates);
  EXPECT_EQ(s.degenerate, t.degenerate);
  EXPECT_EQ(s.candidates, t.candidates);
  EXPECT_EQ(s.truncated_candidates, t.truncated_candidates);
  EXPECT_EQ(s.triangles_seen_by_3, t.triangles_seen_by_3);
  EXPECT_EQ(s.triangles_seen_by_2, t.triangles_seen_by_2);
  EXPECT_EQ(s.triangles_seen_by_1, t.triangles_seen_by_1);
  EXPECT_EQ(s.open_cells, t.open_cells);
  EXPECT_EQ(s.faces, t.faces);
}

struct Variant {
  std::string name;
  LdtOptions options;
};

TEST(LdtShortRows, EveryRowLengthGivesTheSameResult) {
  const PointCloud cloud = cloud_with_clusters();
  const KnnIndex index(cloud.positions);
  std::vector<Variant> variants;
  auto with = [](void (*set)(LdtOptions&)) {
    LdtOptions o;
    set(o);
    return o;
  };
  variants.push_back({"defaults", {}});
  variants.push_back({"nearest anisotropic", with([](LdtOptions& o) { o.spacing = SpacingRule::kNearest; })});
  variants.push_back({"nearest euclidean", with([](LdtOptions& o) {
                        o.metric = LdtMetric::kEuclidean;
                        o.spacing = SpacingRule::kNearest;
                        o.multiplier = 2.0;
                      })});
  variants.push_back({"median of 20", with([](LdtOptions& o) { o.spacing_neighbors = 20; })});
  variants.push_back({"cut at 8 of knn 12", with([](LdtOptions& o) {
                        o.knn = 12;
                        o.max_candidates = 8;
                      })});
  variants.push_back({"knn 10, incomplete", with([](LdtOptions& o) {
                        o.knn = 10;
                        o.complete_candidates = false;
                      })});
  variants.push_back({"knn 6, whole balls", with([](LdtOptions& o) {
                        o.multiplier = 3.0;
                        o.knn = 6;
                      })});
  variants.push_back({"pruning", with([](LdtOptions& o) { o.normal_angle_pruning = true; })});
  std::size_t duplicates = 0, truncated = 0;
  for (const Variant& v : variants) {
    SCOPED_TRACE(v.name + " (seed " + std::to_string(kSeed) + ")");
    LdtOptions one = v.options;
    one.threads = 1;
    const LdtResult own = reconstruct_ldt(cloud, one);
    duplicates = std::max(duplicates, own.stats.duplicates);
    truncated = std::max(truncated, own.stats.truncated_candidates);
    for (const std::size_t k : {std::size_t{3}, std::size_t{15}, std::size_t{40}}) {
      SCOPED_TRACE("graph k = " + std::to_string(k));
      const KnnGraph graph = knn_graph(index, {.k = k, .distances = false});
      LdtOptions two = v.options;
      two.threads = 2;
      expect_same(own, reconstruct_ldt(cloud, two, {.index = &index, .graph = &graph}));
    }
  }
  // The cases the test is for did occur.
  EXPECT_GT(duplicates, 24u * 20u);
  EXPECT_GT(truncated, 0u);
}

TEST(LdtShortRows, PipelineMatchesReconstructLdtOnItsNormals) {
  // The pipeline reuses the normals' k = 15 graph; reconstruct_ldt on the same oriented
  // normals builds its own: same mesh.
  PointCloud cloud = sample_shape(Shape::kKnottedTorus, {.n = 8000, .seed = kSeed});
  cloud.normals.resize(3, 0);
  LdtPipelineOptions po;
  po.normals = NormalsPolicy::kEstimate;
  po.ldt.threads = 2;
  const LdtPipelineResult piped = reconstruct_ldt_from_points(cloud, po);
  ASSERT_TRUE(piped.normals_estimated);
  PointCloud with_normals = cloud;
  with_normals.normals = piped.ldt.mesh.normals;
  LdtOptions one;
  one.threads = 1;
  const LdtResult direct = reconstruct_ldt(with_normals, one);
  expect_same(piped.ldt, direct);
  EXPECT_GT(direct.stats.faces, 15000u);
}

TEST(LdtShortRows, FarOutlierTakesTheKdTreeBallsAndGivesTheSameResult) {
  // One sample a million radii away: one grid would put the torus into a handful of cells,
  // so the balls are searched with the kd-tree instead (reused index, ids mapped; own index).
  PointCloud cloud = sample_shape(Shape::kTorus, {.n = 5000, .seed = kSeed});
  cloud.positions.col(17) = Eigen::Vector3d(1e6, -1e6, 1e6);
  const KnnIndex index(cloud.positions);
  LdtOptions one;
  one.threads = 1;
  const LdtResult own = reconstruct_ldt(cloud, one);
  EXPECT_GT(own.stats.faces, 9000u);
  EXPECT_NE(own.status[17], PointStatus::kInterior);
  for (const std::size_t k : {std::size_t{15}, std::size_t{40}}) {
    SCOPED_TRACE("graph k = " + std::to_string(k));
    const KnnGraph graph = knn_graph(index, {.k = k, .distances = false});
    LdtOptions two;
    two.threads = 2;
    expect_same(own, reconstruct_ldt(cloud, two, {.index = &index, .graph = &graph}));
  }
}

}  // namespace
}  // namespace tessera
