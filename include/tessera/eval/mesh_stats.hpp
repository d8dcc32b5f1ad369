#pragma once
// Mesh evaluation (`tessera stats`): topology (manifoldness, components, boundary loops,
// Euler characteristic, genus, orientation) and triangle quality. DESIGN.md §4 defines
// the words: manifold = every edge has 1 or 2 faces and every vertex's faces form one fan;
// per component χ = V − E + F and genus g = (2 − χ − b)/2 for b boundary loops.

#include <cstddef>
#include <vector>

#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

struct ComponentStats {
  std::size_t vertices = 0;  ///< vertices referenced by this component's faces
  std::size_t edges = 0;
  std::size_t faces = 0;
  long euler_characteristic = 0;  ///< V − E + F
  std::size_t boundary_loops = 0;
  /// (2 − χ − b) / 2; for a non-orientable component this is the "orientable genus"
  /// formula applied anyway (a Möbius strip gives 0.5 → reported as floor; see orientable).
  long genus = 0;
  bool orientable = true;  ///< false when no consistent orientation exists (e.g. Möbius)
};

struct MeshStats {
  std::size_t vertices = 0;           ///< all vertices, including unreferenced ones
  std::size_t isolated_vertices = 0;  ///< referenced by no face
  std::size_t faces = 0;
  std::size_t degenerate_faces = 0;   ///< repeated index or zero area
  std::size_t duplicate_faces = 0;    ///< same vertex set as an earlier face
  std::size_t edges = 0;
  std::size_t boundary_edges = 0;     ///< edges with one face
  std::size_t nonmanifold_edges = 0;  ///< edges with three or more faces
  std::size_t nonmanifold_vertices = 0;  ///< vertices whose faces form more than one fan
  std::size_t boundary_loops = 0;
  std::size_t components = 0;         ///< connected components of faces (edge- or vertex-connected)
  long euler_characteristic = 0;
  long genus = 0;                     ///< sum over components
  bool manifold = false;              ///< no non-manifold edge or vertex
  bool consistently_oriented = false; ///< every interior edge used once in each direction
  bool orientable = false;            ///< a consistent orientation exists for every component
  double min_angle_deg = 0.0;         ///< smallest triangle angle (non-degenerate faces)
  double min_angle_p01_deg = 0.0;     ///< 1st percentile of the per-face minimum angle
  double share_min_angle_under_10deg = 0.0;  ///< share of faces whose smallest angle < 10°
  std::vector<ComponentStats> per_component;  ///< sorted by descending face count, ties by lowest vertex
};

struct MeshStatsOptions {
  int threads = 0;  ///< worker threads, 0 = all cores; the result does not depend on it
};

/// Topology and quality of `mesh`. Deterministic for any thread count.
///
/// Conventions (what each count means when the mesh is not a clean manifold):
/// - A face with a repeated index is degenerate and takes no part in topology (it has no
///   three proper edges). A zero-area face with three distinct indices is degenerate too
///   but does take part in topology (it is combinatorially valid); it is left out of the
///   angle statistics. Duplicate faces (same vertex set as an earlier face, either
///   orientation) are counted and kept in topology, so they show up as non-manifold edges
///   or an inconsistent orientation, as they would for any consumer of the mesh.
/// - Fans: a vertex's faces are grouped by shared edges at that vertex (any number of
///   faces per edge); more than one group is a non-manifold vertex (a pinch). So three
///   faces on one edge give one non-manifold edge and no non-manifold vertex.
/// - Boundary loops: the one-face edges at each vertex are paired within the vertex's fan
///   group, in edge order; chains that cannot close (next to a non-manifold edge) count as
///   one loop each.
/// - Orientation is propagated across edges with exactly two faces; edges with three or
///   more faces constrain nothing. `consistently_oriented` means no directed edge is used
///   by two faces (so every two-face edge is used once in each direction).
/// - `euler_characteristic` and `genus` are sums over components; unreferenced vertices
///   are not in any component. genus = ⌊(2 − χ − b)/2⌋ per component.
/// - Angles: degrees, over faces with three distinct indices and non-zero area; the 1st
///   percentile is the per-face minimum at rank ⌊0.01·(n−1)⌋ in ascending order.
/// Throws Error(kInvalidArgument) on an out-of-range index or NaN/Inf vertex.
MeshStats mesh_stats(const TriangleMesh& mesh, const MeshStatsOptions& options = {});

}  // namespace tessera
