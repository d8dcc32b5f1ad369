// Synthetic shapes: exact sample counts, points on the analytic surfaces, exact unit
// normals, outward orientation, determinism, blue-noise spacing, noise σ, and the truth
// meshes' topology through mesh_stats.

#include "tessera/synth/shapes.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/eval/mesh_stats.hpp"

namespace tessera {
namespace {

using Eigen::Vector3d;

std::string name_of(Shape s) {
  return std::string(to_string(s));
}

// Nearest-neighbour distances by brute force over a small cloud.
std::vector<double> nearest_distances(const Eigen::Matrix3Xd& p) {
  std::vector<double> d(static_cast<std::size_t>(p.cols()), std::numeric_limits<double>::infinity());
  for (Eigen::Index i = 0; i < p.cols(); ++i) {
    for (Eigen::Index j = i + 1; j < p.cols(); ++j) {
      const double dist = (p.col(i) - p.col(j)).norm();
      d[static_cast<std::size_t>(i)] = std::min(d[static_cast<std::size_t>(i)], dist);
      d[static_cast<std::size_t>(j)] = std::min(d[static_cast<std::size_t>(j)], dist);
    }
  }
  return d;
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

// Central-difference gradient of the unsigned distance at q.
Vector3d distance_gradient(Shape shape, const Vector3d& q, double h) {
  Vector3d g;
  for (int k = 0; k < 3; ++k) {
    const Vector3d e = h * Vector3d::Unit(k);
    g[k] = (distance_to_surface(shape, q + e) - distance_to_surface(shape, q - e)) / (2 * h);
  }
  return g;
}

TEST(SynthSample, CountsSurfaceDistanceAndExactNormalsForEveryShapeAndDistribution) {
  for (Shape shape : all_shapes()) {
    for (Distribution dist : {Distribution::kUniform, Distribution::kBlueNoise, Distribution::kCurvature}) {
      SCOPED_TRACE(name_of(shape) + " / " + std::string(to_string(dist)) + " (seed 11)");
      const PointCloud cloud = sample_shape(shape, {.n = 1000, .seed = 11, .distribution = dist});
      ASSERT_EQ(cloud.size(), 1000u);
      ASSERT_TRUE(cloud.has_normals());
      double worst = 0.0, worst_unit = 0.0, worst_normal = 0.0;
      for (Eigen::Index i = 0; i < cloud.positions.cols(); i += (dist == Distribution::kUniform ? 1 : 4)) {
        const Vector3d p = cloud.positions.col(i), n = cloud.normals.col(i);
        worst = std::max(worst, distance_to_surface(shape, p));
        worst_unit = std::max(worst_unit, std::abs(n.norm() - 1.0));
        // The gradient of the distance at p + δn is n exactly when n is the surface normal
        // (away from boundaries, where the nearest point could be on the rim).
        if (distance_to_boundary(shape, p) < 0.01) continue;
        const double delta = shape == Shape::kDoubleTorus ? 1e-5 : 1e-3;
        const Vector3d g = distance_gradient(shape, p + delta * n, 1e-7);
        worst_normal = std::max(worst_normal, (g - n).norm());
      }
      EXPECT_LT(worst, 1e-9);
      EXPECT_LT(worst_unit, 1e-12);
      // The double torus's distance is |f|/|∇f|, whose gradient off the surface is n only
      // up to O(δ) in the blend; elsewhere the comparison is to finite-difference accuracy.
      EXPECT_LT(worst_normal, shape == Shape::kDoubleTorus ? 1e-3 : 1e-6);
    }
  }
}

TEST(SynthSample, ClosedShapesHaveOutwardNormals) {
  // n · (p − c) > 0 with c the centre of the piece the point belongs to, for the convex or
  // star-shaped closed shapes; tubes: n points away from the core.
  for (Shape shape : {Shape::kSphere, Shape::kEllipsoid, Shape::kCube}) {
    const PointCloud cloud =
        sample_shape(shape, {.n = 3000, .seed = 5, .distribution = Distribution::kUniform});
    for (Eigen::Index i = 0; i < cloud.positions.cols(); ++i) {
      ASSERT_GT(cloud.normals.col(i).dot(cloud.positions.col(i)), 0.0) << name_of(shape) << " point " << i;
    }
  }
  // For tubes and the double torus: moving outward along n must leave the solid, i.e. the
  // implicit/distance value grows: a point at +ε is farther from the core than one at −ε.
  const PointCloud torus =
      sample_shape(Shape::kTorus, {.n = 3000, .seed = 5, .distribution = Distribution::kUniform});
  for (Eigen::Index i = 0; i < torus.positions.cols(); ++i) {
    const Vector3d p = torus.positions.col(i), n = torus.normals.col(i);
    const auto core = [](const Vector3d& q) { return std::hypot(std::hypot(q.x(), q.y()) - 0.7, q.z()); };
    ASSERT_GT(core(p + 1e-3 * n), core(p - 1e-3 * n));
  }
  const PointCloud rings =
      sample_shape(Shape::kThreeRings, {.n = 3000, .seed = 5, .distribution = Distribution::kUniform});
  for (Eigen::Index i = 0; i < rings.positions.cols(); ++i) {
    const Vector3d p = rings.positions.col(i), n = rings.normals.col(i);
    // Inside a ring's solid the distance to the surface decreases towards the core.
    const Vector3d inner = p - 0.04 * n, outer = p + 0.04 * n;
    ASSERT_NEAR(distance_to_surface(Shape::kThreeRings, inner), 0.04, 1e-9);
    ASSERT_NEAR(distance_to_surface(Shape::kThreeRings, outer), 0.04, 1e-9);
    // The inner point is within 0.08 of a core circle; the outer one is not.
    const auto min_core = [](const Vector3d& q) {
      const Vector3d a = q - Vector3d(-0.55, 0, 0), c = q - Vector3d(0.55, 0, 0);
      const auto core = [](const Vector3d& x, const Vector3d& ax_dir) {
        const double along = x.dot(ax_dir);
        return std::hypot((x - along * ax_dir).norm() - 0.4, along);
      };
      return std::min({core(a, Vector3d::UnitZ()), core(q, Vector3d::UnitY()), core(c, Vector3d::UnitZ())});
    };
    ASSERT_LT(min_core(inner), 0.08);
    ASSERT_GT(min_core(outer), 0.08);
  }
  // Open orientable shapes: one consistent side.
  const PointCloud hemi =
      sample_shape(Shape::kHemisphere, {.n = 2000, .seed = 5, .distribution = Distribution::kUniform});
  for (Eigen::Index i = 0; i < hemi.positions.cols(); ++i)
    ASSERT_GT(hemi.normals.col(i).dot(hemi.positions.col(i)), 0.0);
  const PointCloud cyl =
      sample_shape(Shape::kOpenCylinder, {.n = 2000, .seed = 5, .distribution = Distribution::kUniform});
  for (Eigen::Index i = 0; i < cyl.positions.cols(); ++i) {
    ASSERT_GT(cyl.normals(0, i) * cyl.positions(0, i) + cyl.normals(1, i) * cyl.positions(1, i), 0.0);
  }
  for (Shape flat : {Shape::kDisc, Shape::kPlaneWithHoles}) {
    const PointCloud c = sample_shape(flat, {.n = 500, .seed = 5, .distribution = Distribution::kUniform});
    for (Eigen::Index i = 0; i < c.positions.cols(); ++i) ASSERT_EQ(c.normals(2, i), 1.0);
  }
  // The knotted and double tori: their truth meshes' faces agree with the exact vertex
  // normals (test below) and enclose a positive volume, so the normals point outward.
}

TEST(SynthSample, KnottedTubeDoesNotSelfIntersect) {
  // Every surface point's nearest core point is at exactly the tube radius; a self-
  // intersecting tube would have points closer to another part of the core.
  const PointCloud cloud =
      sample_shape(Shape::kKnottedTorus, {.n = 2000, .seed = 3, .distribution = Distribution::kUniform});
  for (Eigen::Index i = 0; i < cloud.positions.cols(); ++i) {
    const Vector3d p = cloud.positions.col(i);
    // Outward: farther from the core at +ε than at −ε.
    ASSERT_LT(distance_to_surface(Shape::kKnottedTorus, p), 1e-9);
    ASSERT_GT(distance_to_surface(Shape::kKnottedTorus, p + 0.05 * Vector3d(cloud.normals.col(i))), 0.049);
  }
}

TEST(SynthSample, DeterministicPerSeedAndSeedsDiffer) {
  for (Shape shape : {Shape::kTorus, Shape::kDoubleTorus, Shape::kMobius}) {
    for (Distribution dist : {Distribution::kUniform, Distribution::kBlueNoise, Distribution::kCurvature}) {
      const SampleOptions a{.n = 800, .seed = 42, .noise = 0.002, .distribution = dist};
      SampleOptions b = a;
      b.seed = 43;
      const PointCloud x = sample_shape(shape, a), y = sample_shape(shape, a), z = sample_shape(shape, b);
      EXPECT_TRUE((x.positions.array() == y.positions.array()).all()) << name_of(shape);
      EXPECT_TRUE((x.normals.array() == y.normals.array()).all()) << name_of(shape);
      EXPECT_FALSE((x.positions.array() == z.positions.array()).all()) << name_of(shape);
    }
  }
}

TEST(SynthSample, FixedSeedGivesPinnedFirstPoint) {
  // The generator is std::mt19937_64 with our own transforms, so the first sphere point of
  // seed 1 is the same on every platform: φ = 2πu, z = 2u' − 1 from the 2nd and 3rd draws.
  const PointCloud cloud =
      sample_shape(Shape::kSphere, {.n = 1, .seed = 1, .distribution = Distribution::kUniform});
  std::mt19937_64 engine(1);
  engine();  // the first draw picks the patch (the sphere has one)
  const double u0 = static_cast<double>(engine() >> 11) * 0x1.0p-53;
  const double u1 = static_cast<double>(engine() >> 11) * 0x1.0p-53;
  const double phi = 2.0 * std::numbers::pi * u0, z = -1.0 + 2.0 * u1;
  EXPECT_DOUBLE_EQ(cloud.positions(2, 0), z);
  EXPECT_NEAR(std::atan2(cloud.positions(1, 0), cloud.positions(0, 0)),
              std::remainder(phi, 2.0 * std::numbers::pi), 1e-12);
}

TEST(SynthSample, BlueNoiseSpacingClearlyLargerThanUniform) {
  for (Shape shape : {Shape::kSphere, Shape::kPlaneWithHoles, Shape::kKnottedTorus}) {
    const auto uni = nearest_distances(
        sample_shape(shape, {.n = 3000, .seed = 9, .distribution = Distribution::kUniform}).positions);
    const auto blue = nearest_distances(
        sample_shape(shape, {.n = 3000, .seed = 9, .distribution = Distribution::kBlueNoise}).positions);
    const double uni_min = *std::min_element(uni.begin(), uni.end());
    const double blue_min = *std::min_element(blue.begin(), blue.end());
    const double uni_p05 = quantile(uni, 0.05), blue_p05 = quantile(blue, 0.05);
    // Uniform i.i.d. points have near-coincident pairs; elimination keeps a minimum spacing
    // well above it, and the 5th percentile close to the median (regularity).
    EXPECT_GT(blue_min, 5.0 * uni_min) << name_of(shape);
    EXPECT_GT(blue_p05, 2.0 * uni_p05) << name_of(shape);
    EXPECT_GT(blue_p05, 0.6 * quantile(blue, 0.5)) << name_of(shape);
  }
}

TEST(SynthSample, UniformIsAreaUniform) {
  // Torus: the share of points on the outer half (cos v > 0) is ∫(R + r cos v) over that
  // half / total = 1/2 + r/(πR). Sphere: z is uniform in [-1, 1] (Archimedes).
  const std::size_t n = 40000;
  const PointCloud torus =
      sample_shape(Shape::kTorus, {.n = n, .seed = 21, .distribution = Distribution::kUniform});
  std::size_t outer = 0;
  for (Eigen::Index i = 0; i < torus.positions.cols(); ++i) {
    outer += std::hypot(torus.positions(0, i), torus.positions(1, i)) > 0.7 ? 1 : 0;
  }
  const double expected = 0.5 + 0.3 / (std::numbers::pi * 0.7);
  const double sd = std::sqrt(expected * (1 - expected) / n);
  EXPECT_NEAR(static_cast<double>(outer) / n, expected, 5 * sd);
  const PointCloud sphere =
      sample_shape(Shape::kSphere, {.n = n, .seed = 22, .distribution = Distribution::kUniform});
  std::size_t top_quarter = 0;
  for (Eigen::Index i = 0; i < sphere.positions.cols(); ++i)
    top_quarter += sphere.positions(2, i) > 0.5 ? 1 : 0;
  EXPECT_NEAR(static_cast<double>(top_quarter) / n, 0.25, 5 * std::sqrt(0.25 * 0.75 / n));
  // Blue noise stays area-uniform: the same torus share within a looser band.
  const PointCloud blue =
      sample_shape(Shape::kTorus, {.n = n, .seed = 23, .distribution = Distribution::kBlueNoise});
  std::size_t blue_outer = 0;
  for (Eigen::Index i = 0; i < blue.positions.cols(); ++i) {
    blue_outer += std::hypot(blue.positions(0, i), blue.positions(1, i)) > 0.7 ? 1 : 0;
  }
  EXPECT_NEAR(static_cast<double>(blue_outer) / n, expected, 0.01);
}

TEST(SynthSample, UniformMatchesTruthMeshAreaShareForEveryShape) {
  // The share of uniform samples in the half-space x + 0.5y > 0.2 must equal that region's
  // share of the surface area, measured on a fine truth mesh (face centroids).
  const auto in_region = [](const Vector3d& p) { return p.x() + 0.5 * p.y() > 0.2; };
  for (Shape shape : all_shapes()) {
    SCOPED_TRACE(name_of(shape) + " (seed 31)");
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 100000});
    double area = 0.0, area_in = 0.0;
    for (const Triangle& t : mesh.triangles) {
      const Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
      const double fa = 0.5 * (b - a).cross(c - a).norm();
      area += fa;
      if (in_region((a + b + c) / 3.0)) area_in += fa;
    }
    const std::size_t n = 20000;
    const PointCloud cloud =
        sample_shape(shape, {.n = n, .seed = 31, .distribution = Distribution::kUniform});
    std::size_t k = 0;
    for (Eigen::Index i = 0; i < cloud.positions.cols(); ++i) k += in_region(cloud.positions.col(i)) ? 1 : 0;
    const double expected = area_in / area;
    const double sd = std::sqrt(expected * (1 - expected) / static_cast<double>(n));
    EXPECT_NEAR(static_cast<double>(k) / static_cast<double>(n), expected, 5 * sd + 2e-3);
  }
}

TEST(SynthSample, CurvatureDistributionIsDenserWhereCurved) {
  // Ellipsoid (1, 0.7, 0.5): the tips at x = ±1 are the most curved. The share of points
  // with |x| > 0.8 must exceed its uniform share clearly; on the flat disc it must not change.
  const std::size_t n = 20000;
  const auto tip_share = [&](Distribution d) {
    const PointCloud c = sample_shape(Shape::kEllipsoid, {.n = n, .seed = 4, .distribution = d});
    std::size_t k = 0;
    for (Eigen::Index i = 0; i < c.positions.cols(); ++i) k += std::abs(c.positions(0, i)) > 0.8 ? 1 : 0;
    return static_cast<double>(k) / n;
  };
  EXPECT_GT(tip_share(Distribution::kCurvature), 1.5 * tip_share(Distribution::kUniform));
  const PointCloud cube =
      sample_shape(Shape::kCube, {.n = n, .seed = 4, .distribution = Distribution::kCurvature});
  std::size_t near_edge = 0;
  for (Eigen::Index i = 0; i < cube.positions.cols(); ++i) {
    const Vector3d a = cube.positions.col(i).cwiseAbs();
    // Second-largest |coordinate| > 0.7: within 0.1 of an edge (uniform share 1 − 0.875² ≈ 0.23).
    std::array<double, 3> s{a.x(), a.y(), a.z()};
    std::sort(s.begin(), s.end());
    near_edge += s[1] > 0.7 ? 1 : 0;
  }
  EXPECT_GT(static_cast<double>(near_edge) / n, 0.4);
}

TEST(SynthSample, NoiseSigmaMatchesOption) {
  for (Shape shape : {Shape::kSphere, Shape::kDisc}) {
    const double noise = 0.004;
    const PointCloud cloud =
        sample_shape(shape, {.n = 20000, .seed = 8, .noise = noise, .distribution = Distribution::kUniform});
    const double sigma = noise * shape_bounds(shape).diagonal().norm();
    double sum_sq = 0.0, sum = 0.0;
    for (Eigen::Index i = 0; i < cloud.positions.cols(); ++i) {
      const Vector3d p = cloud.positions.col(i);
      // Signed offset along the normal: sphere |p| − 1, disc z.
      const double off = shape == Shape::kSphere ? p.norm() - 1.0 : p.z();
      sum += off;
      sum_sq += off * off;
    }
    const double n = static_cast<double>(cloud.size());
    const double measured = std::sqrt(sum_sq / n - (sum / n) * (sum / n));
    EXPECT_NEAR(measured / sigma, 1.0, 0.03) << name_of(shape);
    EXPECT_NEAR(sum / n, 0.0, 5 * sigma / std::sqrt(n)) << name_of(shape);
  }
}

TEST(SynthSample, RejectsBadOptions) {
  EXPECT_THROW(sample_shape(Shape::kSphere, {.n = 0}), Error);
  EXPECT_THROW(sample_shape(Shape::kSphere, {.n = 10, .noise = -0.1}), Error);
  EXPECT_THROW(sample_shape(Shape::kSphere, {.n = 10, .noise = std::nan("")}), Error);
  try {
    sample_shape(Shape::kSphere, {.n = 0});
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
  }
  EXPECT_THROW(truth_mesh(Shape::kSphere, {.target_faces = 10}), Error);
}

TEST(SynthNames, RoundTripAndAliases) {
  EXPECT_EQ(all_shapes().size(), 12u);
  for (Shape s : all_shapes()) {
    EXPECT_EQ(parse_shape(to_string(s)), s);
    std::string underscored(to_string(s));
    std::replace(underscored.begin(), underscored.end(), '-', '_');
    EXPECT_EQ(parse_shape(underscored), s);
  }
  EXPECT_FALSE(parse_shape("teapot").has_value());
  EXPECT_EQ(parse_distribution("blue_noise"), Distribution::kBlueNoise);
  EXPECT_EQ(parse_distribution("curvature"), Distribution::kCurvature);
  EXPECT_FALSE(parse_distribution("gaussian").has_value());
}

TEST(SynthTruth, TopologyOfEveryShapeMatchesExpected) {
  for (Shape shape : all_shapes()) {
    SCOPED_TRACE(name_of(shape));
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 20000});
    const MeshStats st = mesh_stats(mesh);
    const ExpectedTopology ex = expected_topology(shape);
    EXPECT_GT(mesh.num_triangles(), 10000u);
    EXPECT_LT(mesh.num_triangles(), 40000u);
    EXPECT_EQ(st.components, static_cast<std::size_t>(ex.components));
    EXPECT_EQ(st.genus, ex.genus);
    EXPECT_EQ(st.boundary_loops, static_cast<std::size_t>(ex.boundary_loops));
    EXPECT_TRUE(st.manifold);
    EXPECT_EQ(st.nonmanifold_edges, 0u);
    EXPECT_EQ(st.nonmanifold_vertices, 0u);
    EXPECT_EQ(st.degenerate_faces, 0u);
    EXPECT_EQ(st.duplicate_faces, 0u);
    EXPECT_EQ(st.isolated_vertices, 0u);
    EXPECT_EQ(st.orientable, ex.orientable);
    if (ex.orientable) {
      EXPECT_TRUE(st.consistently_oriented);
    }
    // Coarse tessellations keep the topology too.
    const MeshStats coarse = mesh_stats(truth_mesh(shape, {.target_faces = 300}));
    EXPECT_EQ(coarse.components, static_cast<std::size_t>(ex.components));
    EXPECT_EQ(coarse.genus, ex.genus);
    EXPECT_EQ(coarse.boundary_loops, static_cast<std::size_t>(ex.boundary_loops));
    EXPECT_TRUE(coarse.manifold);
  }
}

