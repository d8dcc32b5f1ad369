// Paper reproduction (CCCG 2004 §3, Figs. 2, 4, 5) with the default parameters: topology of
// synthetic shapes with known genus, distance to the truth, outliers on boundaries, large α on
// sharp edges, and the Stanford bunny when the data folder is present.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "support/support.hpp"
#include "tessera/core/error.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/kernel/reconstruct_kernel.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/synth/shapes.hpp"

namespace {

using tessera::Shape;

tessera::PointCloud sample(Shape shape, std::size_t n, std::uint64_t seed) {
  std::printf("%s: %zu points, seed %llu\n", std::string(tessera::to_string(shape)).c_str(), n, static_cast<unsigned long long>(seed));
  return tessera::sample_shape(shape, {.n = n, .seed = seed});
}

struct TopologyCase {
  Shape shape;
  std::size_t n;
  bool check_distance;
};

class KernelTopology : public ::testing::TestWithParam<TopologyCase> {};

TEST_P(KernelTopology, ClosedManifoldRightGenus) {
  const TopologyCase tc = GetParam();
  const tessera::PointCloud cloud = sample(tc.shape, tc.n, 7);
  const tessera::KernelResult r = tessera::reconstruct_kernel(cloud);
  ASSERT_TRUE(r.solution.converged);
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  const tessera::ExpectedTopology ex = tessera::expected_topology(tc.shape);
  std::printf("  gamma %.4g C %.4g SVs %zu, %zu faces, %zu components, genus %ld, cavities removed %zu\n", r.gamma, r.C,
              r.solution.support_vectors, st.faces, st.components, st.genus, r.cavity_components_removed);
  EXPECT_TRUE(st.manifold);
  EXPECT_TRUE(st.consistently_oriented);
  EXPECT_EQ(st.boundary_edges, 0u);
  EXPECT_EQ(st.components, static_cast<std::size_t>(ex.components));
  for (const tessera::ComponentStats& c : st.per_component) EXPECT_EQ(c.genus, ex.genus / ex.components);
  EXPECT_EQ(st.genus, ex.genus);
  if (tc.check_distance) {
    const tessera::DistanceStats d = tessera::surface_distance(r.mesh, tessera::truth_mesh(tc.shape), {.samples = 50000});
    std::printf("  Hausdorff %.4f of the diagonal\n", d.hausdorff_relative);
    EXPECT_LT(d.hausdorff_relative, 0.01);
  }
}

INSTANTIATE_TEST_SUITE_P(Paper, KernelTopology,
                         ::testing::Values(TopologyCase{Shape::kThreeRings, 6000, false}, TopologyCase{Shape::kKnottedTorus, 10000, false},
                                           TopologyCase{Shape::kSphere, 20000, true}, TopologyCase{Shape::kTorus, 20000, true},
                                           TopologyCase{Shape::kDoubleTorus, 20000, true}),
                         [](const auto& info) {
                           std::string s(tessera::to_string(info.param.shape));
                           std::replace(s.begin(), s.end(), '-', '_');
                           return s;
                         });

// Paper Fig. 4: with a small C the outliers (α = C) are the boundary points. "Small" here:
// C = 1/(0.2 n) = 5/n (up to 20% may be outliers). Measured on the open cylinder, 6,000 points,
// seed 3: C = 20/n and 10/n give 0 and 2 outliers (the largest α is 10.5/n), 5/n gives 83
// (80 on the rims), 2/n gives 719 (269 on the rims: C that small pushes interior points out).
constexpr double kOutlierFraction = 0.2;
class KernelOutliers : public ::testing::TestWithParam<Shape> {};

TEST_P(KernelOutliers, OutliersMarkBoundaries) {
  const Shape shape = GetParam();
  const tessera::PointCloud cloud = sample(shape, 6000, 3);
  tessera::KnnIndex index(cloud.positions);
  const double s = tessera::median_spacing(index);
  tessera::SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(s, tessera::kDefaultSpacingFactor);
  o.C = tessera::c_from_outlier_fraction(kOutlierFraction, cloud.size());
  const tessera::SvddSolution sol = tessera::solve_svdd(index, o);
  std::size_t near = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i)
    if (sol.status[i] == tessera::SvddStatus::kOutlier && tessera::distance_to_boundary(shape, cloud.positions.col(static_cast<Eigen::Index>(i))) <= 2 * s) ++near;
  std::printf("  spacing %.4g, %zu outliers, %zu within two spacings of the boundary\n", s, sol.outliers, near);
  ASSERT_GT(sol.outliers, 10u);
  EXPECT_GE(static_cast<double>(near), 0.8 * static_cast<double>(sol.outliers));
}

