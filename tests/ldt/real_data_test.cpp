// LDT on the real clouds of ../shared/data (issue 6, "Real data"). Each test reconstructs one
// cloud the way `tessera reconstruct` does (normals from the input or estimated with k = 15,
// then reconstruct_ldt) and checks what a regression would break: manifold, consistently
// oriented, the measured counts of components and boundary loops as upper bounds, the
// reference genus where there is a watertight reference, the measured Hausdorff distance to
// the reference mesh (as a share of its diagonal) as an upper bound, and the measured share
// of points used as a lower bound. The numbers were measured on 2026-12-14 (docs/ldt.md);
// every run prints them. Tests skip when the data folder is absent.

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "support/support.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/ldt/ldt.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {
namespace {

constexpr std::uint64_t kDistanceSeed = 1;
constexpr std::size_t kDistanceSamples = 30000;

struct Bounds {
  const char* cloud;      ///< <cloud>.points.ply
  const char* reference;  ///< <reference>.ply, or nullptr
  int smooth;             ///< LdtOptions::smoothing_iterations (the CLI's --smooth)
  std::size_t max_components;
  std::size_t max_loops;
  long genus;             ///< exact when ≥ 0 (watertight reference of known genus); -1: not checked
  double max_hausdorff;   ///< of the reference diagonal; ignored without a reference
  double min_used;        ///< share of the input points that are mesh vertices
};

struct Outcome {
  LdtResult result;
  MeshStats stats;
};

Outcome reconstruct(const std::filesystem::path& file, int smooth, int threads) {
  const PointCloud input = read_point_cloud(file);
  const OrientedNormals with_normals =
      compute_oriented_normals(input, {.policy = NormalsPolicy::kAuto, .k = 15, .threads = threads, .progress = {}});
  LdtOptions options;
  options.smoothing_iterations = smooth;
  options.threads = threads;
  Outcome out{reconstruct_ldt(with_normals.cloud, options), {}};
  out.stats = mesh_stats(out.result.mesh, {.threads = threads});
  return out;
}

void check(const Bounds& b) {
  SCOPED_TRACE(std::string(b.cloud) + " smooth=" + std::to_string(b.smooth));
  TESSERA_REQUIRE_DATA(file, std::string(b.cloud) + ".points.ply");
  const Outcome o = reconstruct(file, b.smooth, 2);
  const MeshStats& s = o.stats;
  const double used = static_cast<double>(s.vertices - s.isolated_vertices) / static_cast<double>(s.vertices);
  double hausdorff = -1.0, chamfer = -1.0;
  if (b.reference != nullptr) {
    TESSERA_REQUIRE_DATA(ref_file, std::string(b.reference) + ".ply");
    const TriangleMesh reference = read_mesh(ref_file);
    const DistanceStats d =
        surface_distance(o.result.mesh, reference, {.samples = kDistanceSamples, .seed = kDistanceSeed, .threads = 2});
    hausdorff = d.hausdorff_relative;
    chamfer = d.chamfer_relative;
  }
  std::printf("%-22s smooth=%d points=%zu faces=%zu components=%zu loops=%zu genus=%ld nonmanifold=%zu/%zu "
              "oriented=%d used=%.4f%% hausdorff=%.5f chamfer=%.6f (of the reference diagonal, %zu samples, seed %llu)\n",
              b.cloud, b.smooth, s.vertices, s.faces, s.components, s.boundary_loops, s.genus, s.nonmanifold_edges,
              s.nonmanifold_vertices, s.consistently_oriented ? 1 : 0, 100.0 * used, hausdorff, chamfer,
              kDistanceSamples, static_cast<unsigned long long>(kDistanceSeed));
  EXPECT_TRUE(s.manifold);
  EXPECT_EQ(s.nonmanifold_edges, 0u);
  EXPECT_EQ(s.nonmanifold_vertices, 0u);
  EXPECT_TRUE(s.consistently_oriented);
  // Scans' grids have exactly collinear triples; the repair refuses zero-area faces.
  EXPECT_EQ(s.degenerate_faces, 0u);
  EXPECT_EQ(s.duplicate_faces, 0u);
  EXPECT_EQ(o.result.stats.faces, s.faces);
  EXPECT_LE(s.components, b.max_components);
  EXPECT_LE(s.boundary_loops, b.max_loops);
  if (b.genus >= 0) {
    EXPECT_EQ(s.genus, b.genus);
  }
  EXPECT_GE(used, b.min_used);
  if (b.reference != nullptr) {
    EXPECT_LE(hausdorff, b.max_hausdorff);
  }
}

// The pure pipeline (default options) on clean samples: meshes' vertices and single scans.
// Bounds: the counts measured 2026-12-15 (session 9: step D fills slits; session 8: steps
// D-in-3D and I).
TEST(LdtRealData, Bunny) { check({"bunny", "bunny", 0, 1, 3, 0, 0.0160, 1.0}); }
TEST(LdtRealData, BunnyScan000) { check({"bunny_scan000", "bunny_scan000", 0, 9, 9, -1, 0.0500, 0.9999}); }
TEST(LdtRealData, Face) { check({"face", "face", 0, 1, 1, 0, 0.0052, 1.0}); }
TEST(LdtRealData, LionStatue) { check({"lionstatue", "lionstatue", 0, 1, 1, 3, 0.0025, 1.0}); }
TEST(LdtRealData, SrbDc) { check({"srb_dc", "srb_dc", 0, 2, 1, 8, 0.0040, 0.9990}); }
TEST(LdtRealData, SrbLordQuas) { check({"srb_lord_quas", "srb_lord_quas", 0, 1, 0, 0, 0.0042, 0.9990}); }
// Armadillo: a 3-face island over the closed surface until repair step I joined it.
TEST(LdtRealData, Armadillo) { check({"armadillo", "armadillo", 0, 1, 0, 0, 0.0075, 1.0}); }
// srb_anchor's vertices form square grids on its flat faces: every cell is (nearly)
// cocircular. The shared tie rule of local_delaunay.hpp took it from 250 components to 75 and
// to the reference genus; the rest are cracks along feature edges.
TEST(LdtRealData, SrbAnchorGridDegenerate) { check({"srb_anchor", "srb_anchor", 0, 63, 69, 4, 0.0042, 0.9995}); }

// fandisk: a CAD part, its vertices dense across its sharp creases and sparse along them.
// The fans on either side of a crease disagree, leaving long thin cracks (11 loops, up to
// 348 edges, before step D filled slits). (The CLI, whose normals come from the sorted copy,
// gets 9 / 9: the crease samples are sensitive to the neighbours' tie order.)
TEST(LdtRealData, FandiskCreases) { check({"fandisk", "fandisk", 0, 10, 10, 0, 0.0100, 1.0}); }
// nefertiti: two cracks of 69 and 65 edges closed as slits, an island bridged (step G).
TEST(LdtRealData, Nefertiti) { check({"nefertiti", "nefertiti", 0, 1, 1, 0, 0.0100, 0.9999}); }
// horse: pieces cut off at its tips bridged to the surface (step G within ~87°): 5 → 2.
TEST(LdtRealData, Horse) { check({"horse", "horse", 0, 2, 3, 0, 0.0100, 0.9998}); }

// Overlapping noisy scans: the scale-space pass (--smooth 2).
TEST(LdtRealData, BunnyScansAlignedSmoothed) {
  check({"bunny_scans_aligned", "bunny", 2, 1, 19, 0, 0.0140, 0.9990});
}
TEST(LdtRealData, SrbAnchorScanSmoothed) { check({"srb_anchor_scan", "srb_anchor", 2, 1, 5, 4, 0.0800, 0.9990}); }

// srb_daratech (default: genus 6 of 7, 1 component, 3 loops) and srb_dc_scan (--smooth 2:
// 1 component, 7 loops, genus 7 of 8) are left out for the time budget; their numbers are
// in docs/ldt.md.

// The repair (notches, bridges, hole filling) is serial and in a fixed order: the mesh does
// not depend on the thread count. srb_lord_quas: bridges took it from 7 components to 1.
TEST(LdtRealData, SameMeshForAnyThreadCount) {
  TESSERA_REQUIRE_DATA(file, "srb_lord_quas.points.ply");
  const Outcome one = reconstruct(file, 0, 1);
  const Outcome three = reconstruct(file, 0, 3);
  ASSERT_GT(one.result.mesh.triangles.size(), 0u);
  EXPECT_EQ(one.result.mesh.triangles, three.result.mesh.triangles);
  EXPECT_EQ(one.result.stats.hole_triangles, three.result.stats.hole_triangles);
}

}  // namespace
}  // namespace tessera
