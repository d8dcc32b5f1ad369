// Oracle test for the Delaunay-neighbour pass (dissertation §4.5): on random tangent-plane
// neighbourhoods, the Graham-style pass must return exactly the points whose bisector with
// the origin bounds the origin's Voronoi cell by a segment of positive length, found by
// brute force (an empty circle through the origin and q exists).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numeric>
#include <random>
#include <vector>

#include "ldt/local_delaunay.hpp"

namespace {

using tessera::detail::local_delaunay;
using tessera::detail::LocalFan;
using tessera::detail::LocalFanScratch;
using tessera::detail::pseudo_angle;

/// Brute force: q_i is a Delaunay neighbour of the origin iff the part of its bisector line
/// {x : x·q_i = |q_i|²/2} that is at least as close to the origin as to every other q_j has
/// positive length. Parametrise x = q_i/2 + t·perp(q_i) and intersect the 1D constraints.
std::vector<std::uint32_t> brute_force_neighbors(const std::vector<Eigen::Vector2d>& q) {
  std::vector<std::uint32_t> out;
  for (std::size_t i = 0; i < q.size(); ++i) {
    const Eigen::Vector2d base = q[i] / 2.0;
    const Eigen::Vector2d dir(-q[i].y(), q[i].x());
    double lo = -1e300, hi = 1e300;
    for (std::size_t j = 0; j < q.size() && lo < hi; ++j) {
      if (j == i) continue;
      // x·q_j ≤ |q_j|²/2  ⇔  t·(dir·q_j) ≤ |q_j|²/2 − base·q_j
      const double a = dir.dot(q[j]);
      const double b = q[j].squaredNorm() / 2.0 - base.dot(q[j]);
      if (a > 0) hi = std::min(hi, b / a);
      else if (a < 0) lo = std::max(lo, b / a);
      else if (b < 0) hi = lo - 1.0;  // parallel and excluded
    }
    if (hi - lo > 1e-12) out.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

/// Is the origin's cell unbounded: do all points fit in a closed half-plane through it?
bool brute_force_open(const std::vector<Eigen::Vector2d>& q) {
  for (const auto& a : q) {
    // Candidate half-plane boundaries: lines through the origin and a point.
    for (int side : {1, -1}) {
      bool all = true;
      for (const auto& b : q) {
        const double c = side * (a.x() * b.y() - a.y() * b.x());
        if (c < 0) {
          all = false;
          break;
        }
      }
      if (all) return true;
    }
  }
  return q.size() <= 1;
}

TEST(LocalDelaunay, PseudoAngleIsMonotone) {
  double prev = -1.0;
  for (int i = 0; i < 3600; ++i) {
    const double a = i * (2.0 * M_PI / 3600.0);
    const double key = pseudo_angle(std::cos(a), std::sin(a));
    EXPECT_GT(key, prev) << "at angle " << a;
    EXPECT_GE(key, 0.0);
    EXPECT_LT(key, 4.0);
    prev = key;
  }
}

// pseudo_angle picks its quadrant's formula with masks: it must equal the branching
// reference bit for bit (the angular order, the ties and the gap widths all come from it),
// including points on the axes and signed zeros.
TEST(LocalDelaunay, PseudoAngleEqualsTheBranchingFormulaBitForBit) {
  auto reference = [](double x, double y) {
    if (y >= 0.0) return x >= 0.0 ? y / (x + y) : 1.0 - x / (-x + y);
    return x < 0.0 ? 2.0 - y / (-x - y) : 3.0 + x / (x - y);
  };
  auto same_bits = [](double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; };
  const std::uint64_t seed = 20261215;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::pair<double, double>> points;
  for (double a : {0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 3.5e7, -2.25}) {
    for (double b : {0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 3.5e7, -2.25}) {
      if (a != 0.0 || b != 0.0) points.emplace_back(a, b);
    }
  }
  for (int i = 0; i < 200000; ++i) {
    const double scale = std::ldexp(1.0, static_cast<int>(rng() % 80) - 40);
    points.emplace_back(scale * u(rng), scale * u(rng));
  }
  for (const auto& [x, y] : points) {
    ASSERT_TRUE(same_bits(pseudo_angle(x, y), reference(x, y))) << "at (" << x << ", " << y << ")";
  }
#if defined(__SSE2__)
  // The two-lane form (the pass keys two points at a time), each lane against the reference.
  for (std::size_t i = 0; i + 1 < points.size(); ++i) {
    const auto [x0, y0] = points[i];
    const auto [x1, y1] = points[i + 1];
    alignas(16) double lanes[2];
    _mm_store_pd(lanes, tessera::detail::pseudo_angle2(_mm_set_pd(x1, x0), _mm_set_pd(y1, y0)));
    ASSERT_TRUE(same_bits(lanes[0], reference(x0, y0))) << "at (" << x0 << ", " << y0 << ")";
    ASSERT_TRUE(same_bits(lanes[1], reference(x1, y1))) << "at (" << x1 << ", " << y1 << ")";
  }
#endif
}

TEST(LocalDelaunay, MatchesBruteForceEmptyCircle) {
  const std::uint64_t seed = 20261214;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  LocalFanScratch scratch;
  LocalFan fan;
  int open_cases = 0, closed_cases = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 40);
    std::vector<Eigen::Vector2d> q;
    const int kind = trial % 4;
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    while (static_cast<int>(q.size()) < n) {
      Eigen::Vector2d p(u(rng), u(rng));
      if (kind == 1 && p.y() < 0.05) continue;            // half-plane: a boundary point
      if (kind == 2 && p.norm() < 0.3) continue;          // an annulus, like a real neighbourhood
      if (kind == 3) p *= 1.0 + 20.0 * (rng() % 2);      // two scales
      if (p.squaredNorm() < 1e-6) continue;
      q.push_back(p);
    }
    local_delaunay(q, scratch, fan);
    std::vector<std::uint32_t> got = fan.neighbors;
    std::sort(got.begin(), got.end());
    const auto want = brute_force_neighbors(q);
    ASSERT_EQ(got, want) << "trial " << trial << " n " << n;
    ASSERT_EQ(fan.open, brute_force_open(q)) << "trial " << trial;
    (fan.open ? open_cases : closed_cases)++;
    // Neighbours come counter-clockwise; consecutive ones close a triangle unless the gap is ≥ π.
    const std::size_t k = fan.neighbors.size();
    std::size_t open_gaps = 0;
    for (std::size_t i = 0; i < k; ++i) {
      const auto& a = q[fan.neighbors[i]];
      const auto& b = q[fan.neighbors[(i + 1) % k]];
      const double cr = a.x() * b.y() - a.y() * b.x();
      if (fan.closes[i]) EXPECT_GT(cr, 0.0);
      else ++open_gaps;
    }
    EXPECT_EQ(open_gaps > 0, fan.open) << "trial " << trial;
  }
  EXPECT_GT(open_cases, 500);
  EXPECT_GT(closed_cases, 500);
}

TEST(LocalDelaunay, SameDirectionKeepsNearest) {
  std::vector<Eigen::Vector2d> q = {{1, 0}, {2, 0}, {0, 1}, {-1, 0}, {0, -1}};
  LocalFanScratch scratch;
  LocalFan fan;
  local_delaunay(q, scratch, fan);
  std::vector<std::uint32_t> got = fan.neighbors;
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, (std::vector<std::uint32_t>{0, 2, 3, 4}));
  EXPECT_FALSE(fan.open);
  for (auto c : fan.closes) EXPECT_TRUE(c);
}

