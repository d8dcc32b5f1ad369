// Whole-grid properties of marching_cubes: random trilinear fields, analytic surfaces,
// sparse blocks against the dense grid, thread-count determinism, bad input.

#include "tessera/mc/marching_cubes.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "mc_test_util.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

using mc_test::closed_manifold;
using mc_test::sample;

// n³ random interior lattice values in [−1, 1] (ties nudged away from 0) with a one-point
// positive border, so that the surface is closed.
std::vector<double> random_padded(int n, std::mt19937_64& rng, GridSpec& grid) {
  grid = GridSpec{};
  grid.cells = {n + 1, n + 1, n + 1};
  const int p = n + 2;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> v(static_cast<std::size_t>(p * p * p), 1.0);
  for (int k = 1; k <= n; ++k)
    for (int j = 1; j <= n; ++j)
      for (int i = 1; i <= n; ++i) {
        double x = u(rng);
        if (std::abs(x) < 1e-3) x = x < 0 ? -1e-3 : 1e-3;
        v[static_cast<std::size_t>(i + p * (j + p * k))] = x;
      }
  return v;
}

TEST(MarchingCubes, RandomTrilinearFieldsAreClosedManifolds) {
  const unsigned seed = 424242;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  std::size_t tunnels = 0, interior = 0, ambiguous = 0, genus = 0, centres = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    GridSpec grid;
    const int n = 2 + trial % 4;
    const auto v = random_padded(n, rng, grid);
    const McResult r = marching_cubes_dense(grid, v, {.block_cells = 1 + trial % 3, .threads = 1});
    ASSERT_TRUE(closed_manifold(r.mesh)) << "trial " << trial;
    ASSERT_EQ(r.topology_conflicts, 0u) << "trial " << trial;
    const MeshStats s = mesh_stats(r.mesh);
    for (const auto& c : s.per_component) {
      ASSERT_EQ(c.euler_characteristic % 2, 0) << "trial " << trial;
      ASSERT_LE(c.euler_characteristic, 2) << "trial " << trial;
      ASSERT_TRUE(c.orientable);
    }
    // Orientation: outward, since the border is positive. The signed volume is positive.
    double volume = 0.0;
    for (const auto& t : r.mesh.triangles)
      volume += r.mesh.vertices.col(t[0]).dot(r.mesh.vertices.col(t[1]).cross(r.mesh.vertices.col(t[2])));
    if (!r.mesh.triangles.empty()) {
      ASSERT_GT(volume, 0.0) << "trial " << trial;
    }
    tunnels += r.tunnels;
    interior += r.interior_ambiguities;
    ambiguous += r.ambiguous_faces;
    centres += r.centre_vertices;
    genus += static_cast<std::size_t>(s.genus);
  }
  std::printf("ambiguous faces %zu, interior tests %zu, tunnels %zu, centre vertices %zu, total genus %zu\n", ambiguous, interior,
              tunnels, centres, genus);
  EXPECT_GT(tunnels, 50u);
  EXPECT_GT(genus, 50u);
}

// Lattice values exactly at the iso-value (they count as outside) and exact saddle ties on
// faces: the mesh must stay closed, manifold and oriented; vertices are kept off the corners.
TEST(MarchingCubes, TiesAtTheIsoValueStayManifold) {
  const unsigned seed = 31337;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> level(-2, 2);
  std::size_t conflicts = 0;
  for (int trial = 0; trial < 600; ++trial) {
    GridSpec grid;
    const int n = 2 + trial % 3;
    auto v = random_padded(n, rng, grid);
    for (auto& x : v)
      if (x != 1.0) x = level(rng);
    const McResult r = marching_cubes_dense(grid, v, {.iso = trial % 2 ? 0.0 : 1.0, .block_cells = 2, .threads = 1});
    ASSERT_TRUE(closed_manifold(r.mesh)) << "trial " << trial;
    conflicts += r.topology_conflicts;
  }
  std::printf("topology conflicts at exact ties: %zu\n", conflicts);
}

