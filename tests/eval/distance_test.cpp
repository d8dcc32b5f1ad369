#include "tessera/eval/distance.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "eval/test_meshes.hpp"
#include "eval/triangle_bvh.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

using test::make_mesh;

// Oracle by a different method: the closest point of a triangle is the orthogonal
// projection onto its plane when that falls inside, else the best of the three clamped
// segment projections.
Eigen::Vector3d brute_closest(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                              const Eigen::Vector3d& c) {
  const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
  const Eigen::Vector3d q = p - n * n.dot(p - a);
  auto inside_edge = [&](const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
    return (v - u).cross(q - u).dot(n) >= 0;
  };
  if (inside_edge(a, b) && inside_edge(b, c) && inside_edge(c, a)) return q;
  auto seg = [&](const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
    const double t = std::clamp((p - u).dot(v - u) / (v - u).squaredNorm(), 0.0, 1.0);
    return Eigen::Vector3d(u + t * (v - u));
  };
  Eigen::Vector3d best = seg(a, b);
  for (const Eigen::Vector3d& s : {seg(b, c), seg(c, a)}) {
    if ((p - s).squaredNorm() < (p - best).squaredNorm()) best = s;
  }
  return best;
}

TEST(ClosestPoint, EveryVoronoiRegionOfAFixedTriangle) {
  const Eigen::Vector3d a(0, 0, 0), b(2, 0, 0), c(0.5, 1.5, 0);
  const Eigen::Vector3d up(0, 0, 1);
  const Eigen::Vector3d centroid = (a + b + c) / 3;
  struct Case {
    const char* region;
    Eigen::Vector3d p, expected;
  };
  // Outward in-plane edge normals.
  const Eigen::Vector3d n_ab(0, -1, 0);
  const Eigen::Vector3d n_bc = Eigen::Vector3d(1.5, 1.5, 0).normalized();
  const Eigen::Vector3d n_ca = Eigen::Vector3d(-1.5, 0.5, 0).normalized();
  const std::vector<Case> cases = {
      {"face", centroid + 0.7 * up, centroid},
      {"face below", Eigen::Vector3d(0.6, 0.4, -2), Eigen::Vector3d(0.6, 0.4, 0)},
      {"vertex a", a + Eigen::Vector3d(-1, -1, 0.3), a},
      {"vertex b", b + Eigen::Vector3d(1, -0.2, -0.4), b},
      {"vertex c", c + Eigen::Vector3d(0, 1, 0.5), c},
      {"edge ab", Eigen::Vector3d(1.2, 0, 0) + 0.8 * n_ab + 0.3 * up, Eigen::Vector3d(1.2, 0, 0)},
      {"edge bc", (b + c) / 2 + 0.5 * n_bc - 0.2 * up, (b + c) / 2},
      {"edge ca", 0.3 * a + 0.7 * c + 0.4 * n_ca + 1.0 * up, 0.3 * a + 0.7 * c},
      {"on the triangle", Eigen::Vector3d(0.5, 0.2, 0), Eigen::Vector3d(0.5, 0.2, 0)},
  };
  for (const auto& cs : cases) {
    SCOPED_TRACE(cs.region);
    const TrianglePoint r = closest_point_on_triangle(cs.p, a, b, c);
    EXPECT_LT((r.point - cs.expected).norm(), 1e-12);
    EXPECT_NEAR(r.dist_sq, (cs.p - cs.expected).squaredNorm(), 1e-12);
    // The answer must not depend on the corner order.
    EXPECT_LT((closest_point_on_triangle(cs.p, b, c, a).point - cs.expected).norm(), 1e-12);
    EXPECT_LT((closest_point_on_triangle(cs.p, c, b, a).point - cs.expected).norm(), 1e-12);
  }
}

TEST(ClosestPoint, MatchesBruteForceOnRandomTriangles) {
  const unsigned seed = 2024;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  auto rv = [&] { return Eigen::Vector3d(u(rng), u(rng), u(rng)); };
  int regions_seen[3] = {0, 0, 0};  // vertex, edge, face
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d a = rv(), b = rv(), c = rv();
    if ((b - a).cross(c - a).norm() < 1e-3) continue;
    const Eigen::Vector3d p = 2.0 * rv();
    const TrianglePoint r = closest_point_on_triangle(p, a, b, c);
    const Eigen::Vector3d q = brute_closest(p, a, b, c);
    ASSERT_LT((r.point - q).norm(), 1e-9) << "seed " << seed << " case " << i;
    ASSERT_NEAR(r.dist_sq, (p - q).squaredNorm(), 1e-12);
    // Optimality on a convex set: (p − r)·(x − r) ≤ 0 for every corner x.
    for (const Eigen::Vector3d& x : {a, b, c}) ASSERT_LE((p - r.point).dot(x - r.point), 1e-9);
    const double to_corner = std::min({(r.point - a).norm(), (r.point - b).norm(), (r.point - c).norm()});
    auto line_dist = [&](const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
      return (r.point - u).cross(v - u).norm() / (v - u).norm();
    };
    const double to_edge = std::min({line_dist(a, b), line_dist(b, c), line_dist(c, a)});
    ++regions_seen[to_corner < 1e-12 ? 0 : to_edge < 1e-10 ? 1 : 2];
  }
  // The random cases cover all three kinds of region.
  EXPECT_GT(regions_seen[0], 100);
  EXPECT_GT(regions_seen[1], 100);
  EXPECT_GT(regions_seen[2], 100);
}

