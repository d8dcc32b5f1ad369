// LDT on the synthetic shapes (issue 6): topology must be exact, every sample used, the
// surface within 1% of the diagonal of the truth mesh; uniform and noisy samples with
// measured upper bounds on spurious boundary loops; determinism across thread counts.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <random>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

constexpr std::uint64_t kSeed = 7;

struct LdtRun {
  LdtResult result;
  MeshStats stats;
};

LdtRun run(Shape shape, std::size_t n, Distribution dist, double noise = 0.0, LdtOptions options = {}) {
  const PointCloud cloud = sample_shape(shape, {.n = n, .seed = kSeed, .noise = noise, .distribution = dist});
  LdtRun r{reconstruct_ldt(cloud, options), {}};
  r.stats = mesh_stats(r.result.mesh);
  return r;
}

void expect_exact(Shape shape, std::size_t n) {
  SCOPED_TRACE(std::string(to_string(shape)) + " n=" + std::to_string(n) + " seed=" + std::to_string(kSeed));
  const LdtRun r = run(shape, n, Distribution::kBlueNoise);
  const ExpectedTopology want = expected_topology(shape);
  const MeshStats& s = r.stats;
  EXPECT_TRUE(s.manifold);
  EXPECT_EQ(s.nonmanifold_edges, 0u);
  EXPECT_EQ(s.nonmanifold_vertices, 0u);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_EQ(s.isolated_vertices, 0u) << "every sample must be a vertex";
  EXPECT_EQ(s.vertices, n);
  EXPECT_EQ(static_cast<int>(s.components), want.components);
  EXPECT_EQ(static_cast<int>(s.genus), want.genus);
  EXPECT_EQ(static_cast<int>(s.boundary_loops), want.boundary_loops);
  EXPECT_TRUE(r.result.orientable);
  EXPECT_EQ(r.result.stats.faces, s.faces);
  EXPECT_EQ(r.result.stats.duplicates, 0u);
  const DistanceStats d = surface_distance(r.result.mesh, truth_mesh(shape), {.samples = 40000, .seed = 1});
  EXPECT_LT(d.hausdorff_relative, 0.01);
  std::printf("%-16s n=%-6zu faces=%zu loops=%zu hausdorff=%.5f chamfer=%.6f (of diagonal) added_back=%zu holes=%zu\n",
              std::string(to_string(shape)).c_str(), n, s.faces, s.boundary_loops, d.hausdorff_relative,
              d.chamfer_relative, r.result.stats.added_back, r.result.stats.holes_filled);
}

const Shape kExactShapes[] = {Shape::kSphere,      Shape::kEllipsoid,    Shape::kTorus,         Shape::kDoubleTorus,
                              Shape::kThreeRings,  Shape::kKnottedTorus, Shape::kHemisphere,    Shape::kOpenCylinder,
                              Shape::kDisc,        Shape::kPlaneWithHoles};

TEST(LdtSynthetic, BlueNoise5k) {
  for (Shape s : kExactShapes) expect_exact(s, 5000);
}

TEST(LdtSynthetic, BlueNoise20k) {
  for (Shape s : kExactShapes) expect_exact(s, 20000);
}

// ~8 s on a quiet machine (19 s under load): part of `make test`, as issue 6 asks.
TEST(LdtSynthetic, BlueNoise100k) {
  for (Shape s : kExactShapes) expect_exact(s, 100000);
}

TEST(LdtSynthetic, CubeIsClosedGenus0) {
  for (std::size_t n : {5000u, 20000u}) {
    SCOPED_TRACE("cube n=" + std::to_string(n));
    const LdtRun r = run(Shape::kCube, n, Distribution::kBlueNoise);
    EXPECT_TRUE(r.stats.manifold);
    EXPECT_TRUE(r.stats.consistently_oriented);
    EXPECT_EQ(r.stats.components, 1u);
    EXPECT_EQ(r.stats.boundary_loops, 0u);
    EXPECT_EQ(r.stats.genus, 0);
    EXPECT_EQ(r.stats.isolated_vertices, 0u);
  }
}

