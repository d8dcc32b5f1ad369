#include "tessera/eval/mesh_stats.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <set>

#include "eval/test_meshes.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

using test::make_mesh;

void expect_closed_manifold(const MeshStats& s) {
  EXPECT_TRUE(s.manifold);
  EXPECT_EQ(s.boundary_edges, 0u);
  EXPECT_EQ(s.boundary_loops, 0u);
  EXPECT_EQ(s.nonmanifold_edges, 0u);
  EXPECT_EQ(s.nonmanifold_vertices, 0u);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_TRUE(s.orientable);
  EXPECT_EQ(s.degenerate_faces, 0u);
  EXPECT_EQ(s.duplicate_faces, 0u);
}

TEST(MeshStats, Tetrahedron) {
  const auto s = mesh_stats(test::tetrahedron());
  expect_closed_manifold(s);
  EXPECT_EQ(s.vertices, 4u);
  EXPECT_EQ(s.faces, 4u);
  EXPECT_EQ(s.edges, 6u);
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.euler_characteristic, 2);
  EXPECT_EQ(s.genus, 0);
  ASSERT_EQ(s.per_component.size(), 1u);
  EXPECT_EQ(s.per_component[0].vertices, 4u);
  EXPECT_EQ(s.per_component[0].edges, 6u);
  EXPECT_EQ(s.per_component[0].faces, 4u);
  EXPECT_EQ(s.per_component[0].genus, 0);
  // A regular tetrahedron: every angle is 60°.
  EXPECT_NEAR(s.min_angle_deg, 60.0, 1e-9);
  EXPECT_NEAR(s.min_angle_p01_deg, 60.0, 1e-9);
  EXPECT_EQ(s.share_min_angle_under_10deg, 0.0);
}

TEST(MeshStats, CubeOfTwelveTriangles) {
  const auto s = mesh_stats(test::cube());
  expect_closed_manifold(s);
  EXPECT_EQ(s.vertices, 8u);
  EXPECT_EQ(s.faces, 12u);
  EXPECT_EQ(s.edges, 18u);
  EXPECT_EQ(s.euler_characteristic, 2);
  EXPECT_EQ(s.genus, 0);
  EXPECT_NEAR(s.min_angle_deg, 45.0, 1e-9);  // right isosceles halves of squares
}

TEST(MeshStats, TorusGridHasGenusOne) {
  const auto s = mesh_stats(test::torus_grid(12, 8));
  expect_closed_manifold(s);
  EXPECT_EQ(s.vertices, 96u);
  EXPECT_EQ(s.faces, 192u);
  EXPECT_EQ(s.edges, 288u);
  EXPECT_EQ(s.euler_characteristic, 0);
  EXPECT_EQ(s.genus, 1);
  EXPECT_EQ(s.components, 1u);
}

TEST(MeshStats, DiscHasOneLoop) {
  const auto s = mesh_stats(test::disc(10));
  EXPECT_TRUE(s.manifold);
  EXPECT_EQ(s.edges, 20u);
  EXPECT_EQ(s.boundary_edges, 10u);
  EXPECT_EQ(s.boundary_loops, 1u);
  EXPECT_EQ(s.euler_characteristic, 1);
  EXPECT_EQ(s.genus, 0);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_TRUE(s.orientable);
}

TEST(MeshStats, AnnulusHasTwoLoops) {
  const auto s = mesh_stats(test::annulus(9));
  EXPECT_TRUE(s.manifold);
  EXPECT_EQ(s.boundary_edges, 18u);
  EXPECT_EQ(s.boundary_loops, 2u);
  EXPECT_EQ(s.euler_characteristic, 0);
  EXPECT_EQ(s.genus, 0);
  ASSERT_EQ(s.per_component.size(), 1u);
  EXPECT_EQ(s.per_component[0].boundary_loops, 2u);
}

