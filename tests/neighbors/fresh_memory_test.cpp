// The neighbour stage's memory helpers: prefault() and the threaded resize_fresh() leave
// contents as they are (fresh blocks zero), bounding_box() is the exact box for any thread
// count and refuses NaN, UninitArray keeps what is written.

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "neighbors/grid_knn_detail.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

TEST(FreshMemory, PrefaultKeepsContents) {
  // Seed 20261216; 3M + 5 entries (12 MB: several 2 MiB pieces and a ragged head and tail).
  std::mt19937 rng(20261216);
  std::vector<std::uint32_t> v(3'000'005);
  for (auto& x : v) x = static_cast<std::uint32_t>(rng());
  const std::vector<std::uint32_t> copy = v;
  for (int threads : {1, 2, 0}) {
    detail::prefault(v.data(), v.size() * sizeof(std::uint32_t), threads);
    ASSERT_EQ(v, copy) << "threads " << threads;
  }
  detail::prefault(nullptr, 0, 2);  // nothing to do
  detail::prefault(v.data() + 1, 100, 2);  // small: left to the first touch
  EXPECT_EQ(v, copy);
}

TEST(FreshMemory, ThreadedResizeFreshGivesZerosOfTheRightSize) {
  for (int threads : {1, 2}) {
    std::vector<float> f;
    detail::resize_fresh(f, 5'000'001, threads);
    ASSERT_EQ(f.size(), 5'000'001u);
    std::size_t nonzero = 0;
    for (float x : f) nonzero += x != 0.0f ? 1 : 0;
    EXPECT_EQ(nonzero, 0u);
    std::vector<std::uint8_t> small;
    detail::resize_fresh(small, 7, threads);
    EXPECT_EQ(small, std::vector<std::uint8_t>(7, 0));
  }
}

TEST(FreshMemory, BoundingBoxIsExactForAnyThreadCount) {
  // Seed 20261217; sizes around the 65536-point chunk and one point.
  std::mt19937 rng(20261217);
  std::normal_distribution<double> g(0.0, 10.0);
  for (const Eigen::Index n : {Eigen::Index{1}, Eigen::Index{65535}, Eigen::Index{65537}, Eigen::Index{200001}}) {
    Eigen::Matrix3Xd p(3, n);
    for (Eigen::Index j = 0; j < p.size(); ++j) p.data()[j] = g(rng);
    const Eigen::Vector3d lo = p.rowwise().minCoeff(), hi = p.rowwise().maxCoeff();
    for (int threads : {1, 2}) {
      Eigen::Vector3d l, h;
      ASSERT_TRUE(detail::bounding_box(p, threads, l, h));
      EXPECT_EQ(l, lo) << n << " points, threads " << threads;
      EXPECT_EQ(h, hi) << n << " points, threads " << threads;
    }
    // A NaN anywhere (first point, last point) is refused.
    for (const Eigen::Index at : {Eigen::Index{0}, n - 1}) {
      Eigen::Matrix3Xd q = p;
      q(1, at) = std::numeric_limits<double>::quiet_NaN();
      Eigen::Vector3d l, h;
      EXPECT_FALSE(detail::bounding_box(q, 2, l, h)) << n << " points, NaN at " << at;
    }
  }
}

TEST(FreshMemory, UninitArrayKeepsWritesAndSwaps) {
  detail::UninitArray<std::uint64_t> a(1'000'000), b(3);
  for (std::size_t i = 0; i < 1'000'000; ++i) a[i] = i * 2654435761u;
  b[0] = 1;
  b[1] = 2;
  b[2] = 3;
  a.swap(b);
  EXPECT_EQ(a[2], 3u);
  for (std::size_t i = 0; i < 1'000'000; i += 999) ASSERT_EQ(b[i], i * 2654435761u);
}

TEST(FreshMemory, IndexCopiesThePointsExactly) {
  // The index's own copy is written in parallel chunks: bit-identical to the input.
  std::mt19937 rng(20261218);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd p(3, 100003);
  for (Eigen::Index j = 0; j < p.size(); ++j) p.data()[j] = u(rng);
  for (int threads : {1, 2}) {
    const KnnIndex index(p, threads);
    EXPECT_EQ(index.points(), p);
  }
}

}  // namespace
}  // namespace tessera