// Topology against voxel sampling of the interpolant (Σ χ = 2 χ(N), components = negative +
// positive components − 1), wherever two sampling resolutions agree; where the sampling is
// still wrong, every ambiguous cell against fine per-cell sampling.
TEST(MarchingCubes, RandomFieldTopologyMatchesSampling) {
  const unsigned seed = 99;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  std::size_t compared = 0, skipped = 0, refined = 0;
  for (int trial = 0; trial < 80; ++trial) {
    GridSpec grid;
    const auto v = random_padded(2 + trial % 2, rng, grid);
    const McResult r = marching_cubes_dense(grid, v, {.block_cells = 2, .threads = 1});
    const auto a = mc_test::voxel_topology(grid, v, 8);
    auto b = mc_test::voxel_topology(grid, v, 16);
    if (!(a == b)) {
      ++skipped;
      continue;
    }
    ++compared;
    const MeshStats s = mesh_stats(r.mesh);
    // A neck thinner than the sampling hides from both resolutions: look again finer first.
    // The whole-grid sampling converges slowly near thin necks: check each ambiguous cell
    // against a fine per-cell sampling instead.
    if (s.euler_characteristic != 2 * b.euler || s.components != b.negative_components + b.positive_components - 1) {
      ++refined;
      EXPECT_EQ(mc_test::hard_cells_mismatching(grid, v, 200), 0u) << "trial " << trial;
    }
  }
  std::printf("compared %zu, skipped (oracle unstable) %zu, refined %zu\n", compared, skipped, refined);
  EXPECT_LT(skipped, compared / 5);
}

double sphere(const Eigen::Vector3d& p, const Eigen::Vector3d& c, double r) { return (p - c).norm() - r; }

TEST(MarchingCubes, SphereIsGenusZeroOnTheSurfaceAndOutward) {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.0, -1.0, -1.0);
  grid.cell_size = 2.0 / 40;
  grid.cells = {40, 40, 40};
  const Eigen::Vector3d c(0.013, -0.021, 0.007);
  const double radius = 0.71;
  const auto v = sample(grid, [&](const Eigen::Vector3d& p) { return sphere(p, c, radius); });
  const McResult r = marching_cubes_dense(grid, v, {.block_cells = 8});
  ASSERT_TRUE(closed_manifold(r.mesh));
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.genus, 0);
  double worst = 0.0;
  for (Eigen::Index i = 0; i < r.mesh.vertices.cols(); ++i) {
    const Eigen::Vector3d d = r.mesh.vertices.col(i) - c;
    worst = std::max(worst, std::abs(d.norm() - radius));
    EXPECT_GT(r.mesh.normals.col(i).dot(d), 0.9 * d.norm());
  }
  EXPECT_LT(worst, 0.02 * grid.cell_size);  // linear interpolation of a distance field
  for (const auto& t : r.mesh.triangles) {
    const Eigen::Vector3d a = r.mesh.vertices.col(t[0]), b = r.mesh.vertices.col(t[1]), q = r.mesh.vertices.col(t[2]);
    EXPECT_GT((b - a).cross(q - a).dot((a + b + q) / 3 - c), 0.0);
  }
}

TEST(MarchingCubes, TorusIsGenusOne) {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.5, -1.5, -0.7);
  grid.cell_size = 0.05;
  grid.cells = {60, 60, 28};
  const auto v = sample(grid, [](const Eigen::Vector3d& p) {
    const double q = std::hypot(p.x(), p.y()) - 1.0;
    return std::hypot(q, p.z()) - 0.35;
  });
  const McResult r = marching_cubes_dense(grid, v, {.block_cells = 7});
  ASSERT_TRUE(closed_manifold(r.mesh));
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.genus, 1);
}

TEST(MarchingCubes, TwoCloseSpheresAndANeck) {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-2.0, -1.0, -1.0);
  grid.cell_size = 0.1;
  grid.cells = {40, 20, 20};
  // Gap of 1.5 cells between the spheres: two components.
  const double gap_r = 0.925;
  auto v = sample(grid, [&](const Eigen::Vector3d& p) {
    return std::min(sphere(p, Eigen::Vector3d(-1.0, 0, 0), gap_r), sphere(p, Eigen::Vector3d(1.0, 0, 0), gap_r));
  });
  McResult r = marching_cubes_dense(grid, v);
  ASSERT_TRUE(closed_manifold(r.mesh));
  MeshStats s = mesh_stats(r.mesh);
  EXPECT_EQ(s.components, 2u);
  EXPECT_EQ(s.genus, 0);
  // A smooth union with a neck of radius ≈ 0.3: one genus-0 component.
  v = sample(grid, [&](const Eigen::Vector3d& p) {
    const double a = sphere(p, Eigen::Vector3d(-1.0, 0, 0), 0.9), b = sphere(p, Eigen::Vector3d(1.0, 0, 0), 0.9);
    const double k = 0.5;
    const double h = std::clamp(0.5 + 0.5 * (b - a) / k, 0.0, 1.0);
    return b + (a - b) * h - k * h * (1 - h);  // polynomial smooth minimum
  });
  r = marching_cubes_dense(grid, v);
  ASSERT_TRUE(closed_manifold(r.mesh));
  s = mesh_stats(r.mesh);
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.genus, 0);
}