TEST(MeshStats, TwoTrianglesSharingOnlyAVertex) {
  const auto m = make_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {-1, 0, 0}, {0, -1, 0}}, {{0, 1, 2}, {0, 3, 4}});
  const auto s = mesh_stats(m);
  EXPECT_FALSE(s.manifold);
  EXPECT_EQ(s.nonmanifold_vertices, 1u);
  EXPECT_EQ(s.nonmanifold_edges, 0u);
  EXPECT_EQ(s.components, 1u);  // vertex-connected
  EXPECT_EQ(s.edges, 6u);
  EXPECT_EQ(s.boundary_edges, 6u);
  // The four boundary edges at the pinch are paired within each fan: two loops.
  EXPECT_EQ(s.boundary_loops, 2u);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_TRUE(s.orientable);
}

TEST(MeshStats, ThreeTrianglesOnOneEdge) {
  const auto m = make_mesh({{0, 0, 0}, {1, 0, 0}, {0.5, 1, 0}, {0.5, -1, 0}, {0.5, 0, 1}},
                           {{0, 1, 2}, {1, 0, 3}, {0, 1, 4}});
  const auto s = mesh_stats(m);
  EXPECT_FALSE(s.manifold);
  EXPECT_EQ(s.nonmanifold_edges, 1u);
  EXPECT_EQ(s.nonmanifold_vertices, 0u);  // faces at 0 and 1 are joined by the shared edge
  EXPECT_EQ(s.edges, 7u);
  EXPECT_EQ(s.boundary_edges, 6u);
  EXPECT_FALSE(s.consistently_oriented);  // edge 0→1 is used by two faces
  EXPECT_EQ(s.components, 1u);
}

TEST(MeshStats, FlippedFaceIsInconsistentButOrientable) {
  auto m = test::tetrahedron();
  std::swap(m.triangles[2][1], m.triangles[2][2]);
  const auto s = mesh_stats(m);
  EXPECT_TRUE(s.manifold);
  EXPECT_FALSE(s.consistently_oriented);
  EXPECT_TRUE(s.orientable);
  EXPECT_EQ(s.genus, 0);

  auto d = test::disc(8);
  std::swap(d.triangles[3][1], d.triangles[3][2]);
  const auto sd = mesh_stats(d);
  EXPECT_FALSE(sd.consistently_oriented);
  EXPECT_TRUE(sd.orientable);
  EXPECT_EQ(sd.boundary_loops, 1u);  // loop tracing does not follow face orientation
}

TEST(MeshStats, MobiusStripIsNotOrientable) {
  const auto s = mesh_stats(test::mobius(7));
  EXPECT_TRUE(s.manifold);
  EXPECT_FALSE(s.orientable);
  EXPECT_FALSE(s.consistently_oriented);
  EXPECT_EQ(s.boundary_edges, 14u);
  EXPECT_EQ(s.boundary_loops, 1u);  // one loop of twice the length of the strip
  EXPECT_EQ(s.euler_characteristic, 0);
  ASSERT_EQ(s.per_component.size(), 1u);
  EXPECT_FALSE(s.per_component[0].orientable);
  EXPECT_EQ(s.per_component[0].genus, 0);  // ⌊(2 − 0 − 1)/2⌋
}

TEST(MeshStats, DegenerateAndDuplicateFaces) {
  auto m = test::tetrahedron();
  // Extra vertices: 4 is collinear with 0 and 1's midpoint direction, 5 is unreferenced.
  m.vertices.conservativeResize(3, 6);
  m.vertices.col(4) = (m.vertices.col(0) + m.vertices.col(1)) / 2;
  m.vertices.col(5) = Eigen::Vector3d(5, 5, 5);
  m.triangles.push_back({0, 0, 1});  // repeated index
  m.triangles.push_back({0, 4, 1});  // zero area (collinear)
  m.triangles.push_back({2, 1, 0});  // same set as face 0, reversed
  m.triangles.push_back({1, 2, 0});  // same set as face 0, same orientation
  const auto s = mesh_stats(m);
  EXPECT_EQ(s.faces, 8u);
  EXPECT_EQ(s.degenerate_faces, 2u);
  EXPECT_EQ(s.duplicate_faces, 2u);
  EXPECT_EQ(s.isolated_vertices, 1u);
  // Duplicates stay in topology: the three edges of face 0 now carry four faces each.
  EXPECT_EQ(s.nonmanifold_edges, 3u);
  EXPECT_FALSE(s.manifold);
  EXPECT_FALSE(s.consistently_oriented);
  // Angles come from the 6 non-degenerate faces, all equilateral.
  EXPECT_NEAR(s.min_angle_deg, 60.0, 1e-9);
}