TEST(SynthTruth, VerticesOnSurfaceNormalsExactAndFacesOutward) {
  for (Shape shape : all_shapes()) {
    SCOPED_TRACE(name_of(shape));
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 8000});
    ASSERT_TRUE(mesh.has_normals());
    double worst = 0.0;
    for (Eigen::Index i = 0; i < mesh.vertices.cols(); ++i) {
      worst = std::max(worst, distance_to_surface(shape, mesh.vertices.col(i)));
      ASSERT_NEAR(mesh.normals.col(i).norm(), 1.0, 1e-12);
    }
    EXPECT_LT(worst, 1e-9);
    if (shape == Shape::kMobius) continue;  // no global orientation
    // Every face normal agrees with the mean of its vertices' exact normals.
    std::size_t disagree = 0;
    for (const Triangle& t : mesh.triangles) {
      const Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
      const Vector3d fn = (b - a).cross(c - a);
      Vector3d vn = mesh.normals.col(t[0]) + mesh.normals.col(t[1]) + mesh.normals.col(t[2]);
      if (shape == Shape::kCube) {
        // Edge and corner vertices carry one adjacent face's normal: use the face's own.
        const Vector3d centroid = (a + b + c) / 3.0;
        Eigen::Index axis = 0;
        centroid.cwiseAbs().maxCoeff(&axis);
        vn = Vector3d::Zero();
        vn[axis] = centroid[axis] > 0 ? 1.0 : -1.0;
      }
      disagree += fn.dot(vn) <= 0.0 ? 1 : 0;
    }
    EXPECT_EQ(disagree, 0u);
    if (expected_topology(shape).boundary_loops == 0) {
      double volume = 0.0;
      for (const Triangle& t : mesh.triangles) {
        volume += Vector3d(mesh.vertices.col(t[0]))
                      .dot(Vector3d(mesh.vertices.col(t[1])).cross(Vector3d(mesh.vertices.col(t[2]))));
      }
      volume /= 6.0;
      EXPECT_GT(volume, 0.0);
      if (shape == Shape::kSphere) {
        EXPECT_NEAR(volume, 4.0 / 3.0 * std::numbers::pi, 0.01);
      } else if (shape == Shape::kTorus) {
        EXPECT_NEAR(volume, 2 * std::numbers::pi * std::numbers::pi * 0.7 * 0.09, 0.01);
      } else if (shape == Shape::kCube) {
        EXPECT_NEAR(volume, 1.6 * 1.6 * 1.6, 1e-12);
      }
    }
  }
}