TEST(MarchingCubes, HyperboloidsClosedByABall) {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.0, -1.0, -1.0);
  grid.cell_size = 2.0 / 36;
  grid.cells = {36, 36, 36};
  // x² + y² − z² = c inside a ball: one sheet (c > 0, neck radius 0.25) is one genus-0 piece,
  // two sheets (c < 0, gap 0.5) are two.
  for (double c : {0.0625, -0.0625}) {
    const auto v = sample(grid, [&](const Eigen::Vector3d& p) {
      return std::max(p.x() * p.x() + p.y() * p.y() - p.z() * p.z() - c, p.norm() - 0.85);
    });
    const McResult r = marching_cubes_dense(grid, v);
    ASSERT_TRUE(closed_manifold(r.mesh)) << "c " << c;
    const MeshStats s = mesh_stats(r.mesh);
    EXPECT_EQ(s.components, c > 0 ? 1u : 2u) << "c " << c;
    EXPECT_EQ(s.genus, 0) << "c " << c;
  }
}

TEST(MarchingCubes, OpenWhereTheSurfaceLeavesTheGrid) {
  // A plane through the grid: one disc whose boundary is on the grid boundary.
  GridSpec grid;
  grid.cells = {6, 5, 4};
  const auto v = sample(grid, [](const Eigen::Vector3d& p) { return p.z() - 2.3 + 0.1 * p.x(); });
  const McResult r = marching_cubes_dense(grid, v, {.block_cells = 2});
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.boundary_loops, 1u);
  EXPECT_EQ(s.genus, 0);
  for (Eigen::Index i = 0; i < r.mesh.normals.cols(); ++i) EXPECT_GT(r.mesh.normals(2, i), 0.9);  // towards f > 0
}

std::vector<double> torus_values(const GridSpec& grid) {
  return sample(grid, [](const Eigen::Vector3d& p) {
    const double q = std::hypot(p.x() - 0.1, p.y()) - 0.9;
    return std::hypot(q, p.z() - 0.05) - 0.3;
  });
}

GridSpec torus_grid() {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.3, -1.3, -0.5);
  grid.cell_size = 0.05;
  grid.cells = {54, 52, 21};
  return grid;
}

LatticeField dense_callback(const GridSpec& grid, const std::vector<double>& v) {
  return [&grid, &v](const LatticeIndex& first, const LatticeIndex& count, std::span<double> out) {
    std::size_t i = 0;
    for (int c = 0; c < count[2]; ++c)
      for (int b = 0; b < count[1]; ++b)
        for (int a = 0; a < count[0]; ++a)
          out[i++] = v[static_cast<std::size_t>((first[0] + a) + (grid.cells[0] + 1) * ((first[1] + b) + (grid.cells[1] + 1) * (first[2] + c)))];
  };
}

bool same_mesh(const TriangleMesh& a, const TriangleMesh& b) {
  return a.vertices.cols() == b.vertices.cols() && a.vertices == b.vertices && a.triangles == b.triangles && a.normals == b.normals;
}