TEST(MeshStats, TwoComponentsSortedByFaceCount) {
  const auto m = test::join(test::tetrahedron(), test::cube(Eigen::Vector3d(5, 0, 0)));
  const auto s = mesh_stats(m);
  expect_closed_manifold(s);
  EXPECT_EQ(s.components, 2u);
  EXPECT_EQ(s.euler_characteristic, 4);
  EXPECT_EQ(s.genus, 0);
  ASSERT_EQ(s.per_component.size(), 2u);
  EXPECT_EQ(s.per_component[0].faces, 12u);  // the cube first: more faces
  EXPECT_EQ(s.per_component[0].vertices, 8u);
  EXPECT_EQ(s.per_component[1].faces, 4u);
  EXPECT_EQ(s.per_component[1].euler_characteristic, 2);
}

TEST(MeshStats, TorusWithHoleAndSphereComponents) {
  // Removing one quad from a torus: χ = −1, b = 1, genus still 1.
  auto torus = test::torus_grid(10, 6);
  torus.triangles.erase(torus.triangles.begin() + 20, torus.triangles.begin() + 22);
  const auto s = mesh_stats(test::join(torus, test::icosphere(2)));
  EXPECT_EQ(s.components, 2u);
  ASSERT_EQ(s.per_component.size(), 2u);
  EXPECT_EQ(s.per_component[0].faces, 320u);  // icosphere level 2
  EXPECT_EQ(s.per_component[0].genus, 0);
  EXPECT_EQ(s.per_component[1].euler_characteristic, -1);
  EXPECT_EQ(s.per_component[1].boundary_loops, 1u);
  EXPECT_EQ(s.per_component[1].genus, 1);
  EXPECT_EQ(s.genus, 1);
  EXPECT_EQ(s.boundary_loops, 1u);
}

TEST(MeshStats, AngleStatisticsOnKnownTriangles) {
  // 100 faces: 99 equilateral and one with a 5° corner.
  std::vector<Eigen::Vector3d> p;
  std::vector<Triangle> t;
  for (int i = 0; i < 99; ++i) {
    const auto b = VertexIndex(p.size());
    p.emplace_back(10.0 * i, 0, 0);
    p.emplace_back(10.0 * i + 1, 0, 0);
    p.emplace_back(10.0 * i + 0.5, std::sqrt(0.75), 0);
    t.push_back({b, b + 1, b + 2});
  }
  const double a = 5.0 * std::numbers::pi / 180.0;
  const auto b = VertexIndex(p.size());
  p.emplace_back(-10, 0, 0);
  p.emplace_back(-9, 0, 0);
  p.emplace_back(-10 + std::cos(a), std::sin(a), 0);  // isosceles: 5°, 87.5°, 87.5°
  t.push_back({b, b + 1, b + 2});
  const auto s = mesh_stats(make_mesh(p, t));
  EXPECT_NEAR(s.min_angle_deg, 5.0, 1e-9);
  EXPECT_NEAR(s.min_angle_p01_deg, 5.0, 1e-9);  // rank ⌊0.01·99⌋ = 0
  EXPECT_DOUBLE_EQ(s.share_min_angle_under_10deg, 0.01);
  EXPECT_EQ(s.components, 100u);
  EXPECT_EQ(s.boundary_loops, 100u);
}

TEST(MeshStats, EmptyAndFaceless) {
  const auto s = mesh_stats(TriangleMesh{});
  EXPECT_EQ(s.vertices, 0u);
  EXPECT_EQ(s.components, 0u);
  const auto p = mesh_stats(make_mesh({{0, 0, 0}, {1, 0, 0}}, {}));
  EXPECT_EQ(p.vertices, 2u);
  EXPECT_EQ(p.isolated_vertices, 2u);
  EXPECT_EQ(p.faces, 0u);
  EXPECT_EQ(p.edges, 0u);
}

TEST(MeshStats, ThrowsOnBadIndex) {
  const auto m = make_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 3}});
  try {
    (void)mesh_stats(m);
    FAIL() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("triangle 0"), std::string::npos) << e.what();
  }
}

// ---- brute-force oracle on random meshes ----

