// Quality of estimated + oriented normals against analytic normals (issue 3).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "normals/analytic.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {
namespace {

using test::Analytic;

struct Quality {
  double mean_deg = 0, p99_deg = 0;
  double outward_share = 0;  ///< share with n·truth > 0
  OrientResult orient;
  NormalResult estimate;
};

Quality measure(const PointCloud& truth, std::size_t k = 15, int threads = 0) {
  PointCloud in;
  in.positions = truth.positions;
  Quality q;
  q.estimate = estimate_normals(in, {.k = k, .threads = threads, .progress = {}});
  in.normals = q.estimate.normals;
  q.orient = orient_normals(in, {.k = k, .threads = threads, .progress = {}});
  const std::size_t n = truth.size();
  std::vector<double> err(n);
  std::size_t agree = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    const double d = q.orient.normals.col(j).dot(truth.normals.col(j));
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

void print(const char* what, double noise, const Quality& q) {
  std::printf("[normals] %-18s noise %.4f: mean %.3f deg, p99 %.3f deg, outward %.5f, comps %zu, bridges %zu, "
              "inconsistent %zu, seam %zu, orientable %d, outliers %zu\n",
              what, noise, q.mean_deg, q.p99_deg, q.outward_share, q.orient.components, q.orient.bridges,
              q.orient.inconsistent_edges, q.orient.largest_seam, q.orient.orientable ? 1 : 0, q.estimate.outliers);
}

constexpr std::uint64_t kSeed = 20261214;

TEST(NormalsQuality, AnalyticShapes) {
  std::printf("[normals] seed %llu, 20000 points, uniform\n", static_cast<unsigned long long>(kSeed));
  for (Analytic s : {Analytic::kSphere, Analytic::kTorus, Analytic::kHemisphere, Analytic::kDisc,
                     Analytic::kOpenCylinder, Analytic::kPlaneWithHoles, Analytic::kCube, Analytic::kMobius}) {
    for (double noise : {0.0, 0.002}) {
      const auto cloud = test::analytic_cloud(s, 20000, kSeed, noise);
      const auto q = measure(cloud);
      print(test::name(s), noise, q);
    }
  }
}

}  // namespace
}  // namespace tessera