TEST(LocalDelaunay, EmptyAndSingle) {
  LocalFanScratch scratch;
  LocalFan fan;
  local_delaunay({}, scratch, fan);
  EXPECT_TRUE(fan.neighbors.empty());
  std::vector<Eigen::Vector2d> one = {{0.5, 0.5}};
  local_delaunay(one, scratch, fan);
  EXPECT_EQ(fan.neighbors.size(), 1u);
  EXPECT_TRUE(fan.open);
}

}  // namespace

namespace {

// The eight grid neighbours of the origin (id 50); each diagonal corner is cocircular with
// the origin and its two axis neighbours, and stays iff the quad's lowest id is on the
// diagonal through it (the origin or the corner).
TEST(LocalDelaunay, CocircularQuadsFollowTheLowestId) {
  const std::vector<Eigen::Vector2d> q = {{1, 0}, {1, 1}, {0, 1}, {-1, 1}, {-1, 0}, {-1, -1}, {0, -1}, {1, -1}};
  // (1,0)=20 (1,1)=1 (0,1)=3: lowest 1 is the corner → kept.
  // (0,1)=3 (-1,1)=90 (-1,0)=55: lowest 3 is an axis neighbour → dropped.
  // (-1,0)=55 (-1,-1)=70 (0,-1)=80: lowest is the origin (50) → kept.
  // (0,-1)=80 (1,-1)=95 (1,0)=20: lowest 20 is an axis neighbour → dropped.
  const std::vector<std::uint32_t> ids = {20, 1, 3, 90, 55, 70, 80, 95};
  LocalFanScratch scratch;
  LocalFan fan;
  local_delaunay(q, scratch, fan, ids, 50);
  std::vector<std::uint32_t> got = fan.neighbors;
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, (std::vector<std::uint32_t>{0, 1, 2, 4, 5, 6}));
  EXPECT_FALSE(fan.open);
  // Without ids the pass keeps the plain rule (cocircular corners dropped).
  local_delaunay(q, scratch, fan);
  got = fan.neighbors;
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, (std::vector<std::uint32_t>{0, 2, 4, 6}));
}

}  // namespace