TEST(LdtSynthetic, MobiusIsManifoldOneLoopNonOrientable) {
  for (std::size_t n : {5000u, 20000u}) {
    SCOPED_TRACE("mobius n=" + std::to_string(n));
    const LdtRun r = run(Shape::kMobius, n, Distribution::kBlueNoise);
    EXPECT_TRUE(r.stats.manifold);
    EXPECT_EQ(r.stats.components, 1u);
    EXPECT_EQ(r.stats.boundary_loops, 1u);
    EXPECT_FALSE(r.result.orientable) << "the normal flip across the seam must be reported";
    EXPECT_GT(r.result.stats.orientation_conflicts, 0u);
    EXPECT_EQ(r.stats.isolated_vertices, 0u);
  }
}

// Measured upper bounds (seed 7, 5000 points) on boundary loops beyond the shape's own,
// components beyond the expected, and unused points. A regression breaks them.
struct Bound {
  Shape shape;
  int extra_loops;
  int extra_components;
  int unused;
};

void expect_bounded(Distribution dist, double noise, const std::vector<Bound>& bounds) {
  for (const Bound& b : bounds) {
    SCOPED_TRACE(std::string(to_string(b.shape)) + " " + std::string(to_string(dist)) + " noise " + std::to_string(noise));
    const LdtRun r = run(b.shape, 5000, dist, noise);
    const ExpectedTopology want = expected_topology(b.shape);
    const MeshStats& s = r.stats;
    std::printf("%-16s %-10s noise=%.3f loops=%zu (want %d) components=%zu genus=%ld unused=%zu\n",
                std::string(to_string(b.shape)).c_str(), std::string(to_string(dist)).c_str(), noise, s.boundary_loops,
                want.boundary_loops, s.components, s.genus, s.isolated_vertices);
    EXPECT_TRUE(s.manifold);
    EXPECT_TRUE(s.consistently_oriented);
    EXPECT_EQ(static_cast<int>(s.genus), want.genus);
    EXPECT_LE(static_cast<int>(s.boundary_loops), want.boundary_loops + b.extra_loops);
    EXPECT_GE(static_cast<int>(s.boundary_loops), want.boundary_loops);
    EXPECT_LE(static_cast<int>(s.components), want.components + b.extra_components);
    EXPECT_LE(static_cast<int>(s.isolated_vertices), b.unused);
  }
}

TEST(LdtSynthetic, UniformSamplingBounded) {
  // Measured: every shape exact, one unused sample on the plane with holes.
  expect_bounded(Distribution::kUniform, 0.0,
                 {{Shape::kSphere, 0, 0, 0},        {Shape::kEllipsoid, 0, 0, 0},    {Shape::kTorus, 0, 0, 0},
                  {Shape::kDoubleTorus, 0, 0, 0},   {Shape::kThreeRings, 0, 0, 0},   {Shape::kKnottedTorus, 0, 0, 0},
                  {Shape::kHemisphere, 0, 0, 0},    {Shape::kOpenCylinder, 0, 0, 0}, {Shape::kDisc, 0, 0, 0},
                  {Shape::kPlaneWithHoles, 0, 0, 1}});
}

TEST(LdtSynthetic, NoisySamplingBounded) {
  // Measured: every shape exact; the disc leaves one sample at its noisy rim unused (the
  // small flap there, a component with its own loop before repair step I, now joins).
  expect_bounded(Distribution::kBlueNoise, 0.002,
                 {{Shape::kSphere, 0, 0, 0},        {Shape::kEllipsoid, 0, 0, 0},    {Shape::kTorus, 0, 0, 0},
                  {Shape::kDoubleTorus, 0, 0, 0},   {Shape::kThreeRings, 0, 0, 0},   {Shape::kKnottedTorus, 0, 0, 0},
                  {Shape::kHemisphere, 0, 0, 0},    {Shape::kOpenCylinder, 0, 0, 0}, {Shape::kDisc, 0, 0, 1},
                  {Shape::kPlaneWithHoles, 0, 0, 0}});
}

