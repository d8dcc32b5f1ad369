// mesh_stats has a parallel fast path for edge-manifold, consistently oriented meshes and a
// general half-edge path for any face soup. The general path is the oracle: on every mesh
// below both must report the same numbers, for any thread count.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "eval/mesh_stats_detail.hpp"
#include "eval/test_meshes.hpp"
#include "tessera/eval/mesh_stats.hpp"

namespace tessera {
namespace {

std::string describe(const MeshStats& s) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "V %zu iso %zu F %zu degen %zu dup %zu E %zu bE %zu nmE %zu nmV %zu loops %zu comps %zu chi %ld g %ld "
                "man %d cons %d orient %d angle %.17g p01 %.17g share %.17g",
                s.vertices, s.isolated_vertices, s.faces, s.degenerate_faces, s.duplicate_faces, s.edges,
                s.boundary_edges, s.nonmanifold_edges, s.nonmanifold_vertices, s.boundary_loops, s.components,
                s.euler_characteristic, s.genus, s.manifold, s.consistently_oriented, s.orientable, s.min_angle_deg,
                s.min_angle_p01_deg, s.share_min_angle_under_10deg);
  std::string out = buf;
  for (const ComponentStats& c : s.per_component) {
    std::snprintf(buf, sizeof buf, " [V %zu E %zu F %zu chi %ld b %zu g %ld o %d]", c.vertices, c.edges, c.faces,
                  c.euler_characteristic, c.boundary_loops, c.genus, c.orientable);
    out += buf;
  }
  return out;
}

void expect_paths_agree(const TriangleMesh& mesh, const std::string& what) {
  const std::string oracle = describe(detail::mesh_stats_impl(mesh, {.threads = 1}, false));
  for (int threads : {1, 2}) {
    EXPECT_EQ(describe(detail::mesh_stats_impl(mesh, {.threads = threads}, true)), oracle)
        << what << ", " << threads << " threads";
  }
  EXPECT_EQ(describe(mesh_stats(mesh)), oracle) << what;
}

/// Same mesh, vertex ids permuted and faces shuffled (seeded): counts must not change.
TriangleMesh shuffled(const TriangleMesh& mesh, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint32_t> perm(mesh.num_vertices());
  std::iota(perm.begin(), perm.end(), 0u);
  std::shuffle(perm.begin(), perm.end(), rng);
  TriangleMesh out;
  out.vertices.resize(3, mesh.vertices.cols());
  for (std::size_t v = 0; v < perm.size(); ++v) out.vertices.col(perm[v]) = mesh.vertices.col(static_cast<Eigen::Index>(v));
  out.triangles = mesh.triangles;
  for (Triangle& t : out.triangles) {
    for (auto& v : t) v = perm[v];
  }
  std::shuffle(out.triangles.begin(), out.triangles.end(), rng);
  return out;
}

TEST(MeshStatsPaths, CleanMeshes) {
  const std::vector<std::pair<std::string, TriangleMesh>> meshes = {
      {"tetrahedron", test::tetrahedron()},
      {"cube", test::cube()},
      {"torus 24x16", test::torus_grid(24, 16)},
      {"disc", test::disc(12)},
      {"annulus", test::annulus(10)},
      {"icosphere", test::icosphere(3)},
      {"cube + torus", test::join(test::cube(), test::torus_grid(8, 6))},
      {"two discs", test::join(test::disc(7), test::disc(9))},
  };
  for (const auto& [name, mesh] : meshes) {
    expect_paths_agree(mesh, name);
    expect_paths_agree(shuffled(mesh, 7), name + " shuffled (seed 7)");
  }
}

TEST(MeshStatsPaths, PinchesDuplicatesDegenerateAndIsolated) {
  // Two cubes sharing one corner: the shared vertex has two fans (a pinch).
  TriangleMesh pinch = test::join(test::cube(), test::cube(Eigen::Vector3d(1.0, 1.0, 1.0)));
  // Glue: corner (1,1,1) is vertex 7 of the first cube and vertex 8 (the second's 0); 8 is
  // left isolated.
  for (Triangle& t : pinch.triangles) {
    for (auto& v : t) {
      if (v == 8) v = 7;
    }
  }
  expect_paths_agree(pinch, "two cubes sharing a corner (plus an isolated vertex)");
  // A reversed copy of one face of a disc: every edge of the pair has the two faces in
  // opposite directions (clean), and the later one is a duplicate.
  TriangleMesh dup = test::disc(10);
  dup.triangles.push_back({dup.triangles[3][0], dup.triangles[3][2], dup.triangles[3][1]});
  expect_paths_agree(dup, "disc with a reversed duplicate face");
  // A lone triangle with a reversed duplicate (a closed two-face "pillow").
  expect_paths_agree(test::make_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}, {0, 2, 1}}), "pillow");
  // Zero-area faces take part in topology but not in the angles.
  TriangleMesh flat = test::make_mesh({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {1, 1, 0}}, {{0, 1, 3}, {1, 2, 3}, {0, 2, 1}});
  expect_paths_agree(flat, "a sliver of zero area");
  // Only a zero-area face: no angle statistics.
  expect_paths_agree(test::make_mesh({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {{0, 1, 2}}), "one zero-area face");
}

TEST(MeshStatsPaths, MeshesTheFastPathRefuses) {
  // Three faces on one edge, a flipped face, a repeated index: the general path runs.
  TriangleMesh fin = test::disc(8);
  fin.vertices.conservativeResize(3, fin.vertices.cols() + 1);
  fin.vertices.col(fin.vertices.cols() - 1) = Eigen::Vector3d(0.2, 0.1, 1.0);
  fin.triangles.push_back({fin.triangles[0][0], fin.triangles[0][1], static_cast<std::uint32_t>(fin.vertices.cols() - 1)});
  expect_paths_agree(fin, "fin: an edge with three faces");
  TriangleMesh flipped = test::torus_grid(10, 8);
  std::swap(flipped.triangles[5][1], flipped.triangles[5][2]);
  expect_paths_agree(flipped, "torus with one flipped face");
  TriangleMesh repeated = test::cube();
  repeated.triangles.push_back({1, 1, 2});
  expect_paths_agree(repeated, "cube plus a face with a repeated index");
  expect_paths_agree(test::mobius(12), "Moebius strip");
}

// Random soups cut from a torus grid: faces deleted (holes, pinches, fragments), some flipped
// (inconsistent orientation: the general path), some reversed-duplicated. Seeds printed.
TEST(MeshStatsPaths, RandomDamage) {
  const TriangleMesh base = test::torus_grid(30, 20);
  for (unsigned seed = 1; seed <= 40; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> uni(0.0, 1.0);
    const double drop = 0.05 + 0.5 * uni(rng);
    const bool flips = seed % 3 == 0, dups = seed % 4 == 0;
    TriangleMesh mesh = base;
    mesh.triangles.clear();
    for (const Triangle& t : base.triangles) {
      if (uni(rng) < drop) continue;
      Triangle f = t;
      if (flips && uni(rng) < 0.02) std::swap(f[1], f[2]);
      mesh.triangles.push_back(f);
      if (dups && uni(rng) < 0.02) mesh.triangles.push_back({t[0], t[2], t[1]});
    }
    expect_paths_agree(shuffled(mesh, seed), "torus damage, seed " + std::to_string(seed));
  }
}

}  // namespace
}  // namespace tessera