TEST(MarchingCubes, SparseBandEqualsDenseGrid) {
  const GridSpec grid = torus_grid();
  const auto v = torus_values(grid);
  const int bc = 4;
  const McResult dense = marching_cubes_dense(grid, v, {.block_cells = bc});
  // Active blocks: those whose lattice values come within one cell of the surface, listed in
  // a scrambled order with duplicates and out-of-grid blocks.
  std::vector<LatticeIndex> blocks;
  const int nb[3] = {(grid.cells[0] + bc - 1) / bc, (grid.cells[1] + bc - 1) / bc, (grid.cells[2] + bc - 1) / bc};
  for (int z = nb[2] - 1; z >= 0; --z)
    for (int y = 0; y < nb[1]; ++y)
      for (int x = nb[0] - 1; x >= 0; --x) {
        double lo = 1e9;
        for (int k = z * bc; k <= std::min((z + 1) * bc, grid.cells[2]); ++k)
          for (int j = y * bc; j <= std::min((y + 1) * bc, grid.cells[1]); ++j)
            for (int i = x * bc; i <= std::min((x + 1) * bc, grid.cells[0]); ++i)
              lo = std::min(lo, std::abs(v[static_cast<std::size_t>(i + (grid.cells[0] + 1) * (j + (grid.cells[1] + 1) * k))]));
        if (lo < grid.cell_size) {
          blocks.push_back({x, y, z});
          if ((x + y + z) % 5 == 0) blocks.push_back({x, y, z});
        }
      }
  blocks.push_back({-1, 0, 0});
  blocks.push_back({0, nb[1], 0});
  const std::size_t total = static_cast<std::size_t>(nb[0] * nb[1] * nb[2]);
  const auto field = dense_callback(grid, v);
  const McResult sparse = marching_cubes(grid, blocks, field, {.block_cells = bc});
  EXPECT_LT(sparse.blocks, total / 2);
  EXPECT_TRUE(same_mesh(sparse.mesh, dense.mesh));
  EXPECT_EQ(sparse.ambiguous_faces, dense.ambiguous_faces);
  ASSERT_TRUE(closed_manifold(sparse.mesh));
  EXPECT_EQ(mesh_stats(sparse.mesh).genus, 1);

  // The same band from blocks_near_points on points sampled on the torus.
  Eigen::Matrix3Xd pts(3, 2000);
  for (int i = 0; i < 2000; ++i) {
    const double a = 2 * M_PI * i / 2000.0, b = 2 * M_PI * ((i * 37) % 2000) / 2000.0;
    pts.col(i) = Eigen::Vector3d(0.1 + (0.9 + 0.3 * std::cos(b)) * std::cos(a), (0.9 + 0.3 * std::cos(b)) * std::sin(a),
                                 0.05 + 0.3 * std::sin(b));
  }
  const auto near = blocks_near_points(grid, pts, 2.0 * grid.cell_size, bc);
  EXPECT_LT(near.size(), total);
  for (std::size_t i = 1; i < near.size(); ++i) {
    const auto key = [](const LatticeIndex& b) { return std::tuple(b[2], b[1], b[0]); };
    EXPECT_LT(key(near[i - 1]), key(near[i]));
  }
  const McResult banded = marching_cubes(grid, near, field, {.block_cells = bc});
  EXPECT_TRUE(same_mesh(banded.mesh, dense.mesh));
}

TEST(MarchingCubes, BlockSizeChangesNumberingNotGeometry) {
  const GridSpec grid = torus_grid();
  const auto v = torus_values(grid);
  const McResult a = marching_cubes_dense(grid, v, {.block_cells = 3});
  const McResult b = marching_cubes_dense(grid, v, {.block_cells = 16});
  ASSERT_EQ(a.mesh.num_vertices(), b.mesh.num_vertices());
  ASSERT_EQ(a.mesh.num_triangles(), b.mesh.num_triangles());
  // Same triangles as position triples, up to rotation of each triangle's indices.
  const auto canon = [](const TriangleMesh& m) {
    std::vector<std::array<double, 9>> out;
    for (const auto& t : m.triangles) {
      std::array<std::array<double, 3>, 3> p{};
      for (int i = 0; i < 3; ++i) p[static_cast<std::size_t>(i)] = {m.vertices(0, t[static_cast<std::size_t>(i)]), m.vertices(1, t[static_cast<std::size_t>(i)]), m.vertices(2, t[static_cast<std::size_t>(i)])};
      const auto rot = std::min_element(p.begin(), p.end()) - p.begin();
      std::array<double, 9> row{};
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) row[static_cast<std::size_t>(3 * i + j)] = p[static_cast<std::size_t>((rot + i) % 3)][static_cast<std::size_t>(j)];
      out.push_back(row);
    }
    std::sort(out.begin(), out.end());
    return out;
  };
  EXPECT_EQ(canon(a.mesh), canon(b.mesh));
}

TEST(MarchingCubes, MissingBlocksLeaveBoundaryOnlyThere) {
  const GridSpec grid = torus_grid();
  const auto v = torus_values(grid);
  const int bc = 5;
  const McResult dense = marching_cubes_dense(grid, v, {.block_cells = bc});
  std::vector<LatticeIndex> blocks;
  const int nb[3] = {(grid.cells[0] + bc - 1) / bc, (grid.cells[1] + bc - 1) / bc, (grid.cells[2] + bc - 1) / bc};
  for (int z = 0; z < nb[2]; ++z)
    for (int y = 0; y < nb[1]; ++y)
      for (int x = 0; x < nb[0]; ++x)
        if (!(x <= 3 && y == 5)) blocks.push_back({x, y, z});  // a slab of blocks across the ring
  const McResult r = marching_cubes(grid, blocks, dense_callback(grid, v), {.block_cells = bc});
  const MeshStats s = mesh_stats(r.mesh);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.consistently_oriented);
  EXPECT_GT(s.boundary_edges, 0u);
  EXPECT_EQ(s.boundary_loops, 2u);  // the ring is cut once: a tube with two rims
  EXPECT_EQ(s.components, 1u);
  EXPECT_EQ(s.genus, 0);
  EXPECT_LT(r.mesh.num_triangles(), dense.mesh.num_triangles());
}