TEST(LdtSynthetic, IdenticalForAnyThreadCount) {
  const PointCloud cloud = sample_shape(Shape::kKnottedTorus, {.n = 20000, .seed = kSeed, .noise = 0.002,
                                                                .distribution = Distribution::kUniform});
  const LdtResult one = reconstruct_ldt(cloud, {.threads = 1, .progress = {}});
  for (int threads : {2, 3, 8}) {
    const LdtResult other = reconstruct_ldt(cloud, {.threads = threads, .progress = {}});
    EXPECT_EQ(one.mesh.triangles, other.mesh.triangles) << "threads " << threads;
    EXPECT_EQ(one.status, other.status) << "threads " << threads;
    EXPECT_EQ(one.stats.added_back, other.stats.added_back);
  }
}

TEST(LdtSynthetic, PaperParametersStayAvailable) {
  // The dissertation's rules (nearest-sample spacing, m = 2 Euclidean, √5.83 anisotropic,
  // eq. 6.23) run and give an oriented manifold; their topology is measured in docs/ldt.md.
  for (LdtOptions o : {LdtOptions{.metric = LdtMetric::kEuclidean, .spacing = SpacingRule::kNearest, .multiplier = 2.0, .progress = {}},
                       LdtOptions{.metric = LdtMetric::kAnisotropic, .spacing = SpacingRule::kNearest,
                                  .multiplier = std::sqrt(5.83), .normal_angle_pruning = true, .progress = {}}}) {
    const LdtRun r = run(Shape::kTorus, 5000, Distribution::kBlueNoise, 0.0, o);
    EXPECT_TRUE(r.stats.manifold);
    EXPECT_TRUE(r.stats.consistently_oriented);
    EXPECT_EQ(r.stats.genus, 1);
    EXPECT_DOUBLE_EQ(r.result.multiplier, o.multiplier);
  }
}

TEST(LdtSynthetic, DuplicatesAreSkippedAndReported) {
  PointCloud cloud = sample_shape(Shape::kSphere, {.n = 3000, .seed = kSeed});
  const Eigen::Index n = cloud.positions.cols();
  // Append exact copies of every 10th point and near-coincident copies of every 7th.
  std::vector<Eigen::Index> extra;
  for (Eigen::Index i = 0; i < n; i += 10) extra.push_back(i);
  const std::size_t exact = extra.size();
  for (Eigen::Index i = 3; i < n; i += 7) extra.push_back(i);
  cloud.positions.conservativeResize(3, n + static_cast<Eigen::Index>(extra.size()));
  cloud.normals.conservativeResize(3, n + static_cast<Eigen::Index>(extra.size()));
  for (std::size_t j = 0; j < extra.size(); ++j) {
    const Eigen::Index dst = n + static_cast<Eigen::Index>(j);
    cloud.positions.col(dst) = cloud.positions.col(extra[j]);
    if (j >= exact) cloud.positions.col(dst) += Eigen::Vector3d(1e-7, -1e-7, 1e-7);
    cloud.normals.col(dst) = cloud.normals.col(extra[j]);
  }
  const LdtResult r = reconstruct_ldt(cloud);
  EXPECT_EQ(r.stats.duplicates, extra.size());
  for (std::size_t j = 0; j < extra.size(); ++j) {
    const std::size_t dst = static_cast<std::size_t>(n) + j;
    EXPECT_EQ(r.status[dst], PointStatus::kDuplicate);
    EXPECT_EQ(r.representative[dst], static_cast<std::uint32_t>(extra[j]));
  }
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_EQ(s.boundary_loops, 0u);
  EXPECT_EQ(s.genus, 0);
  EXPECT_EQ(s.isolated_vertices, extra.size());  // exactly the duplicates are unused
  for (Eigen::Index i = 0; i < r.mesh.vertices.size(); ++i) EXPECT_TRUE(std::isfinite(r.mesh.vertices.data()[i]));
}

