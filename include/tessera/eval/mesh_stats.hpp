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

struct MeshStatsOptions {};

/// Topology and quality of `mesh`. Deterministic. Throws Error on invalid indices.
MeshStats mesh_stats(const TriangleMesh& mesh, const MeshStatsOptions& options = {});

}  // namespace tessera
