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
  double iso = 0.0;        ///< the surface is f = iso; f < iso is inside
  int block_cells = 8;     ///< cells per block side
  int threads = 0;         ///< 0 = all cores; the mesh does not depend on it
  ProgressCallback progress;  ///< stage "mesh"
};

struct McResult {
  /// Indexed mesh, vertices shared between cells and blocks, oriented so that normals point
  /// from f < iso to f > iso (outward when f < iso is inside).
  TriangleMesh mesh;
  std::size_t blocks = 0;                 ///< blocks evaluated
  std::size_t ambiguous_faces = 0;        ///< face ambiguities resolved by the asymptotic decider
  std::size_t interior_ambiguities = 0;   ///< cells whose interior test decided the case
};

/// Block b covers cells [b·block_cells, (b+1)·block_cells) on each axis (clipped to the grid).
/// Blocks outside the grid are ignored; duplicates are allowed. Deterministic.
McResult marching_cubes(const GridSpec& grid, std::span<const LatticeIndex> active_blocks,
                        const LatticeField& field, const McOptions& options = {});

/// Convenience for tests and small grids: every block active, values given densely
/// (x fastest, (cells[0]+1)·(cells[1]+1)·(cells[2]+1) of them).
McResult marching_cubes_dense(const GridSpec& grid, std::span<const double> values, const McOptions& options = {});

}  // namespace tessera