struct Oracle {
  std::size_t edges = 0, boundary_edges = 0, nonmanifold_edges = 0, nonmanifold_vertices = 0;
  std::size_t components = 0, loops = 0;
  long euler = 0;
};

// Independent, slow implementation with ordered sets and breadth-first searches. Loops are
// connected components of the boundary-edge graph, which equals the loop count whenever no
// vertex is pinched (the only case where the test compares them).
Oracle brute_force(const TriangleMesh& m) {
  Oracle o;
  std::map<std::pair<VertexIndex, VertexIndex>, int> edge_faces;
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) edge_faces[std::minmax(t[k], t[(k + 1) % 3])]++;
  }
  o.edges = edge_faces.size();
  std::map<VertexIndex, std::set<VertexIndex>> boundary_graph;
  for (const auto& [e, c] : edge_faces) {
    if (c == 1) {
      ++o.boundary_edges;
      boundary_graph[e.first].insert(e.second);
      boundary_graph[e.second].insert(e.first);
    }
    if (c >= 3) ++o.nonmanifold_edges;
  }
  std::set<VertexIndex> used;
  for (const auto& t : m.triangles) used.insert(t.begin(), t.end());
  // Pinches: faces around v, connected through shared edges at v.
  for (VertexIndex v : used) {
    std::vector<std::size_t> around;
    for (std::size_t f = 0; f < m.triangles.size(); ++f) {
      const auto& t = m.triangles[f];
      if (t[0] == v || t[1] == v || t[2] == v) around.push_back(f);
    }
    std::vector<int> seen(around.size(), 0);
    int groups = 0;
    for (std::size_t s = 0; s < around.size(); ++s) {
      if (seen[s]) continue;
      ++groups;
      std::vector<std::size_t> stack{s};
      seen[s] = 1;
      while (!stack.empty()) {
        const auto a = stack.back();
        stack.pop_back();
        for (std::size_t b = 0; b < around.size(); ++b) {
          if (seen[b]) continue;
          int shared = 0;
          for (VertexIndex x : m.triangles[around[a]]) {
            for (VertexIndex y : m.triangles[around[b]]) shared += (x == y && x != v) ? 1 : 0;
          }
          if (shared > 0) {
            seen[b] = 1;
            stack.push_back(b);
          }
        }
      }
    }
    if (groups > 1) ++o.nonmanifold_vertices;
  }
  // Components through shared vertices.
  std::map<VertexIndex, std::set<VertexIndex>> adj;
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) {
      adj[t[k]].insert(t[(k + 1) % 3]);
      adj[t[(k + 1) % 3]].insert(t[k]);
    }
  }
  auto count_components = [](const std::map<VertexIndex, std::set<VertexIndex>>& g) {
    std::set<VertexIndex> seen;
    std::size_t n = 0;
    for (const auto& [v, _] : g) {
      if (seen.count(v)) continue;
      ++n;
      std::vector<VertexIndex> stack{v};
      seen.insert(v);
      while (!stack.empty()) {
        const auto a = stack.back();
        stack.pop_back();
        for (VertexIndex b : g.at(a)) {
          if (seen.insert(b).second) stack.push_back(b);
        }
      }
    }
    return n;
  };
  o.components = count_components(adj);
  o.loops = count_components(boundary_graph);
  o.euler =
      static_cast<long>(used.size()) - static_cast<long>(o.edges) + static_cast<long>(m.triangles.size());
  return o;
}

TEST(MeshStats, MatchesBruteForceOnRandomlyPunchedTori) {
  for (unsigned seed = 1; seed <= 12; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    auto m = test::torus_grid(14, 9);
    // Remove a random share of faces (10–50%), then shuffle the face order.
    const double drop = 0.1 + 0.4 * (seed % 5) / 4.0;
    std::bernoulli_distribution remove(drop);
    std::vector<Triangle> kept;
    for (const auto& t : m.triangles) {
      if (!remove(rng)) kept.push_back(t);
    }
    std::shuffle(kept.begin(), kept.end(), rng);
    m.triangles = kept;
    const auto s = mesh_stats(m);
    const auto o = brute_force(m);
    EXPECT_EQ(s.edges, o.edges);
    EXPECT_EQ(s.boundary_edges, o.boundary_edges);
    EXPECT_EQ(s.nonmanifold_edges, o.nonmanifold_edges);
    EXPECT_EQ(s.nonmanifold_vertices, o.nonmanifold_vertices);
    EXPECT_EQ(s.components, o.components);
    EXPECT_EQ(s.euler_characteristic, o.euler);
    EXPECT_TRUE(s.consistently_oriented);
    EXPECT_TRUE(s.orientable);
    if (o.nonmanifold_vertices == 0) {
      EXPECT_EQ(s.boundary_loops, o.loops);
    }
    std::size_t sum_faces = 0;
    for (const auto& c : s.per_component) sum_faces += c.faces;
    EXPECT_EQ(sum_faces, m.triangles.size());
  }
}