TEST(LdtSynthetic, RejectsBadInput) {
  PointCloud cloud = sample_shape(Shape::kSphere, {.n = 100, .seed = kSeed});
  PointCloud no_normals = cloud;
  no_normals.normals.resize(3, 0);
  EXPECT_THROW(reconstruct_ldt(no_normals), Error);
  EXPECT_THROW(reconstruct_ldt(cloud, LdtOptions{.multiplier = 0.5, .progress = {}}), Error);
  EXPECT_THROW(reconstruct_ldt(cloud, LdtOptions{.max_hole_edges = 2, .progress = {}}), Error);
  PointCloud tiny;
  tiny.positions = Eigen::Matrix3Xd::Zero(3, 2);
  tiny.normals = Eigen::Matrix3Xd::Zero(3, 2);
  tiny.normals.row(2).setOnes();
  try {
    reconstruct_ldt(tiny);
    FAIL() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kDegenerate);
  }
}

TEST(LdtSynthetic, AllCoincidentOrCollinearNeverCrashes) {
  PointCloud c;
  c.positions = Eigen::Matrix3Xd::Zero(3, 50);
  c.normals = Eigen::Matrix3Xd::Zero(3, 50);
  c.normals.row(2).setOnes();
  LdtResult r = reconstruct_ldt(c);
  EXPECT_EQ(r.mesh.triangles.size(), 0u);
  EXPECT_NE(r.status[0], PointStatus::kDuplicate);  // the lowest index represents the cluster
  for (PointStatus st : r.status) EXPECT_TRUE(st == PointStatus::kDuplicate || st == PointStatus::kDegenerate);
  EXPECT_GT(r.stats.duplicates, 0u);
  for (int i = 0; i < 50; ++i) c.positions(0, i) = i;  // a line along x, normals +z
  r = reconstruct_ldt(c);
  EXPECT_EQ(r.mesh.triangles.size(), 0u);
  EXPECT_EQ(r.stats.duplicates, 0u);
}

}  // namespace
}  // namespace tessera