TEST(SynthTruth, FacesTrackTarget) {
  for (Shape shape : {Shape::kTorus, Shape::kDoubleTorus, Shape::kPlaneWithHoles}) {
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 50000});
    EXPECT_GT(mesh.num_triangles(), 35000u) << name_of(shape);
    EXPECT_LT(mesh.num_triangles(), 70000u) << name_of(shape);
  }
}

TEST(SynthBoundary, DistanceToBoundaryMatchesGeometry) {
  EXPECT_TRUE(std::isinf(distance_to_boundary(Shape::kSphere, Vector3d(0.3, 0, 0))));
  EXPECT_NEAR(distance_to_boundary(Shape::kDisc, Vector3d(0.25, 0, 0)), 0.75, 1e-15);
  EXPECT_NEAR(distance_to_boundary(Shape::kHemisphere, Vector3d(0, 0, 1)), std::sqrt(2.0), 1e-15);
  EXPECT_NEAR(distance_to_boundary(Shape::kOpenCylinder, Vector3d(0.5, 0, 0.7)), 0.3, 1e-15);
  EXPECT_NEAR(distance_to_boundary(Shape::kPlaneWithHoles, Vector3d(0.5, 0.5, 0)), 0.5, 1e-15);
  EXPECT_NEAR(distance_to_boundary(Shape::kPlaneWithHoles, Vector3d(0.5, -0.1, 0)), 0.2, 1e-15);
  // Möbius: a point of the rim is at distance 0, the centre line v = 0 at distance 0.3.
  EXPECT_NEAR(distance_to_boundary(Shape::kMobius, Vector3d(1.0, 0, 0)), 0.0, 1e-12);
  EXPECT_NEAR(distance_to_boundary(Shape::kMobius, Vector3d(0.7, 0, 0)), 0.3, 1e-9);
  // Truth-mesh boundary vertices lie on the true boundary for every open shape.
  for (Shape shape :
       {Shape::kHemisphere, Shape::kOpenCylinder, Shape::kDisc, Shape::kPlaneWithHoles, Shape::kMobius}) {
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 4000});
    std::map<std::pair<VertexIndex, VertexIndex>, int> edge_count;
    for (const Triangle& t : mesh.triangles) {
      for (int k = 0; k < 3; ++k) {
        VertexIndex a = t[k], b = t[(k + 1) % 3];
        if (a > b) std::swap(a, b);
        ++edge_count[{a, b}];
      }
    }
    std::size_t boundary_vertices = 0;
    for (const auto& [e, count] : edge_count) {
      if (count != 1) continue;
      ++boundary_vertices;
      EXPECT_LT(distance_to_boundary(shape, mesh.vertices.col(e.first)), 1e-9) << name_of(shape);
    }
    EXPECT_GT(boundary_vertices, 20u) << name_of(shape);
  }
}

}  // namespace
}  // namespace tessera

