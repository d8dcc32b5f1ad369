// mesh_stats on the real meshes in the shared data folder, against the statistics in its
// SOURCES.md (computed there independently, with a different program). Skips when the
// data folder is absent.

#include <gtest/gtest.h>

#include "support/support.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"

namespace tessera {
namespace {

struct Expected {
  const char* file;
  std::size_t vertices, faces, boundary_edges, loops, nonmanifold_edges, components, unreferenced;
  long genus;  // -1: not documented
};

// From the summary table of ../shared/data/SOURCES.md. Its "loops" are connected components
// of the boundary-edge graph, which equal ours when no vertex is pinched; genus where the
// table names it.
constexpr Expected kTable[] = {
    {"bunny.ply", 35947, 69451, 223, 5, 0, 1, 1113, 0},
    {"bunny_scan000.ply", 40256, 77204, 2898, 109, 0, 32, 279, -1},
    {"srb_anchor.ply", 49200, 98412, 0, 0, 0, 1, 0, 4},
    {"srb_daratech.ply", 42561, 85146, 0, 0, 0, 1, 0, 7},
    {"srb_dc.ply", 44728, 89484, 0, 0, 0, 1, 0, 8},
    {"srb_lord_quas.ply", 25702, 51400, 0, 0, 0, 1, 0, 0},
    {"armadillo.ply", 14587, 29170, 0, 0, 0, 1, 0, -1},
    {"dragon_vrip_res3.ply", 22998, 47794, 0, 0, 2094, 1, 16, -1},
    {"happy_vrip_res3.ply", 32328, 67240, 0, 0, 2816, 2, 12, -1},
    {"horse.ply", 48485, 96966, 0, 0, 0, 1, 0, -1},
    {"rocker_arm.ply", 10044, 20088, 0, 0, 0, 1, 0, 1},
    {"fandisk.ply", 6475, 12946, 0, 0, 0, 1, 0, -1},
    {"kitten.ply", 2500, 5000, 0, 0, 0, 1, 0, 1},
    {"face.ply", 5999, 11755, 241, 1, 0, 1, 0, -1},
    {"demosthenes.ply", 8394, 16719, 67, 1, 0, 1, 0, -1},
    {"lionstatue.ply", 31825, 63338, 322, 1, 0, 1, 0, 3},
    {"falconstatue_open.ply", 25791, 51482, 98, 1, 0, 1, 0, -1},
    {"tum_rabbit.ply", 10429, 20715, 141, 1, 0, 1, 0, -1},
};

TEST(MeshStatsRealData, MatchesTheDataFoldersOwnStatistics) {
  if (!test::data_dir())
    GTEST_SKIP() << "real data not found: set TESSERA_DATA_DIR or provide ../shared/data";
  int checked = 0;
  for (const Expected& e : kTable) {
    const auto path = test::data_file(e.file);
    if (!path) continue;
    SCOPED_TRACE(e.file);
    const TriangleMesh mesh = read_mesh(*path);
    const MeshStats s = mesh_stats(mesh);
    EXPECT_EQ(s.vertices, e.vertices);
    EXPECT_EQ(s.faces, e.faces);
    EXPECT_EQ(s.boundary_edges, e.boundary_edges);
    EXPECT_EQ(s.nonmanifold_edges, e.nonmanifold_edges);
    EXPECT_EQ(s.components, e.components);
    EXPECT_EQ(s.isolated_vertices, e.unreferenced);
    if (s.nonmanifold_vertices == 0) {
      EXPECT_EQ(s.boundary_loops, e.loops);
    } else {
      // Pinched holes are split into one loop per fan here; the table merges them.
      EXPECT_GE(s.boundary_loops, e.loops);
    }
    if (e.genus >= 0) {
      EXPECT_TRUE(s.manifold);
      EXPECT_EQ(s.genus, e.genus);
    }
    ++checked;
  }
  EXPECT_GT(checked, 0) << "no listed mesh found in " << test::data_dir()->string();
}

TEST(SurfaceDistanceRealData, BunnyAgainstItselfIsZero) {
  TESSERA_REQUIRE_DATA(path, "bunny.ply");
  const TriangleMesh bunny = read_mesh(path);
  const DistanceStats d = surface_distance(bunny, bunny, {.samples = 20000, .seed = 9});
  // Every sample lies on a face of the other copy: only rounding separates them.
  EXPECT_LT(d.hausdorff, 1e-12 * d.reference_diagonal);
  EXPECT_GT(d.normal_consistency, 0.999);
  EXPECT_GT(d.reference_diagonal, 0.0);
}

}  // namespace
}  // namespace tessera