namespace {

using tessera::detail::local_delaunay_grow;

// local_delaunay_grow (the two-pass form ldt.cpp uses: a prefix of the points, then all of
// them, keys and order of the prefix reused) must give exactly local_delaunay's fan on the
// points listed in rank order — neighbours, their cyclic order, open and closes — including
// same-direction ties (broken by rank) and cocircular grid quads (decided by ids).
TEST(LocalDelaunay, GrowingPrefixEqualsOneShotInRankOrder) {
  const std::uint64_t seed = 20261216;
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  LocalFanScratch grow_scratch, ref_scratch;
  LocalFan grow_fan, ref_fan;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int reused = 0;
  for (int trial = 0; trial < 6000; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 60);  // past the insertion sort's limit too
    const int kind = trial % 4;
    std::vector<Eigen::Vector2d> q;
    while (static_cast<int>(q.size()) < n) {
      Eigen::Vector2d p(u(rng), u(rng));
      if (kind == 1) p = Eigen::Vector2d(std::round(p.x() * 3.0), std::round(p.y() * 3.0));  // grid: ties
      if (kind == 2 && !q.empty() && rng() % 3 == 0) p = q[rng() % q.size()] * (rng() % 2 ? 1.0 : 2.0);  // same direction
      if (kind == 3 && p.y() < 0.05) continue;  // half-plane: open cells
      if (p.squaredNorm() < 1e-6) continue;
      q.push_back(p);
    }
    std::vector<std::uint32_t> ids(q.size()), rank(q.size());
    for (std::size_t i = 0; i < q.size(); ++i) ids[i] = static_cast<std::uint32_t>(rng() % 1000);
    std::iota(rank.begin(), rank.end(), 0u);
    std::shuffle(rank.begin(), rank.end(), rng);
    // Reference: the points in rank order (position = rank).
    std::vector<Eigen::Vector2d> by_rank(q.size());
    std::vector<std::uint32_t> ids_by_rank(q.size());
    for (std::size_t i = 0; i < q.size(); ++i) {
      by_rank[rank[i]] = q[i];
      ids_by_rank[rank[i]] = ids[i];
    }
    const std::uint32_t self = static_cast<std::uint32_t>(rng() % 1000);
    local_delaunay(by_rank, ref_scratch, ref_fan, ids_by_rank, self);
    const std::size_t from = rng() % (q.size() + 1);
    if (from > 0) {
      local_delaunay_grow(std::span<const Eigen::Vector2d>(q.data(), from), std::span<const std::uint32_t>(rank.data(), from),
                          std::span<const std::uint32_t>(ids.data(), from), self, 0, grow_scratch, grow_fan);
      ++reused;
    }
    local_delaunay_grow(q, rank, ids, self, from, grow_scratch, grow_fan);
    std::vector<std::uint32_t> got(grow_fan.neighbors.size());
    for (std::size_t i = 0; i < got.size(); ++i) got[i] = rank[grow_fan.neighbors[i]];
    ASSERT_EQ(got, ref_fan.neighbors) << "trial " << trial << " n " << n << " from " << from;
    ASSERT_EQ(grow_fan.closes, ref_fan.closes) << "trial " << trial;
    ASSERT_EQ(grow_fan.open, ref_fan.open) << "trial " << trial;
  }
  EXPECT_GT(reused, 3000);
}

}  // namespace