namespace tessera {
namespace {

TEST(SynthDistance, DistanceToSurfaceAgreesWithDenseTruthVertices) {
  // Oracle: the truth mesh's vertices lie on the surface, so for any query q the nearest
  // vertex is at least the exact distance away and at most that plus the mesh spacing.
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);  // test-only; values not pinned
  for (Shape shape : all_shapes()) {
    SCOPED_TRACE(name_of(shape) + " (seed 17)");
    const TriangleMesh mesh = truth_mesh(shape, {.target_faces = 60000});
    double spacing = 0.0;
    for (const Triangle& t : mesh.triangles) {
      for (int k = 0; k < 3; ++k) {
        spacing = std::max(spacing, (mesh.vertices.col(t[k]) - mesh.vertices.col(t[(k + 1) % 3])).norm());
      }
    }
    const PointCloud base =
        sample_shape(shape, {.n = 40, .seed = 17, .distribution = Distribution::kUniform});
    for (Eigen::Index i = 0; i < base.positions.cols(); ++i) {
      const Vector3d q = base.positions.col(i) + 0.05 * Vector3d(unit(rng), unit(rng), unit(rng));
      double brute = std::numeric_limits<double>::infinity();
      for (Eigen::Index v = 0; v < mesh.vertices.cols(); ++v)
        brute = std::min(brute, (mesh.vertices.col(v) - q).norm());
      const double exact = distance_to_surface(shape, q);
      // The double torus's |f|/|∇f| is only first-order accurate in the blend.
      const double slack = shape == Shape::kDoubleTorus ? 2e-3 : 1e-9;
      EXPECT_GE(brute, exact - slack);
      EXPECT_LE(brute, exact + spacing);
    }
  }
}

}  // namespace
}  // namespace tessera