TEST(MeshStats, InvariantUnderVertexRelabeling) {
  auto m = test::join(test::torus_grid(20, 10), test::annulus(12));
  m.triangles.erase(m.triangles.begin() + 7);  // a hole in the torus
  const auto before = mesh_stats(m);
  std::vector<VertexIndex> perm(m.num_vertices());
  std::iota(perm.begin(), perm.end(), 0u);
  std::mt19937 rng(99);
  std::shuffle(perm.begin(), perm.end(), rng);
  TriangleMesh r;
  r.vertices.resize(3, m.vertices.cols());
  for (std::size_t v = 0; v < perm.size(); ++v)
    r.vertices.col(perm[v]) = m.vertices.col(static_cast<Eigen::Index>(v));
  for (const auto& t : m.triangles) r.triangles.push_back({perm[t[0]], perm[t[1]], perm[t[2]]});
  const auto after = mesh_stats(r);
  EXPECT_EQ(after.edges, before.edges);
  EXPECT_EQ(after.boundary_loops, before.boundary_loops);
  EXPECT_EQ(after.genus, before.genus);
  EXPECT_EQ(after.components, before.components);
  ASSERT_EQ(after.per_component.size(), 2u);
  for (std::size_t c = 0; c < 2; ++c) {
    EXPECT_EQ(after.per_component[c].faces, before.per_component[c].faces);
    EXPECT_EQ(after.per_component[c].boundary_loops, before.per_component[c].boundary_loops);
    EXPECT_EQ(after.per_component[c].genus, before.per_component[c].genus);
  }
  EXPECT_EQ(before.per_component[0].genus, 1);
  EXPECT_EQ(before.per_component[0].boundary_loops, 1u);
  EXPECT_EQ(before.per_component[1].boundary_loops, 2u);
}

TEST(MeshStats, SameResultForAnyThreadCount) {
  auto m = test::torus_grid(300, 200);  // 120k faces
  std::mt19937 rng(5);
  std::bernoulli_distribution remove(0.05);
  std::vector<Triangle> kept;
  for (const auto& t : m.triangles) {
    if (!remove(rng)) kept.push_back(t);
  }
  m.triangles = kept;
  const auto a = mesh_stats(m, {.threads = 1});
  for (int threads : {2, 0}) {
    const auto b = mesh_stats(m, {.threads = threads});
    EXPECT_EQ(a.edges, b.edges);
    EXPECT_EQ(a.boundary_edges, b.boundary_edges);
    EXPECT_EQ(a.boundary_loops, b.boundary_loops);
    EXPECT_EQ(a.nonmanifold_vertices, b.nonmanifold_vertices);
    EXPECT_EQ(a.components, b.components);
    EXPECT_EQ(a.genus, b.genus);
    EXPECT_EQ(a.min_angle_deg, b.min_angle_deg);
    EXPECT_EQ(a.min_angle_p01_deg, b.min_angle_p01_deg);
    EXPECT_EQ(a.share_min_angle_under_10deg, b.share_min_angle_under_10deg);
    ASSERT_EQ(a.per_component.size(), b.per_component.size());
    for (std::size_t c = 0; c < a.per_component.size(); ++c) {
      EXPECT_EQ(a.per_component[c].faces, b.per_component[c].faces);
      EXPECT_EQ(a.per_component[c].boundary_loops, b.per_component[c].boundary_loops);
    }
  }
  EXPECT_GT(a.boundary_loops, 100u);
}

}  // namespace
}  // namespace tessera
