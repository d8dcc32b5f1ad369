// Per-cell topology of the trilinear interpolant against brute-force sampling, and every one of
// the 256 corner sign configurations meshed in isolation.

#include "mc/cell_topology.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "mc_test_util.hpp"

namespace tessera {
namespace {

using mc_detail::cell_topology;
using mc_detail::CellTopology;

double nudge(double v) {
  // Keep values away from the iso-value so that ties (which the oracle cannot see) do not occur.
  if (std::abs(v) < 1e-3) return v < 0 ? -1e-3 : 1e-3;
  return v;
}

TEST(McFace, AsymptoticDeciderOnHandValues) {
  // g00 = g11 = −1, g10 = g01 = 1: the saddle is exactly 0 (a tie) and counts as positive.
  EXPECT_FALSE(mc_detail::face_joins_negatives(-1, 1, 1, -1));
  // Strongly negative diagonal: saddle (4 − 1)/(−6) < 0, negatives joined.
  EXPECT_TRUE(mc_detail::face_joins_negatives(-2, 1, 1, -2));
  EXPECT_FALSE(mc_detail::face_joins_negatives(-0.5, 1, 1, -0.5));
  // The other diagonal negative.
  EXPECT_TRUE(mc_detail::face_joins_negatives(1, -2, -2, 1));
  EXPECT_FALSE(mc_detail::face_joins_negatives(1, -0.5, -0.5, 1));
}

TEST(McCell, SingleCornerIsOneTriangleLoop) {
  std::array<double, 8> g{};
  g.fill(1.0);
  g[0] = -1.0;
  const CellTopology t = cell_topology(g);
  EXPECT_EQ(t.num_loops, 1);
  EXPECT_EQ(t.loop_offset[1], 3);
  EXPECT_EQ(t.ambiguous_faces, 0);
  EXPECT_EQ(t.tunnel[0], -1);
  EXPECT_FALSE(t.conflict);
}

TEST(McCell, BodyDiagonalTunnelDecidedByInteriorTest) {
  // MC33 case 4: corners 0 and 7 negative. With weakly positive other corners the interior
  // joins them (4.1.2, a tunnel); with strongly positive ones it does not (4.1.1).
  std::array<double, 8> g{};
  g.fill(0.05);
  g[0] = g[7] = -1.0;
  CellTopology t = cell_topology(g);
  EXPECT_EQ(t.num_loops, 2);
  EXPECT_TRUE(t.interior_tested);
  EXPECT_GE(t.tunnel[0], 0);
  EXPECT_EQ(t.region[7], 0);
  EXPECT_EQ(mc_test::sampled_cell_regions(g, 32), t.region);
  g.fill(1.0);
  g[0] = g[7] = -1.0;
  t = cell_topology(g);
  EXPECT_TRUE(t.interior_tested);
  EXPECT_EQ(t.tunnel[0], -1);
  EXPECT_EQ(t.region[7], 7);
  EXPECT_EQ(mc_test::sampled_cell_regions(g, 32), t.region);
}

// The region partition (components of {g<0} and {g≥0} implied by the surface built) must match
// a brute-force 6-connected sampling of the interpolant wherever two sampling resolutions
// agree. Configurations are drawn per sign pattern so that every ambiguous case is frequent.
TEST(McCell, RegionsMatchSampledInterpolant) {
  const unsigned seed = 20241214;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  // Magnitudes spread over two decades: tunnels need strong corners of one sign and weak ones
  // of the other.
  std::uniform_real_distribution<double> expo(-2.0, 0.0);
  std::size_t compared = 0, skipped = 0, refined = 0, tunnels = 0, interior = 0, conflicts = 0;
  for (int pattern = 0; pattern < 256; ++pattern) {
    for (int rep = 0; rep < 16; ++rep) {
      std::array<double, 8> g{};
      for (int c = 0; c < 8; ++c) {
        const double m = nudge(std::pow(10.0, expo(rng)));
        g[static_cast<std::size_t>(c)] = ((pattern >> c) & 1) ? -std::abs(m) : std::abs(m);
      }
      const CellTopology t = cell_topology(g);
      conflicts += t.conflict;
      tunnels += t.tunnel[0] >= 0;
      interior += t.interior_tested;
      // Only cells with a question to answer pay for the fine oracle.
      const bool hard = t.ambiguous_faces != 0 || t.interior_tested;
      const auto coarse = mc_test::sampled_cell_regions(g, hard ? 16 : 6);
      auto fine = mc_test::sampled_cell_regions(g, hard ? 40 : 12);
      if (coarse != fine) {
        ++skipped;
        continue;
      }
      // Sampling converges from the coarse side only: a thin tunnel or neck can hide from both
      // resolutions. Before calling a mismatch, look again much finer.
      if (fine != t.region) {
        ++refined;
        fine = mc_test::sampled_cell_regions(g, 150);
        if (fine != mc_test::sampled_cell_regions(g, 200)) {
          ++skipped;
          continue;
        }
      }
      ++compared;
      ASSERT_EQ(t.region, fine) << "pattern " << pattern << " rep " << rep << " built " << mc_test::labels_str(t.region)
                                << " sampled " << mc_test::labels_str(fine);
      // Each loop bounds a disc or the two tunnel loops bound an annulus: the regions count
      // is loops + 1 − tunnels (a properly embedded genus-0 surface in a ball).
      std::size_t regions = 0;
      for (int c = 0; c < 8; ++c) regions += t.region[static_cast<std::size_t>(c)] == c;
      EXPECT_EQ(regions, static_cast<std::size_t>(t.num_loops + 1 - (t.tunnel[0] >= 0 ? 1 : 0)));
    }
  }
  std::printf("compared %zu, skipped (oracle unstable) %zu, refined %zu, interior tests %zu, tunnels %zu, conflicts %zu\n",
              compared, skipped, refined, interior, tunnels, conflicts);
  EXPECT_EQ(conflicts, 0u);
  EXPECT_GT(tunnels, 25u);  // the interior test really was exercised
  EXPECT_LT(skipped, compared / 20);
}

// One cell with given corner signs inside positive padding: the lattice is 4³ points, the
// cell's corners are the inner 2³. Every configuration, several magnitudes each, must give a
// closed, oriented, manifold mesh whose topology matches voxel sampling of the interpolant.
TEST(McCell, All256ConfigurationsInIsolation) {
  const unsigned seed = 7;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> mag(0.05, 1.0);
  GridSpec grid;
  grid.cells = {3, 3, 3};
  std::size_t compared = 0, skipped = 0, refined = 0;
  for (int pattern = 0; pattern < 256; ++pattern) {
    for (int rep = 0; rep < 3; ++rep) {
      std::vector<double> v(64);
      for (auto& x : v) x = mag(rng);
      for (int c = 0; c < 8; ++c) {
        const int i = 1 + (c & 1), j = 1 + ((c >> 1) & 1), k = 1 + ((c >> 2) & 1);
        const double m = mag(rng);
        v[static_cast<std::size_t>(i + 4 * (j + 4 * k))] = ((pattern >> c) & 1) ? -m : m;
      }
      const McResult r = marching_cubes_dense(grid, v, {.block_cells = 2, .threads = 1});
      if (pattern == 0) {
        EXPECT_EQ(r.mesh.num_triangles(), 0u);
        continue;
      }
      ASSERT_TRUE(mc_test::closed_manifold(r.mesh)) << "pattern " << pattern << " rep " << rep;
      EXPECT_EQ(r.topology_conflicts, 0u);
      const MeshStats s = mesh_stats(r.mesh);
      long chi = 0;
      for (const auto& c : s.per_component) {
        EXPECT_EQ(c.euler_characteristic % 2, 0);
        EXPECT_LE(c.euler_characteristic, 2);
        chi += c.euler_characteristic;
      }
      const auto a = mc_test::voxel_topology(grid, v, 6);
      auto b = mc_test::voxel_topology(grid, v, 12);
      if (!(a == b)) {
        ++skipped;
        continue;
      }
      ++compared;
      // A neck thinner than the sampling can hide from both resolutions, and the whole-grid
      // sampling converges slowly there. Then check every ambiguous cell's topology against
      // a fine per-cell sampling instead (it converges much faster).
      if (chi != 2 * b.euler || s.components != b.negative_components + b.positive_components - 1) {
        ++refined;
        EXPECT_EQ(mc_test::hard_cells_mismatching(grid, v, 200), 0u) << "pattern " << pattern << " rep " << rep;
      }
    }
  }
  std::printf("compared %zu, skipped (oracle unstable) %zu, refined %zu\n", compared, skipped, refined);
  EXPECT_LT(skipped, compared / 10);
}

TEST(McCell, PositiveTunnelMakesATorus) {
  // Corners 0 and 7 of the middle cell positive (like the padding), the other six negative and
  // weak: the positive region passes through the cell along its diagonal, so the negative
  // region is a solid torus (genus 1). With strong negatives the diagonal is blocked: a sphere.
  GridSpec grid;
  grid.cells = {3, 3, 3};
  for (double weak : {0.05, 1.0}) {
    std::vector<double> v(64, 1.0);
    for (int c = 1; c < 7; ++c) {
      const int i = 1 + (c & 1), j = 1 + ((c >> 1) & 1), k = 1 + ((c >> 2) & 1);
      v[static_cast<std::size_t>(i + 4 * (j + 4 * k))] = -weak;
    }
    const McResult r = marching_cubes_dense(grid, v);
    ASSERT_TRUE(mc_test::closed_manifold(r.mesh));
    const MeshStats s = mesh_stats(r.mesh);
    EXPECT_EQ(s.components, 1u);
    EXPECT_EQ(s.genus, weak < 0.5 ? 1 : 0) << "weak " << weak;
    EXPECT_EQ(r.tunnels, weak < 0.5 ? 1u : 0u);
  }
}

}  // namespace
}  // namespace tessera