TEST(ClosestPoint, DegenerateTriangles) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(3, 0, 0);  // collinear
  const TrianglePoint r = closest_point_on_triangle(Eigen::Vector3d(2, 1, 0), a, b, c);
  EXPECT_LT((r.point - Eigen::Vector3d(2, 0, 0)).norm(), 1e-12);
  EXPECT_NEAR(r.dist_sq, 1.0, 1e-12);
  const TrianglePoint s =
      closest_point_on_triangle(Eigen::Vector3d(0.5, 0.5, 0), a, a, b);  // repeated corner
  EXPECT_LT((s.point - Eigen::Vector3d(0.5, 0, 0)).norm(), 1e-12);
  const TrianglePoint t = closest_point_on_triangle(Eigen::Vector3d(0, 0, 2), a, a, a);  // a point
  EXPECT_NEAR(t.dist_sq, 4.0, 1e-12);
}

TEST(TriangleBvh, ClosestMatchesBruteForce) {
  const unsigned seed = 77;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  // A soup of 3000 small random triangles plus a sphere.
  auto m = test::icosphere(3, 0.8);
  const auto base = static_cast<VertexIndex>(m.vertices.cols());
  m.vertices.conservativeResize(3, base + 9000);
  for (int i = 0; i < 3000; ++i) {
    const Eigen::Vector3d c(u(rng), u(rng), u(rng));
    for (int k = 0; k < 3; ++k)
      m.vertices.col(base + 3 * i + k) = c + 0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    m.triangles.push_back(
        {base + 3 * VertexIndex(i), base + 3 * VertexIndex(i) + 1, base + 3 * VertexIndex(i) + 2});
  }
  std::vector<std::uint32_t> faces(m.triangles.size());
  for (std::size_t f = 0; f < faces.size(); ++f) faces[f] = static_cast<std::uint32_t>(f);
  const detail::TriangleBvh bvh(m, faces, 0);
  for (int q = 0; q < 300; ++q) {
    const Eigen::Vector3d p(1.5 * u(rng), 1.5 * u(rng), 1.5 * u(rng));
    double best = std::numeric_limits<double>::infinity();
    for (const auto& t : m.triangles) {
      best = std::min(
          best, closest_point_on_triangle(p, m.vertices.col(t[0]), m.vertices.col(t[1]), m.vertices.col(t[2]))
                    .dist_sq);
    }
    const auto hit = bvh.closest(p);
    ASSERT_EQ(hit.dist_sq, best) << "seed " << seed << " query " << q;
    const auto& t = m.triangles[hit.face];
    EXPECT_EQ(closest_point_on_triangle(p, m.vertices.col(t[0]), m.vertices.col(t[1]), m.vertices.col(t[2]))
                  .dist_sq,
              best);
  }
}

TriangleMesh unit_square(double z, int n = 1) {
  std::vector<Eigen::Vector3d> p;
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) p.emplace_back(double(i) / n, double(j) / n, z);
  }
  std::vector<Triangle> t;
  auto id = [&](int i, int j) { return VertexIndex(j * (n + 1) + i); };
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      t.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      t.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  }
  return make_mesh(p, t);
}

