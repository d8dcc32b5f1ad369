// Pockets behind narrow mouths and the closing of the inside (docs/kernel.md, "Handles from the
// scan's holes"): exact checks against brute force on small lattices, a hand-made hollow box
// with mouths, and a sampled sphere with holes in it, the bunny's situation in miniature.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "kernel/pocket_detail.hpp"
#include "support/support.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/kernel/reconstruct_kernel.hpp"
#include "tessera/synth/shapes.hpp"

namespace {

using Dims = std::array<int, 3>;

std::size_t id(const Dims& d, int a, int b, int c) { return static_cast<std::size_t>(a + d[0] * (b + d[1] * c)); }

// Brute-force closing: the outside points farther than r from every inside point, grown back
// by r; every outside point the grown set misses is filled.
std::vector<std::uint8_t> brute_close(const Dims& d, const std::vector<std::uint8_t>& inside, double r) {
  const std::size_t total = inside.size();
  auto dist_sq = [&](std::size_t p, std::size_t q) {
    const long pa = static_cast<long>(p % d[0]), pb = static_cast<long>((p / d[0]) % d[1]), pc = static_cast<long>(p / (d[0] * d[1]));
    const long qa = static_cast<long>(q % d[0]), qb = static_cast<long>((q / d[0]) % d[1]), qc = static_cast<long>(q / (d[0] * d[1]));
    return static_cast<double>((pa - qa) * (pa - qa) + (pb - qb) * (pb - qb) + (pc - qc) * (pc - qc));
  };
  std::vector<std::uint8_t> deep(total, 0);
  for (std::size_t p = 0; p < total; ++p) {
    double best = INFINITY;
    for (std::size_t q = 0; q < total; ++q)
      if (inside[q]) best = std::min(best, dist_sq(p, q));
    deep[p] = best > r * r ? 1 : 0;
  }
  std::vector<std::uint8_t> fill(total, 0);
  for (std::size_t p = 0; p < total; ++p) {
    if (inside[p]) continue;
    double best = INFINITY;
    for (std::size_t q = 0; q < total; ++q)
      if (deep[q]) best = std::min(best, dist_sq(p, q));
    fill[p] = best > r * r ? 1 : 0;
  }
  return fill;
}

TEST(KernelPocket, ClosingMatchesBruteForceOnRandomLattices) {
  for (std::uint32_t seed : {1u, 2u, 3u, 4u}) {
    std::printf("random lattice, seed %u\n", seed);
    std::mt19937 rng(seed);
    const Dims d{11, 9, 10};
    std::vector<std::uint8_t> inside(static_cast<std::size_t>(d[0] * d[1] * d[2]));
    std::bernoulli_distribution coin(0.35);
    for (auto& v : inside) v = coin(rng) ? 1 : 0;
    for (double r : {1.0, 1.5, 2.2}) {
      std::size_t filled = 0;
      const std::vector<std::uint8_t> got = tessera::detail::close_inside(d, inside, r, filled);
      const std::vector<std::uint8_t> want = brute_close(d, inside, r);
      std::size_t want_count = 0;
      for (auto v : want) want_count += v;
      EXPECT_EQ(filled, want_count) << "r " << r;
      if (want_count == 0) {
        EXPECT_TRUE(got.empty());
      } else {
        EXPECT_EQ(got, want) << "r " << r;
      }
    }
  }
}

// A hollow box: walls 2 points thick around a 20³ interior, with square mouths of side w in
// two opposite walls.
std::vector<std::uint8_t> hollow_box(const Dims& d, int w) {
  std::vector<std::uint8_t> inside(static_cast<std::size_t>(d[0] * d[1] * d[2]), 0);
  const int lo = 6, hi = 29;  // outer walls at lo..lo+1 and hi-1..hi
  for (int c = lo; c <= hi; ++c)
    for (int b = lo; b <= hi; ++b)
      for (int a = lo; a <= hi; ++a) {
        const bool wall = a <= lo + 1 || a >= hi - 1 || b <= lo + 1 || b >= hi - 1 || c <= lo + 1 || c >= hi - 1;
        if (!wall) continue;
        const int mid = (lo + hi) / 2;
        const bool mouth = (c <= lo + 1 || c >= hi - 1) && std::abs(a - mid) < (w + 1) / 2 && std::abs(b - mid) < (w + 1) / 2;
        if (!mouth) inside[id(d, a, b, c)] = 1;
      }
  return inside;
}

TEST(KernelPocket, HollowBoxWithNarrowMouthsIsAPocket) {
  const Dims d{36, 36, 36};
  const std::vector<std::uint8_t> inside = hollow_box(d, 3);
  const tessera::detail::PocketLabels p = tessera::detail::find_pockets(d, inside, 4.0);
  EXPECT_EQ(p.pocket_cores, 1u);
  ASSERT_FALSE(p.pocket.empty());
  // The whole 20³ interior is pocket, nothing outside the box is, walls never are.
  for (int c = 8; c <= 27; ++c)
    for (int b = 8; b <= 27; ++b)
      for (int a = 8; a <= 27; ++a) EXPECT_EQ(p.pocket[id(d, a, b, c)], 1) << a << " " << b << " " << c;
  std::size_t outside_pocket = 0, wall_pocket = 0;
  for (int c = 0; c < d[2]; ++c)
    for (int b = 0; b < d[1]; ++b)
      for (int a = 0; a < d[0]; ++a) {
        const bool in_box = a >= 6 && a <= 29 && b >= 6 && b <= 29 && c >= 6 && c <= 29;
        if (!in_box) outside_pocket += p.pocket[id(d, a, b, c)];
        if (inside[id(d, a, b, c)]) wall_pocket += p.pocket[id(d, a, b, c)];
      }
  EXPECT_EQ(outside_pocket, 0u);
  EXPECT_EQ(wall_pocket, 0u);
  // The 9 + 9 mouth points (3 × 3 × 2 walls × 2 sides) are split: the inner wall layer goes to the pocket.
  EXPECT_EQ(p.pocket_points, 20u * 20 * 20 + 2 * 9);
  EXPECT_EQ(p.pocket[id(d, 17, 17, 7)], 1);
  EXPECT_EQ(p.pocket[id(d, 17, 17, 6)], 0);
}

TEST(KernelPocket, WideMouthOrNoRoomIsNoPocket) {
  const Dims d{36, 36, 36};
  // Mouths 13 wide: the deep outside (distance ≥ 4) runs through them.
  const tessera::detail::PocketLabels wide = tessera::detail::find_pockets(d, hollow_box(d, 13), 4.0);
  EXPECT_EQ(wide.pocket_cores, 0u);
  EXPECT_TRUE(wide.pocket.empty());
  // Radius larger than the interior's half-width: no deep part inside, nothing filled.
  const tessera::detail::PocketLabels thin = tessera::detail::find_pockets(d, hollow_box(d, 3), 11.0);
  EXPECT_EQ(thin.pocket_cores, 0u);
  EXPECT_TRUE(thin.pocket.empty());
}

// A sphere with three holes of radius ≈ 3σ: every hole opens the shell's inner pocket to the
// outside, so without the step the surface has genus holes − 1 = 2; with it, genus 0.
tessera::PointCloud holed_sphere(std::size_t n, std::uint64_t seed, double hole_angle_rad) {
  std::printf("sphere with 3 holes (%.3f rad): %zu points, seed %llu\n", hole_angle_rad, n, static_cast<unsigned long long>(seed));
  const tessera::PointCloud full = tessera::sample_shape(tessera::Shape::kSphere, {.n = n, .seed = seed});
  const Eigen::Vector3d centre = 0.5 * (full.positions.rowwise().minCoeff() + full.positions.rowwise().maxCoeff());
  const Eigen::Vector3d axes[3] = {Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
  std::vector<Eigen::Index> keep;
  for (Eigen::Index i = 0; i < full.positions.cols(); ++i) {
    const Eigen::Vector3d u = (full.positions.col(i) - centre).normalized();
    bool hole = false;
    for (const auto& ax : axes) hole = hole || u.dot(ax) > std::cos(hole_angle_rad);
    if (!hole) keep.push_back(i);
  }
  tessera::PointCloud out;
  out.positions.resize(3, static_cast<Eigen::Index>(keep.size()));
  for (std::size_t k = 0; k < keep.size(); ++k) out.positions.col(static_cast<Eigen::Index>(k)) = full.positions.col(keep[k]);
  return out;
}

TEST(KernelPocket, SphereWithHolesBecomesGenusZero) {
  const tessera::PointCloud cloud = holed_sphere(8000, 5, 0.2);
  tessera::KernelOptions o;
  const tessera::KernelResult off = tessera::reconstruct_kernel(cloud, o);
  const tessera::MeshStats s0 = tessera::mesh_stats(off.mesh);
  std::printf("  default: sigma %.4g, %zu components, genus %ld\n", off.sigma, s0.components, s0.genus);
  EXPECT_EQ(s0.components, 1u);
  EXPECT_EQ(s0.genus, 2);
  o.close_radius = tessera::kHoleFillCloseRadius;
  o.pocket_radius = tessera::kHoleFillPocketRadius;
  const tessera::KernelResult on = tessera::reconstruct_kernel(cloud, o);
  const tessera::MeshStats s1 = tessera::mesh_stats(on.mesh);
  std::printf("  hole fill: %zu pockets, %zu points filled, %zu blocks added; %zu components, genus %ld\n", on.pocket_cores,
              on.pocket_points, on.pocket_blocks_added, s1.components, s1.genus);
  EXPECT_EQ(on.pocket_cores, 1u);
  EXPECT_TRUE(s1.manifold);
  EXPECT_TRUE(s1.consistently_oriented);
  EXPECT_EQ(s1.boundary_edges, 0u);
  EXPECT_EQ(s1.components, 1u);
  EXPECT_EQ(s1.genus, 0);
  // The caps span the holes, so the whole sphere is the reference. A cap sits where the pocket's
  // and the exterior's floods meet, measured 1.65σ inside the sphere (the 6-connected flood
  // from the curved inner core is slower): both ways within 2σ.
  const tessera::DistanceStats d = tessera::surface_distance(on.mesh, tessera::truth_mesh(tessera::Shape::kSphere), {.samples = 30000});
  std::printf("  Hausdorff to the full sphere %.4f of the diagonal (mesh->ref %.4g, ref->mesh %.4g)\n", d.hausdorff_relative,
              d.mesh_to_ref_max, d.ref_to_mesh_max);

  EXPECT_LT(d.mesh_to_ref_max, 2.0 * on.sigma);
  EXPECT_LT(d.ref_to_mesh_max, 2.0 * on.sigma);
  // Same mesh for any thread count.
  o.threads = 1;
  const tessera::KernelResult t1 = tessera::reconstruct_kernel(cloud, o);
  o.threads = 2;
  const tessera::KernelResult t2 = tessera::reconstruct_kernel(cloud, o);
  EXPECT_EQ(t1.mesh.triangles, t2.mesh.triangles);
  EXPECT_TRUE(t1.mesh.vertices == t2.mesh.vertices);
}

struct KeepCase {
  tessera::Shape shape;
  std::size_t n;
};

class KernelPocketKeeps : public ::testing::TestWithParam<KeepCase> {};

// Real handles wider than the mouths it caps are kept (torus, double torus). Not listed because
// the step changes them, measured (docs/kernel.md): three rings 6k merge into one genus-3 piece
// (their gaps are under 2 × 1.5σ), the knotted torus 10k gets 23 pockets and genus 7 (outside
// regions trapped between its strands).
TEST_P(KernelPocketKeeps, RightGenusWithHoleFill) {
  const KeepCase kc = GetParam();
  std::printf("%s: %zu points, seed 7\n", std::string(tessera::to_string(kc.shape)).c_str(), kc.n);
  const tessera::PointCloud cloud = tessera::sample_shape(kc.shape, {.n = kc.n, .seed = 7});
  tessera::KernelOptions o;
  o.close_radius = tessera::kHoleFillCloseRadius;
  o.pocket_radius = tessera::kHoleFillPocketRadius;
  const tessera::KernelResult r = tessera::reconstruct_kernel(cloud, o);
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  const tessera::ExpectedTopology ex = tessera::expected_topology(kc.shape);
  std::printf("  %zu components, genus %ld, %zu pockets, %zu closed points\n", st.components, st.genus, r.pocket_cores, r.closed_points);
  EXPECT_EQ(st.boundary_edges, 0u);
  EXPECT_TRUE(st.manifold);
  EXPECT_EQ(st.components, static_cast<std::size_t>(ex.components));
  EXPECT_EQ(st.genus, ex.genus);
}

INSTANTIATE_TEST_SUITE_P(Paper, KernelPocketKeeps,
                         ::testing::Values(KeepCase{tessera::Shape::kTorus, 10000}, KeepCase{tessera::Shape::kDoubleTorus, 20000},
                                           KeepCase{tessera::Shape::kSphere, 20000}),
                         [](const auto& info) {
                           std::string s(tessera::to_string(info.param.shape));
                           std::replace(s.begin(), s.end(), '-', '_');
                           return s;
                         });

TEST(KernelPocket, StanfordBunnyWithHoleFillIsASphere) {
  TESSERA_REQUIRE_DATA(points, "bunny.points.ply");
  TESSERA_REQUIRE_DATA(truth, "bunny.ply");
  const tessera::PointCloud cloud = tessera::read_point_cloud(points);
  tessera::KernelOptions o;
  o.close_radius = tessera::kHoleFillCloseRadius;
  o.pocket_radius = tessera::kHoleFillPocketRadius;
  const tessera::KernelResult r = tessera::reconstruct_kernel(cloud, o);
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  std::printf("  bunny, hole fill: %zu pockets, %zu faces, %zu components, genus %ld\n", r.pocket_cores, st.faces, st.components, st.genus);
  EXPECT_TRUE(st.manifold);
  EXPECT_EQ(st.boundary_edges, 0u);
  EXPECT_EQ(st.components, 1u);
  EXPECT_EQ(st.genus, 0);
  // bunny.ply keeps the scan's five holes open (radii 6-24 mm), so the caps lie up to a hole's
  // half-width from it: the bound is CGAL Poisson's measured 3.41%, not the 1% of the default.
  const tessera::DistanceStats d = tessera::surface_distance(r.mesh, tessera::read_mesh(truth), {.samples = 50000});
  std::printf("  Hausdorff %.4f, mean %.5f of the diagonal\n", d.hausdorff_relative, d.mean_relative);
  EXPECT_LT(d.hausdorff_relative, 0.036);
  EXPECT_LT(d.mean_relative, 0.0025);
}

}  // namespace