TEST(MarchingCubes, ThreadCountDoesNotChangeTheMesh) {
  const unsigned seed = 5;
  std::printf("seed %u\n", seed);
  std::mt19937_64 rng(seed);
  GridSpec grid;
  const auto v = random_padded(14, rng, grid);
  const McResult one = marching_cubes_dense(grid, v, {.block_cells = 3, .threads = 1});
  EXPECT_GT(one.tunnels, 0u);
  for (int threads : {2, 4, 0}) {
    const McResult r = marching_cubes_dense(grid, v, {.block_cells = 3, .threads = threads});
    EXPECT_TRUE(same_mesh(one.mesh, r.mesh)) << "threads " << threads;
    EXPECT_EQ(one.ambiguous_faces, r.ambiguous_faces);
    EXPECT_EQ(one.interior_ambiguities, r.interior_ambiguities);
  }
  const GridSpec tg = torus_grid();
  const auto tv = torus_values(tg);
  const McResult a = marching_cubes_dense(tg, tv, {.block_cells = 4, .threads = 1});
  const McResult b = marching_cubes_dense(tg, tv, {.block_cells = 4, .threads = 3});
  EXPECT_TRUE(same_mesh(a.mesh, b.mesh));
}

TEST(MarchingCubes, ProgressIsReportedFromZeroToOne) {
  const GridSpec grid = torus_grid();
  const auto v = torus_values(grid);
  std::vector<double> seen;
  McOptions opt;
  opt.progress = [&](std::string_view stage, double f) {
    EXPECT_EQ(stage, "mesh");
    seen.push_back(f);
  };
  (void)marching_cubes_dense(grid, v, opt);
  ASSERT_GE(seen.size(), 2u);
  EXPECT_EQ(seen.front(), 0.0);
  EXPECT_EQ(seen.back(), 1.0);
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
}

TEST(MarchingCubes, BadInputThrows) {
  GridSpec grid;
  grid.cells = {2, 2, 2};
  std::vector<double> v(27, 1.0);
  const auto expect_invalid = [](auto&& f) {
    try {
      f();
      ADD_FAILURE() << "no throw";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
    }
  };
  expect_invalid([&] { marching_cubes_dense(grid, std::vector<double>(26, 1.0)); });
  expect_invalid([&] { marching_cubes_dense(grid, v, {.block_cells = 0}); });
  expect_invalid([&] { marching_cubes_dense(grid, v, {.threads = -1}); });
  expect_invalid([&] { marching_cubes_dense(grid, v, {.iso = std::nan("")}); });
  GridSpec bad = grid;
  bad.cell_size = 0.0;
  expect_invalid([&] { marching_cubes_dense(bad, v); });
  bad = grid;
  bad.cells = {2, 0, 2};
  expect_invalid([&] { marching_cubes_dense(bad, v); });
  v[13] = std::nan("");
  try {
    marching_cubes_dense(grid, v);
    ADD_FAILURE() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("(1, 1, 1)"), std::string::npos) << e.what();
  }
  expect_invalid([&] { blocks_near_points(grid, Eigen::Matrix3Xd::Zero(3, 1), -1.0); });
  // An empty block list is valid: an empty mesh.
  const McResult r = marching_cubes(grid, {}, dense_callback(grid, v));
  EXPECT_EQ(r.mesh.num_triangles(), 0u);
}

TEST(MarchingCubes, IsoValueShiftsTheSurface) {
  GridSpec grid;
  grid.origin = Eigen::Vector3d(-1, -1, -1);
  grid.cell_size = 0.1;
  grid.cells = {20, 20, 20};
  const auto v = sample(grid, [](const Eigen::Vector3d& p) { return p.norm(); });
  const McResult r = marching_cubes_dense(grid, v, {.iso = 0.55});
  ASSERT_TRUE(closed_manifold(r.mesh));
  for (Eigen::Index i = 0; i < r.mesh.vertices.cols(); ++i) EXPECT_NEAR(r.mesh.vertices.col(i).norm(), 0.55, 0.01);
}

}  // namespace
}  // namespace tessera