TEST(SurfaceDistance, SquareShiftedAlongItsNormal) {
  const auto a = unit_square(0.0, 3);
  const auto b = unit_square(0.1, 1);
  const auto s = surface_distance(a, b, {.samples = 5000, .seed = 3});
  // Every sample projects inside the other square, so every distance is exactly 0.1.
  EXPECT_NEAR(s.hausdorff, 0.1, 1e-12);
  EXPECT_NEAR(s.mean, 0.1, 1e-12);
  EXPECT_NEAR(s.rms, 0.1, 1e-12);
  EXPECT_NEAR(s.chamfer, 0.2, 1e-12);
  EXPECT_NEAR(s.mesh_to_ref_max, 0.1, 1e-12);
  EXPECT_NEAR(s.ref_to_mesh_max, 0.1, 1e-12);
  EXPECT_NEAR(s.reference_diagonal, std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(s.hausdorff_relative, 0.1 / std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(s.chamfer_relative, 0.2 / std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(s.normal_consistency, 1.0, 1e-12);
  EXPECT_EQ(s.mesh_samples, 5000u);
  EXPECT_EQ(s.reference_samples, 5000u);
}

TEST(SurfaceDistance, OneSidedDifferencesOfNestedRectangles) {
  // mesh = [0,1]², reference = [0,0.5]×[0,1] in the same plane: mesh→ref distance is
  // max(x − 0.5, 0): mean 0.125, max 0.5; ref→mesh is 0 everywhere.
  auto ref = unit_square(0.0, 2);
  for (Eigen::Index v = 0; v < ref.vertices.cols(); ++v) ref.vertices(0, v) *= 0.5;
  const unsigned seed = 11;
  // The mesh is a fan of four triangles of very unequal area (0.05, 0.05, 0.45, 0.45), so
  // the mean is right only if faces are chosen in proportion to their area.
  const auto mesh = make_mesh({{0.9, 0.1, 0}, {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}},
                              {{0, 1, 2}, {0, 2, 3}, {0, 3, 4}, {0, 4, 1}});
  const auto s = surface_distance(mesh, ref, {.samples = 100000, .seed = seed});
  EXPECT_NEAR(s.ref_to_mesh_max, 0.0, 1e-12);
  EXPECT_NEAR(s.ref_to_mesh_mean, 0.0, 1e-12);
  EXPECT_NEAR(s.mesh_to_ref_max, 0.5, 0.005) << "seed " << seed;
  EXPECT_LE(s.mesh_to_ref_max, 0.5 + 1e-12);
  // Standard error of the mean ≈ 0.19/√1e5 ≈ 6e-4.
  EXPECT_NEAR(s.mesh_to_ref_mean, 0.125, 0.003) << "seed " << seed;
  EXPECT_NEAR(s.chamfer, s.mesh_to_ref_mean, 1e-12);
  EXPECT_NEAR(s.hausdorff, s.mesh_to_ref_max, 0.0);
}

TEST(SurfaceDistance, ScaledSphereMeshes) {
  // The same icosphere at radii 1 and 1.05, both convex. Inner point x on face f: its
  // distance to the outer polytope is min over faces g of 1.05·h_g − n_g·x, which lies in
  // [0.05·h_min, 0.05·h_f] (h = a unit face's distance from the centre). Outer point
  // 1.05·z: at least 0.05·h_min from the inner polytope and at most |0.05·z| ≤ 0.05.
  const auto inner = test::icosphere(3, 1.0);
  const auto outer = test::icosphere(3, 1.05);
  double h_min = 1, h_max = 0;
  for (const auto& t : inner.triangles) {
    const Eigen::Vector3d a = inner.vertices.col(t[0]), b = inner.vertices.col(t[1]),
                          c = inner.vertices.col(t[2]);
    const double h = std::abs((b - a).cross(c - a).normalized().dot(a));
    h_min = std::min(h_min, h);
    h_max = std::max(h_max, h);
  }
  const auto s = surface_distance(inner, outer, {.samples = 20000, .seed = 5});
  EXPECT_LE(s.mesh_to_ref_max, 0.05 * h_max + 1e-12);
  EXPECT_LE(s.hausdorff, 0.05 + 1e-12);
  EXPECT_GE(s.mesh_to_ref_mean, 0.05 * h_min - 1e-12);
  EXPECT_GE(s.ref_to_mesh_mean, 0.05 * h_min - 1e-12);
  EXPECT_GT(s.hausdorff, 0.05 * h_min);
  EXPECT_GT(s.normal_consistency, 0.99);  // parallel faces; near edges a neighbour face may win
}

TEST(SurfaceDistance, CoarseSphereAgainstFineSphereMatchesAnalyticDeviation) {
  // Coarse mesh vs a much finer tessellation of the same unit sphere: the mesh→ref
  // distance of a sample x is the sphere's depth 1 − ‖x‖ up to the fine mesh's own sagitta.
  const auto coarse = test::icosphere(2);
  const auto fine = test::icosphere(5);
  const unsigned seed = 8;
  const auto s = surface_distance(coarse, fine, {.samples = 40000, .seed = seed});
  // Analytic: area-weighted mean and max of 1 − ‖x‖ over the coarse mesh, by dense quadrature.
  double weighted = 0, area = 0, deepest = 0;
  for (const auto& t : coarse.triangles) {
    const Eigen::Vector3d a = coarse.vertices.col(t[0]), b = coarse.vertices.col(t[1]),
                          c = coarse.vertices.col(t[2]);
    const double A = 0.5 * (b - a).cross(c - a).norm();
    constexpr int kN = 24;
    double sum = 0;
    int cnt = 0;
    for (int i = 0; i <= kN; ++i) {
      for (int j = 0; i + j <= kN; ++j) {
        const Eigen::Vector3d x = a + (b - a) * (double(i) / kN) + (c - a) * (double(j) / kN);
        sum += 1.0 - x.norm();
        deepest = std::max(deepest, 1.0 - x.norm());
        ++cnt;
      }
    }
    weighted += A * sum / cnt;
    area += A;
  }
  const double analytic_mean = weighted / area;
  // The fine mesh lies at most its sagitta inside the sphere (level 5: ~1e-3).
  double fine_sagitta = 0;
  for (const auto& t : fine.triangles) {
    const Eigen::Vector3d a = fine.vertices.col(t[0]), b = fine.vertices.col(t[1]),
                          c = fine.vertices.col(t[2]);
    fine_sagitta = std::max(fine_sagitta, 1.0 - ((a + b + c) / 3).norm());
  }
  SCOPED_TRACE("seed " + std::to_string(seed));
  EXPECT_NEAR(s.mesh_to_ref_mean, analytic_mean, fine_sagitta + 0.02 * analytic_mean);
  EXPECT_NEAR(s.mesh_to_ref_max, deepest, fine_sagitta + 0.05 * deepest);
  EXPECT_GT(analytic_mean, 5 * fine_sagitta);  // the test measures something
  EXPECT_GT(s.normal_consistency, 0.99);
}

TEST(SurfaceDistance, SameResultForAnyThreadCountAndSeedMatters) {
  const auto a = test::icosphere(3);
  auto b = test::torus_grid(30, 20);
  const DistanceOptions o1{.samples = 20000, .seed = 42, .threads = 1};
  DistanceOptions o2 = o1;
  o2.threads = 2;
  DistanceOptions o0 = o1;
  o0.threads = 0;
  const auto s1 = surface_distance(a, b, o1), s2 = surface_distance(a, b, o2),
             s0 = surface_distance(a, b, o0);
  for (const auto* s : {&s2, &s0}) {
    EXPECT_EQ(s->hausdorff, s1.hausdorff);
    EXPECT_EQ(s->mean, s1.mean);
    EXPECT_EQ(s->rms, s1.rms);
    EXPECT_EQ(s->chamfer, s1.chamfer);
    EXPECT_EQ(s->normal_consistency, s1.normal_consistency);
  }
  DistanceOptions other = o1;
  other.seed = 43;
  EXPECT_NE(surface_distance(a, b, other).mean, s1.mean);
}

TEST(SurfaceDistance, ProgressReachesOne) {
  double last = -1;
  int calls = 0;
  DistanceOptions o{.samples = 1000};
  o.progress = [&](std::string_view stage, double f) {
    if (stage == "distance") {
      EXPECT_GE(f, last);
      last = f;
      ++calls;
    }
  };
  (void)surface_distance(test::tetrahedron(), test::cube(), o);
  EXPECT_EQ(last, 1.0);
  EXPECT_GT(calls, 2);
}

TEST(SurfaceDistance, RejectsMeshesWithoutArea) {
  const auto flat = make_mesh({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {{0, 1, 2}, {0, 0, 1}});
  try {
    (void)surface_distance(flat, test::cube());
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("positive area"), std::string::npos);
  }
  EXPECT_THROW((void)surface_distance(test::cube(), TriangleMesh{}), Error);
  EXPECT_THROW((void)surface_distance(test::cube(), test::cube(), {.samples = 0}), Error);
}

TEST(PointsUsedFraction, CountsPointsOnFaceVertices) {
  auto m = test::cube();
  // Vertex 8 exists but no face uses it.
  m.vertices.conservativeResize(3, 9);
  m.vertices.col(8) = Eigen::Vector3d(3, 3, 3);
  PointCloud cloud;
  cloud.positions.resize(3, 12);
  for (int v = 0; v < 8; ++v) cloud.positions.col(v) = m.vertices.col(v);
  cloud.positions.col(0) += Eigen::Vector3d(1e-12, 0, 0);  // within 1e-9 × diagonal
  cloud.positions.col(8) = Eigen::Vector3d(3, 3, 3);       // the unreferenced vertex
  cloud.positions.col(9) = Eigen::Vector3d(0.5, 0.5, 0.5);
  cloud.positions.col(10) = Eigen::Vector3d(1, 1, 1 + 1e-6);  // too far
  cloud.positions.col(11) = Eigen::Vector3d(0, 0, 1);
  EXPECT_DOUBLE_EQ(points_used_fraction(m, cloud), 9.0 / 12.0);
  EXPECT_EQ(points_used_fraction(m, PointCloud{}), 0.0);
}

}  // namespace
}  // namespace tessera
