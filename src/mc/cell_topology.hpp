#pragma once
// Private: the isosurface topology of the trilinear interpolant inside one lattice cell, and
// its triangulation. Built from the interpolant directly instead of from a 33-case table
// (published MC33 tables contain errors: Custódio et al. 2013, Vega et al. 2019):
//   1. face by face, pair the edge crossings into segments; an ambiguous face is decided by
//      the asymptotic decider (Nielson & Hamann 1991), computed from the four face values in
//      a canonical order so both cells sharing the face decide identically;
//   2. chain the oriented segments into closed loops on the cell boundary;
//   3. decide which boundary patches of one sign are joined through the interior (the MC33
//      interior ambiguity, Lewiner et al. 2003 §3) by an exact sweep of the bilinear
//      cross-sections z = t (see corner_components in cell_topology.cpp);
//   4. every loop bounds a disc, except two loops joined by a tunnel, which bound an annulus.
// Corners are numbered c = x + 2y + 4z; the 12 edges are numbered axis * 4 + (index among the
// four parallel edges). Values passed in are g = f − iso; "negative" means g < 0.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <vector>

namespace tessera::mc_detail {

struct CellEdge {
  std::uint8_t a;     ///< lower corner
  std::uint8_t b;     ///< upper corner, b = a + (1 << axis)
  std::uint8_t axis;  ///< 0, 1, 2
};

/// The 12 edges of the unit cell.
extern const std::array<CellEdge, 12> kCellEdges;

/// Bit mask of the two cell faces (face id 2·axis + side) that contain edge e.
std::uint8_t edge_face_mask(int e);

/// Asymptotic decider on one face. Arguments are the face values at (u, v) = (0,0), (1,0),
/// (0,1), (1,1) with u the lower of the face's two axes. Precondition: the face is ambiguous
/// (g00, g11 on one side of 0, g10, g01 on the other). True when the negative corners are
/// joined across the face (the bilinear saddle value is < 0). Ties (saddle exactly at iso)
/// count as positive, like lattice values.
bool face_joins_negatives(double g00, double g10, double g01, double g11);

struct CellTopology {
  std::uint8_t negative_mask = 0;        ///< bit c set when g[c] < 0
  std::uint8_t ambiguous_faces = 0;      ///< bit (2·axis + side) set for ambiguous faces
  std::array<std::int8_t, 12> next{};    ///< next crossed edge along its loop, −1 if not crossed
  int num_loops = 0;
  std::array<std::uint8_t, 13> loop_offset{};  ///< loop l is loop_edges[loop_offset[l], loop_offset[l+1])
  std::array<std::uint8_t, 12> loop_edges{};   ///< crossed edges, loop by loop, in loop order
  /// Boundary patches: connected pieces of one sign on the cell surface, each labelled by its
  /// smallest corner (every patch contains a corner).
  std::array<std::uint8_t, 8> patch{};
  /// Components of {g < 0} and {g ≥ 0} in the closed cell according to the surface built here
  /// (patches, merged where a tunnel joins them), labelled by smallest corner.
  std::array<std::uint8_t, 8> region{};
  /// The same components according to the exact trilinear sweep. Differs from `region` only
  /// in configurations discs plus one tunnel cannot represent (counted as a conflict).
  std::array<std::uint8_t, 8> trilinear_region{};
  std::array<int, 2> tunnel{-1, -1};  ///< loops joined by a tunnel (annulus), or −1
  bool interior_tested = false;       ///< a tunnel was possible and the sweep decided it
  bool conflict = false;              ///< region != trilinear_region
};

/// Topology of the isosurface g = 0 in one cell (g = f − iso at the 8 corners).
CellTopology cell_topology(const std::array<double, 8>& g);

/// Components of {g < 0} (negative = true) or {g ≥ 0} (negative = false) of the trilinear
/// interpolant over the closed unit cell, as corner labels (smallest corner of the component;
/// corners of the other sign get label 255). Exact up to rounding; see the .cpp for the sweep.
std::array<std::uint8_t, 8> corner_components(const std::array<double, 8>& g, bool negative);

/// Triangles of one cell. Vertex references: 0..11 are the crossing vertices on the cell's
/// edges (positions in edge_pos), 12 + i is extra vertex i appended to `extra` by this call
/// (a polygon centre or a tunnel ring vertex). Triangles are counter-clockwise seen from the
/// g ≥ 0 side, so normals point from g < 0 to g ≥ 0.
struct CellTriangles {
  std::vector<std::array<int, 3>> triangles;
  std::vector<Eigen::Vector3d> extra;
  int centre_vertices = 0;  ///< polygons that needed a centre vertex to stay manifold
};
void triangulate_cell(const CellTopology& topo, const std::array<Eigen::Vector3d, 12>& edge_pos, CellTriangles& out);

}  // namespace tessera::mc_detail
