#pragma once
// Marching cubes with topological guarantees on a sparse set of grid blocks (DESIGN.md §3;
// Lewiner et al. 2003, MC33). The field is sampled on a regular lattice
// x(i,j,k) = origin + cell_size · (i, j, k); only the active blocks are evaluated, so a
// narrow band around a surface costs memory proportional to the band, never to the grid.

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <functional>
#include <span>
#include <vector>

#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

struct GridSpec {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  ///< lattice point (0, 0, 0)
  double cell_size = 1.0;                            ///< > 0
  std::array<int, 3> cells{1, 1, 1};                 ///< cells per axis (lattice has cells + 1 points)
};

using LatticeIndex = std::array<int, 3>;

/// Fills `values` with f at the lattice points first + (a, b, c), 0 ≤ a < count[0], ...,
/// x fastest: values[a + count[0] * (b + count[1] * c)]. The position of lattice point
/// (i, j, k) must be computed as origin + cell_size · (i, j, k) from the global indices, so
/// a point shared by two blocks gets the same value bit for bit. Called concurrently.
using LatticeField = std::function<void(const LatticeIndex& first, const LatticeIndex& count, std::span<double> values)>;

struct McOptions {
  double iso = 0.0;        ///< the surface is f = iso; f < iso is inside (f = iso counts as outside)
  int block_cells = 8;     ///< cells per block side, in [1, 1024]
  int threads = 0;         ///< ≥ 0; 0 = all cores; the mesh does not depend on it
  bool normals = true;     ///< fill mesh.normals (area-weighted, unit length, outward)
  ProgressCallback progress{};  ///< stage "mesh", called from the calling thread only
};

struct McResult {
  /// Indexed mesh, vertices shared between cells and blocks, oriented so that normals point
  /// from f < iso to f > iso (outward when f < iso is inside).
  TriangleMesh mesh;
  std::size_t blocks = 0;                 ///< blocks evaluated
  std::size_t ambiguous_faces = 0;        ///< ambiguous faces (each counted once) resolved by the asymptotic decider
  std::size_t interior_ambiguities = 0;   ///< cells whose interior test decided the case
  std::size_t tunnels = 0;                ///< cells where the interior test joined two loops by a tunnel
  std::size_t centre_vertices = 0;        ///< polygons that needed an extra centre vertex to stay manifold
  /// Cells whose trilinear topology (the exact sweep) is not "discs plus at most one tunnel"
  /// around a common patch; the mesh there is still closed and manifold but may differ in
  /// topology from the interpolant. 0 on every configuration the tests generate; counted, not thrown.
  std::size_t topology_conflicts = 0;
  std::size_t surface_cells = 0;          ///< cells that produced triangles
};

/// Block b covers cells [b·block_cells, (b+1)·block_cells) on each axis (clipped to the grid).
/// Blocks outside the grid are ignored; duplicates are allowed. Deterministic: the same
/// blocks (as a set) and values give the same mesh for any thread count. Vertex order: by
/// block (z, then y, then x), then by lattice edge within a block; triangles by block, then by
/// cell. Every crossing vertex lies on a lattice edge at the linear-interpolation point
/// (clamped to [1e-3, 1 − 1e-3] of the edge so no two vertices coincide); cells that need it
/// add a polygon centre or a tunnel ring (Lewiner et al. 2003 adds such interior vertices too).
/// The mesh is closed and manifold where the surface stays inside the active cells; it is open
/// (boundary edges) where it leaves them or the grid.
/// Throws Error(kInvalidArgument) for a grid with cell_size ≤ 0 or non-finite, cells < 1 on an
/// axis or a lattice over 2^40 points, block_cells outside [1, 1024], threads < 0, a non-finite
/// iso, or a non-finite field value (the message names the lattice point); Error(kDegenerate)
/// when the mesh would exceed 2^32 − 1 vertices. Exceptions from `field` propagate.
McResult marching_cubes(const GridSpec& grid, std::span<const LatticeIndex> active_blocks,
                        const LatticeField& field, const McOptions& options = {});

/// Convenience for tests and small grids: every block active, values given densely
/// (x fastest, (cells[0]+1)·(cells[1]+1)·(cells[2]+1) of them). Throws as above, and
/// Error(kInvalidArgument) when values has the wrong size.
McResult marching_cubes_dense(const GridSpec& grid, std::span<const double> values, const McOptions& options = {});

/// The blocks (sorted by z, y, x; unique) with a cell that meets the axis-aligned cube of
/// half-width `radius` (same unit as the grid, ≥ 0) around at least one point (3 × n): a
/// superset of the cells within `radius`. A narrow band for marching_cubes: pass a radius
/// that covers where the surface can be. Points outside the grid only contribute blocks inside it.
/// Throws Error(kInvalidArgument) on a bad grid, block_cells outside [1, 1024], a negative or
/// non-finite radius or non-finite points.
std::vector<LatticeIndex> blocks_near_points(const GridSpec& grid, const Eigen::Matrix3Xd& points, double radius,
                                             int block_cells = 8);

}  // namespace tessera
