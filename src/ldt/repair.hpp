#pragma once
// Private: reconciliation of the per-point LDT fans into an oriented 2-manifold
// (design in repair.cpp).

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <utility>
#include <vector>

#include "ldt/candidate_graph.hpp"
#include "tessera/core/triangle_mesh.hpp"
#include "tessera/core/uninitialized_allocator.hpp"

namespace tessera::detail {

/// A triangle of some vertex's fan, oriented counter-clockwise about that vertex's normal,
/// with the number of its vertices (1–3) whose fans contain it with that orientation.
struct FanTriangle {
  std::uint32_t a, b, c;
  std::uint8_t seen;
};

/// The candidates as the repair consumes them: FanTriangle's fields as two arrays, so that the
/// repair adopts `faces` as its own face list (face i is candidate i) instead of copying it.
struct CandidateTriangles {
  std::vector<Triangle> faces;
  std::vector<std::uint8_t> seen;  ///< 1–3 (0: ignored), one per face
  /// The producer guarantees that no directed edge is in two candidates seen by three. LDT's
  /// are: such a triangle (p, b, c) is in p's fan as b followed by c, and a fan holds each
  /// neighbour once, so a second one through p→b would be the same triangle, which the
  /// consistency rule emits once. Step A then claims edges without atomic read-modify-writes.
  bool unique_directed_edges = false;
};

/// Capacity to give CandidateTriangles::faces of `count` candidates: room for the faces the
/// repair adds after them, so that it never moves the array (the tail stays untouched, so it
/// costs address space only). Noisy overlapping scans add the most: bunny_scans_aligned adds
/// 15% (145k faces on 992k candidates), which overran a 1/16 tail and copied the array.
inline std::size_t candidate_capacity(std::size_t count) { return count + count / 4 + 4096; }

struct RepairSettings {
  bool add_back = true;
  std::size_t max_hole_edges = 40;
  /// Step H: drop tiny components next to a large one. On for overlapping scans (the
  /// scale-space mode), where they are flaps between layers; off for clean samples, where
  /// they sit in holes and dropping them only loses samples.
  bool remove_debris = false;
  /// Test oracle: step A one triangle at a time, as the header comment of repair.cpp states
  /// it. The default parallel step A gives the same outcome.
  bool serial_step_a = false;
  /// Test oracle: steps B–G without their shortcuts (every retry of step B runs, the
  /// results of the parallel read-only passes are not used, step E visits every vertex that
  /// changed). The default gives the same outcome.
  bool reference_steps = false;
  /// Test oracle: a slot for every directed candidate edge (the layout before compact slots,
  /// repair.cpp build_slots()), so no edge waits for one. The default gives the same outcome.
  bool all_slots = false;
  /// Hand the heap's free pages back (release_free_memory) after step A and after each step
  /// G when at least this many bytes are free; 0: never. The LDT passes its between-stage
  /// bound (bunny_scans_aligned: the repair's peak 110 → 108 MB, now that of the orientation).
  std::size_t release_free_bytes = 0;
};

struct RepairOutcome {
  std::vector<Triangle> triangles;
  std::vector<std::uint32_t> vertex_faces;  ///< per vertex: incident faces
  std::vector<std::uint32_t> vertex_open;   ///< per vertex: incident boundary edges
  std::size_t added_back = 0;
  std::size_t three_edge_holes = 0;
  std::size_t holes_filled = 0;
  std::size_t holes_filled_3d = 0;   ///< of holes_filled: by step D's 3D fallback (fill_shortest)
  std::size_t slits_filled = 0;      ///< of holes_filled_3d: slits longer than max_hole_edges (is_slit)
  std::size_t hole_triangles = 0;    ///< includes notch_triangles
  std::size_t notch_triangles = 0;   ///< step F: sharp concave boundary corners closed
  std::size_t removed_debris = 0;    ///< step H: faces of tiny components next to a large one
  std::size_t islands_joined = 0;    ///< step I: tiny components whose samples joined the surface
  std::size_t bridges = 0;           ///< step G: quads added across strip-shaped gaps
  std::size_t removed_nonmanifold = 0;
  std::size_t spare_slots = 0;  ///< candidate edges given a slot when a face first used them
};

/// `candidates` in the order they were produced (by lowest seeing vertex, then fan order).
/// `open_cell[v]` marks samples whose local Voronoi cell was open (boundary samples).
RepairOutcome repair_mesh(const CandidateGraph& graph, std::span<const FanTriangle> candidates,
                          const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
                          std::span<const std::uint8_t> open_cell, const RepairSettings& settings);

/// The same on candidates given as two arrays, which it consumes (no copy of the list).
RepairOutcome repair_mesh(const CandidateGraph& graph, CandidateTriangles&& candidates,
                          const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
                          std::span<const std::uint8_t> open_cell, const RepairSettings& settings);

/// Hands the heap's free pages back to the system (glibc: malloc_trim; elsewhere nothing)
/// when at least `min_free` bytes are free. The per-block lists of the candidate stage are
/// freed in the middle of the heap, where free() keeps their pages: at 1M points ~40-60 MB
/// stayed resident under the stages after it. Below the bound the pages are kept for the
/// next stage, which would otherwise fault them in again: on small clouds that costs more
/// than the pages (the bunny's run took 0.07 → 0.12 s with a 4 MB bound), on large ones the
/// pages are the peak (bunny_scans_aligned: 5 MiB of ~110 kept under the repair at 32 MB).
inline constexpr std::size_t kReleaseMinBytes = std::size_t{32} << 20;
inline constexpr std::size_t kReleaseMinBytesLarge = std::size_t{4} << 20;
void release_free_memory(std::size_t min_free = kReleaseMinBytes);

}  // namespace tessera::detail