INSTANTIATE_TEST_SUITE_P(Paper, KernelOutliers, ::testing::Values(Shape::kOpenCylinder, Shape::kHemisphere),
                         [](const auto& info) {
                           std::string s(tessera::to_string(info.param));
                           std::replace(s.begin(), s.end(), '-', '_');
                           return s;
                         });

// Paper Fig. 5: points near the cube's sharp edges get larger weights than face points.
TEST(KernelFeatures, LargeAlphaOnCubeEdges) {
  const tessera::PointCloud cloud = sample(Shape::kCube, 6000, 5);
  tessera::KnnIndex index(cloud.positions);
  const double s = tessera::median_spacing(index);
  tessera::SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(s, tessera::kDefaultSpacingFactor);
  o.C = tessera::c_from_outlier_fraction(tessera::kDefaultOutlierFraction, cloud.size());
  const tessera::SvddSolution sol = tessera::solve_svdd(index, o);
  double edge_sum = 0, face_sum = 0;
  std::size_t edge_n = 0, face_n = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    Eigen::Vector3d a = cloud.positions.col(static_cast<Eigen::Index>(i)).cwiseAbs();
    std::sort(a.data(), a.data() + 3);
    const double to_edge = 0.8 - a[1];  // on the face |x| = 0.8 of the cube [-0.8, 0.8]^3
    if (to_edge <= s) {
      edge_sum += sol.alpha[i], ++edge_n;
    } else if (to_edge > 3 * s) {
      face_sum += sol.alpha[i], ++face_n;
    }
  }
  const double edge_mean = edge_sum / static_cast<double>(edge_n), face_mean = face_sum / static_cast<double>(face_n);
  std::printf("  mean alpha: %zu edge points %.4g, %zu face points %.4g\n", edge_n, edge_mean, face_n, face_mean);
  ASSERT_GT(edge_n, 100u);
  EXPECT_GT(edge_mean, face_mean);
}

TEST(KernelReconstruct, DeterministicForAnyThreadCount) {
  const tessera::PointCloud cloud = sample(Shape::kTorus, 2000, 9);
  tessera::KernelOptions o;
  o.threads = 1;
  const tessera::KernelResult a = tessera::reconstruct_kernel(cloud, o);
  o.threads = 2;
  const tessera::KernelResult b = tessera::reconstruct_kernel(cloud, o);
  ASSERT_EQ(a.solution.alpha, b.solution.alpha);
  ASSERT_EQ(a.mesh.triangles, b.mesh.triangles);
  EXPECT_TRUE(a.mesh.vertices == b.mesh.vertices);
  EXPECT_GT(a.mesh.triangles.size(), 100u);
}

TEST(KernelReconstruct, ClearErrorsForParametersThatCannotWork) {
  const tessera::PointCloud cloud = sample(Shape::kSphere, 500, 2);
  tessera::KernelOptions o;
  o.gamma = 1e9;  // σ ≈ 2e-5, far below the spacing
  try {
    (void)tessera::reconstruct_kernel(cloud, o);
    FAIL() << "no error for a huge gamma";
  } catch (const tessera::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("own component"), std::string::npos) << what;
    EXPECT_NE(what.find("use gamma <="), std::string::npos) << what;
  }
  o.gamma = 1e-6;  // wider than the cloud
  EXPECT_THROW((void)tessera::reconstruct_kernel(cloud, o), tessera::Error);
  o.gamma = 0;
  o.C = 1e-5;  // n·C < 1
  EXPECT_THROW((void)tessera::reconstruct_kernel(cloud, o), tessera::Error);
  o.C = 0;
  o.resolution = 3;
  EXPECT_THROW((void)tessera::reconstruct_kernel(cloud, o), tessera::Error);
}

TEST(KernelReconstruct, StanfordBunny) {
  TESSERA_REQUIRE_DATA(points, "bunny.points.ply");
  TESSERA_REQUIRE_DATA(truth, "bunny.ply");
  const tessera::PointCloud cloud = tessera::read_point_cloud(points);
  // The defaults, as `tessera reconstruct --method kernel` runs them (docs/kernel.md).
  const tessera::KernelResult r = tessera::reconstruct_kernel(cloud);
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  std::printf("  bunny: %zu SVs, %zu faces, %zu components, genus %ld, boundary loops %zu\n", r.solution.support_vectors, st.faces,
              st.components, st.genus, st.boundary_loops);
  EXPECT_TRUE(st.manifold);
  EXPECT_EQ(st.boundary_edges, 0u);
  EXPECT_EQ(st.components, 1u);
  const tessera::DistanceStats d = tessera::surface_distance(r.mesh, tessera::read_mesh(truth), {.samples = 50000});
  std::printf("  Hausdorff %.4f of the diagonal\n", d.hausdorff_relative);
  EXPECT_LT(d.hausdorff_relative, 0.01);
}

}  // namespace
