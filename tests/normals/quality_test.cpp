// Quality of estimated + oriented normals against the synthetic shapes' exact normals
// (issue 3 "Quality"), plus the independent analytic clouds of analytic.hpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "normals/analytic.hpp"
#include "tessera/normals/normals.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

struct Quality {
  double mean_deg = 0, p99_deg = 0;
  double outward_share = 0;  ///< share with n·truth > 0
  OrientResult orient;
  NormalResult estimate;
};

Quality measure(const PointCloud& truth, std::size_t k = 15, int threads = 0) {
  PointCloud in;
  in.positions = truth.positions;
  const auto out = compute_oriented_normals(in, {.policy = NormalsPolicy::kEstimate, .k = k, .threads = threads, .progress = {}});
  Quality q;
  q.estimate = out.estimate;
  q.orient = out.orientation;
  const std::size_t n = truth.size();
  std::vector<double> err(n);
  std::size_t agree = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    const double d = out.cloud.normals.col(j).dot(truth.normals.col(j));
    err[i] = std::acos(std::min(1.0, std::abs(d))) * 180.0 / std::numbers::pi;
    agree += d > 0 ? 1 : 0;
  }
  double sum = 0;
  for (double e : err) sum += e;
  q.mean_deg = sum / static_cast<double>(n);
  std::sort(err.begin(), err.end());
  q.p99_deg = err[static_cast<std::size_t>(0.99 * static_cast<double>(n - 1))];
  q.outward_share = static_cast<double>(agree) / static_cast<double>(n);
  return q;
}

void print(const std::string& what, double noise, const Quality& q) {
  std::printf("[normals] %-28s noise %.4f: mean %6.3f deg, p99 %6.3f deg, outward %.5f, comps %zu, bridges %zu, "
              "inconsistent %zu, seam %zu, orientable %d, outliers %zu\n",
              what.c_str(), noise, q.mean_deg, q.p99_deg, q.outward_share, q.orient.components, q.orient.bridges,
              q.orient.inconsistent_edges, q.orient.largest_seam, q.orient.orientable ? 1 : 0, q.estimate.outliers);
}

constexpr std::uint64_t kSeed = 20261214;
constexpr std::size_t kPoints = 20000;

std::string label(Shape s, Distribution d) { return std::string(to_string(s)) + "/" + std::string(to_string(d)); }

TEST(NormalsQuality, AngularErrorNoiseFree) {
  std::printf("[normals] sample_shape seed %llu, %zu points, k 15\n", static_cast<unsigned long long>(kSeed), kPoints);
  for (Shape s : {Shape::kSphere, Shape::kTorus, Shape::kDoubleTorus, Shape::kKnottedTorus}) {
    for (Distribution d : {Distribution::kUniform, Distribution::kBlueNoise}) {
      const auto cloud = sample_shape(s, {.n = kPoints, .seed = kSeed, .noise = 0.0, .distribution = d});
      const auto q = measure(cloud);
      print(label(s, d), 0.0, q);
      EXPECT_LT(q.mean_deg, 1.0) << label(s, d);
      EXPECT_LT(q.p99_deg, 5.0) << label(s, d);
      EXPECT_EQ(q.outward_share, 1.0) << label(s, d);
      EXPECT_TRUE(q.orient.orientable) << label(s, d);
    }
  }
}

TEST(NormalsQuality, OrientationClosedOpenCube) {
  for (double noise : {0.0, 0.002}) {
    for (Distribution d : {Distribution::kUniform, Distribution::kBlueNoise}) {
      for (Shape s : {Shape::kSphere, Shape::kTorus, Shape::kDoubleTorus, Shape::kThreeRings, Shape::kKnottedTorus,
                      Shape::kHemisphere, Shape::kOpenCylinder, Shape::kDisc, Shape::kPlaneWithHoles, Shape::kCube}) {
        if (noise == 0.0 && d == Distribution::kBlueNoise &&
            (s == Shape::kSphere || s == Shape::kTorus || s == Shape::kDoubleTorus || s == Shape::kKnottedTorus)) {
          continue;  // already covered by AngularErrorNoiseFree
        }
        const auto cloud = sample_shape(s, {.n = kPoints, .seed = kSeed, .noise = noise, .distribution = d});
        const auto q = measure(cloud);
        print(label(s, d), noise, q);
        const auto topo = expected_topology(s);
        if (s == Shape::kCube) {
          EXPECT_GE(q.outward_share, 0.99) << label(s, d) << " noise " << noise;
        } else if (topo.boundary_loops == 0) {
          EXPECT_EQ(q.outward_share, 1.0) << label(s, d) << " noise " << noise;  // outward
        } else {
          // Open: consistently to one side (either side).
          EXPECT_EQ(std::max(q.outward_share, 1.0 - q.outward_share), 1.0) << label(s, d) << " noise " << noise;
        }
        EXPECT_EQ(q.orient.components, static_cast<std::size_t>(topo.components)) << label(s, d) << " noise " << noise;
        EXPECT_TRUE(q.orient.orientable) << label(s, d) << " noise " << noise;
      }
    }
  }
}

TEST(NormalsQuality, MobiusIsNonOrientable) {
  for (double noise : {0.0, 0.002}) {
    for (Distribution d : {Distribution::kUniform, Distribution::kBlueNoise}) {
      const auto cloud = sample_shape(Shape::kMobius, {.n = kPoints, .seed = kSeed, .noise = noise, .distribution = d});
      const auto q = measure(cloud);
      print(label(Shape::kMobius, d), noise, q);
      EXPECT_FALSE(q.orient.orientable) << label(Shape::kMobius, d) << " noise " << noise;
      EXPECT_EQ(q.orient.non_orientable_components.size(), 1u);
    }
  }
}

// The same properties on clouds sampled by formulas written in this test folder, so the
// normals stage is not only checked against the synth stage's own normals.
TEST(NormalsQuality, IndependentAnalyticClouds) {
  using test::Analytic;
  for (double noise : {0.0, 0.002}) {
    for (Analytic s : {Analytic::kSphere, Analytic::kTorus, Analytic::kHemisphere, Analytic::kDisc,
                       Analytic::kOpenCylinder, Analytic::kPlaneWithHoles, Analytic::kCube, Analytic::kMobius}) {
      const auto q = measure(test::analytic_cloud(s, kPoints, kSeed, noise));
      print(std::string("analytic ") + test::name(s), noise, q);
      if (s == Analytic::kMobius) {
        EXPECT_FALSE(q.orient.orientable);
      } else if (s == Analytic::kCube) {
        EXPECT_GE(q.outward_share, 0.99);
      } else if (s == Analytic::kSphere || s == Analytic::kTorus) {
        EXPECT_EQ(q.outward_share, 1.0) << test::name(s) << " " << noise;
      } else {
        EXPECT_EQ(std::max(q.outward_share, 1.0 - q.outward_share), 1.0) << test::name(s) << " " << noise;
      }
      if (s != Analytic::kMobius) {
        EXPECT_TRUE(q.orient.orientable) << test::name(s) << " " << noise;
      }
    }
  }
}

}  // namespace
}  // namespace tessera