namespace tessera {
namespace {

TEST(LdtSynthetic, ScaleSpacePassKeepsPositionsAndTopology) {
  // 0.5% noise breaks many local fans; the scale-space pass meshes a smoothed copy and must
  // return the original positions with a closed genus-1 surface.
  const PointCloud cloud = sample_shape(Shape::kTorus, {.n = 8000, .seed = kSeed, .noise = 0.005});
  LdtOptions o;
  o.smoothing_iterations = 2;
  const LdtResult r = reconstruct_ldt(cloud, o);
  EXPECT_EQ(r.mesh.vertices, cloud.positions);
  const MeshStats s = mesh_stats(r.mesh);
  std::printf("torus 8000 noise 0.005 smooth 2: loops=%zu components=%zu genus=%ld unused=%zu\n", s.boundary_loops,
              s.components, s.genus, s.isolated_vertices);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_EQ(s.genus, 1);
  EXPECT_EQ(s.components, 1u);
  EXPECT_LE(s.boundary_loops, 2u);
  ASSERT_FALSE(r.stage_seconds.empty());
  EXPECT_EQ(r.stage_seconds.front().first, "ldt.smooth");
}

namespace {

// Oriented triangles as canonical tuples (rotated so the smallest id comes first), sorted.
std::vector<std::array<std::uint32_t, 3>> canonical(const std::vector<Triangle>& tris) {
  std::vector<std::array<std::uint32_t, 3>> out;
  for (const Triangle& t : tris) {
    std::array<std::uint32_t, 3> a{t[0], t[1], t[2]};
    std::rotate(a.begin(), std::min_element(a.begin(), a.end()), a.end());
    out.push_back(a);
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST(LdtSynthetic, SameMeshWhateverTheInputOrder) {
  const PointCloud cloud = sample_shape(Shape::kKnottedTorus, {.n = 5000, .seed = kSeed});
  const auto n = static_cast<std::size_t>(cloud.positions.cols());
  std::vector<std::uint32_t> perm(n);
  std::iota(perm.begin(), perm.end(), 0u);
  std::mt19937 rng(11);
  std::shuffle(perm.begin(), perm.end(), rng);
  PointCloud shuffled;
  shuffled.positions.resize(3, cloud.positions.cols());
  shuffled.normals.resize(3, cloud.positions.cols());
  for (std::size_t i = 0; i < n; ++i) {
    shuffled.positions.col(static_cast<Eigen::Index>(i)) = cloud.positions.col(perm[i]);
    shuffled.normals.col(static_cast<Eigen::Index>(i)) = cloud.normals.col(perm[i]);
  }
  const LdtResult a = reconstruct_ldt(cloud);
  const LdtResult b = reconstruct_ldt(shuffled);
  std::vector<Triangle> mapped = b.mesh.triangles;
  for (Triangle& t : mapped) {
    for (auto& v : t) v = perm[v];
  }
  ASSERT_GT(a.mesh.triangles.size(), 9000u);
  EXPECT_EQ(canonical(a.mesh.triangles), canonical(mapped));
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(b.status[i], a.status[perm[i]]);
}

TEST(LdtSynthetic, ReusedNeighbourhoodsGiveTheSameMesh) {
  const PointCloud cloud = sample_shape(Shape::kTorus, {.n = 4000, .seed = kSeed});
  const LdtResult fresh = reconstruct_ldt(cloud);
  const KnnIndex index(cloud.positions);
  // Longer rows than knn (the first knn are used) and shorter ones (radius queries complete them).
  for (const std::size_t k : {std::size_t{40}, std::size_t{12}}) {
    SCOPED_TRACE("graph k = " + std::to_string(k));
    const KnnGraph graph = knn_graph(index, {.k = k});
    const LdtResult reused = reconstruct_ldt(cloud, {}, {.index = &index, .graph = &graph});
    EXPECT_EQ(canonical(fresh.mesh.triangles), canonical(reused.mesh.triangles));
    EXPECT_EQ(fresh.status, reused.status);
  }
  const KnnGraph graph = knn_graph(index, {.k = 8});
  EXPECT_THROW(reconstruct_ldt(cloud, {}, {.index = &index, .graph = nullptr}), Error);
  const KnnIndex other(cloud.positions.leftCols(100));
  EXPECT_THROW(reconstruct_ldt(cloud, {}, {.index = &other, .graph = &graph}), Error);
}

TEST(LdtSynthetic, ExactGridIsTriangulatedWithoutCracks) {
  // A scanner-like square grid: every cell is cocircular, and each corner must pick the same
  // diagonal (local_delaunay's shared tie rule) or the cell stays a hole.
  constexpr int kSide = 30;
  PointCloud cloud;
  cloud.positions.resize(3, kSide * kSide);
  cloud.normals.resize(3, kSide * kSide);
  for (int i = 0; i < kSide; ++i) {
    for (int j = 0; j < kSide; ++j) {
      cloud.positions.col(i * kSide + j) = Eigen::Vector3d(0.1 * i, 0.1 * j, 0.0);
      cloud.normals.col(i * kSide + j) = Eigen::Vector3d::UnitZ();
    }
  }
  const LdtResult r = reconstruct_ldt(cloud);
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_EQ(s.faces, 2u * (kSide - 1) * (kSide - 1));
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.boundary_loops, 1u);
  EXPECT_EQ(s.genus, 0);
  EXPECT_EQ(s.degenerate_faces, 0u);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_EQ(r.stats.triangles_seen_by_3, s.faces) << "every cell agreed on by its three corners";
}

}  // namespace
}  // namespace tessera
