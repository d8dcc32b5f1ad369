#pragma once
// Localized Delaunay Triangulation (DESIGN.md §2; Gopi's dissertation ch. 4, §6.7, §7.3.1).
//
// Every sample is triangulated from its own neighbourhood, independently of all others:
//   1. spacing L_p (nearest sample, or a robust median of the nearest few),
//   2. candidates P_p (Euclidean ‖q−p‖ ≤ m·L_p, or anisotropic Q_p(q) ≤ m²·L_p² with
//      Q_p(q) = ‖q−p‖² + (n_p·(q−p))², optional eq. 6.23 pruning), made symmetric,
//   3. projection by rotation onto p's tangent plane (distances from p preserved),
//   4. exact angular order, 5. the Delaunay-neighbour pass with backtracking (open cell ⇒
//      boundary where the angular gap is ≥ π),
//   6. triangles kept where all three vertices' fans agree (§4.6, §7.3.1),
// then the local answers are reconciled into an oriented 2-manifold by a deterministic,
// serial repair pass (see src/ldt/repair.cpp for its design).
//
// Output vertices are exactly the input samples (same indices); duplicates and points that
// end in no triangle stay as unreferenced vertices and are reported in `status`.
// Results are bit-identical for any `threads`.

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {

/// Distance used for the spacing L_p and the candidate test (dissertation §6.7).
enum class LdtMetric : std::uint8_t {
  kEuclidean,    ///< ‖q−p‖ ≤ m·L_p (paper: m = 2)
  kAnisotropic,  ///< Q_p(q) ≤ m²·L_p² (paper: m² = 5.83); uses the normals
};

/// How L_p is computed.
enum class SpacingRule : std::uint8_t {
  kNearest,  ///< distance to the single nearest other sample (the paper)
  kMedian,   ///< the ⌈s/2⌉-th smallest of the s nearest (robust to "prohibited" close pairs)
};

enum class PointStatus : std::uint8_t {
  kInterior = 0,  ///< vertex with a closed fan of triangles
  kBoundary = 1,  ///< vertex on a boundary edge of the output
  kIsolated = 2,  ///< in no output triangle
  kDuplicate = 3, ///< coincides (within tolerance) with a lower-index sample; skipped
  kDegenerate = 4,///< fewer than two usable projected candidates; in no triangle
};

struct LdtOptions {
  LdtMetric metric = LdtMetric::kAnisotropic;
  SpacingRule spacing = SpacingRule::kMedian;
  std::size_t spacing_neighbors = 6;  ///< s for kMedian, ≥ 1
  /// Candidate multiplier m (> 1). 0 = default for the metric (chosen by measurement,
  /// docs/ldt.md): 2.5 for both metrics. Paper values: 2 (Euclidean), √5.83 (anisotropic).
  double multiplier = 0.0;
  /// Eq. 6.23: also reject q when Q_p(q) > L_q² + L_q² sin²θ + 1.5 L_p² + 2 L_p L_q (sinθ + cosθ),
  /// θ = angle between the normals. Only with kAnisotropic.
  bool normal_angle_pruning = false;
  /// K, ≥ 2: P_p is first looked for among the K = min(knn, n − 1) nearest other samples;
  /// when they all lie within the Euclidean bound m·L_p, the whole ball completes it (or, with
  /// complete_candidates = false, P_p keeps those K). The default equals max_candidates:
  /// then the ball is needed only where fewer than max_candidates of the K nearest pass the
  /// bound yet none lies beyond it (the result then never depends on knn). The duplicates and
  /// the spacing read the K nearest too. No K-row is stored: the balls are searched on a grid.
  std::size_t knn = 32;
  /// true: when all `knn` neighbours pass the bound, the whole ball completes P_p (exact).
  /// false: P_p is cut to the knn nearest (counted in truncated_candidates); measured in docs/ldt.md.
  bool complete_candidates = true;
  std::size_t max_candidates = 32;   ///< cap on |P_p| before symmetrisation, ≥ 2
  /// Samples closer than this × their robust spacing (or exactly equal) to a lower-index
  /// sample are duplicates, in [0, 0.5).
  double duplicate_tolerance = 1e-3;
  bool repair = true;                ///< add back triangles seen by 1–2 vertices, fill holes
  std::size_t max_hole_edges = 40;   ///< holes up to this many edges may be filled (see repair.cpp), ≥ 3
  /// Scale-space pass (for overlapping noisy scans): iterations of projecting each point onto
  /// the PCA plane of its smoothing_neighbors nearest; the connectivity is built on that
  /// smoothed copy and the output keeps the original positions. 0 = the pure pipeline.
  int smoothing_iterations = 0;
  std::size_t smoothing_neighbors = 15;  ///< k of the scale-space pass, ≥ 3
  /// With smoothing_iterations > 0: the mesh vertices are the smoothed positions (an
  /// approximating surface, cleaner on layered scans) instead of the input samples.
  bool output_smoothed_positions = false;
  int threads = 0;                   ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress;         ///< stages "ldt.smooth" (if enabled), "ldt.knn", "ldt.candidates", "ldt.fans", "ldt.triangles", "ldt.repair"
};

struct LdtStats {
  std::size_t points = 0;
  std::size_t duplicates = 0;
  std::size_t degenerate = 0;
  std::size_t isolated = 0;              ///< non-duplicate, non-degenerate points in no triangle
  std::size_t interior = 0;
  std::size_t boundary = 0;
  std::size_t open_cells = 0;            ///< points whose local Voronoi cell was open (gap ≥ π)
  std::size_t candidates = 0;            ///< Σ |P_p| after symmetrisation
  std::size_t truncated_candidates = 0;  ///< points whose candidate set hit max_candidates
  std::size_t triangles_seen_by_3 = 0;   ///< the consistency rule (§4.6)
  std::size_t triangles_seen_by_2 = 0;
  std::size_t triangles_seen_by_1 = 0;
  std::size_t added_back = 0;            ///< triangles seen by 1–2 vertices kept by the repair
  std::size_t three_edge_holes = 0;      ///< closed by one triangle (Fig. 7.3)
  std::size_t holes_filled = 0;          ///< small holes (> 3 edges) triangulated
  std::size_t hole_triangles = 0;
  std::size_t removed_nonmanifold = 0;   ///< triangles removed to make every vertex one fan
  /// Triangles that all three vertices' fans contain, but with disagreeing orientations:
  /// the normal field flips there (non-orientable surface, or badly oriented normals).
  /// They are left out, so the mesh stays oriented and is cut open along the seam.
  std::size_t orientation_conflicts = 0;
  std::size_t faces = 0;
  std::size_t boundary_edges = 0;
};

struct LdtResult {
  TriangleMesh mesh;                 ///< vertices = input positions, normals = input normals
  std::vector<PointStatus> status;   ///< per input point
  std::vector<std::uint32_t> representative;  ///< per point: itself, or the sample it duplicates
  LdtStats stats;
  double multiplier = 0.0;           ///< the m actually used
  /// false when orientation_conflicts > 0: the sampled surface looks non-orientable (e.g. a
  /// Möbius strip) or the normals disagree; the mesh is then cut along the seam.
  bool orientable = true;
  std::vector<std::pair<std::string, double>> stage_seconds;  ///< wall time per stage, in order
};

/// Neighbourhoods of cloud.positions computed earlier (e.g. returned by
/// compute_oriented_normals), reused instead of being built again. Give both or neither. Rows
/// may be longer or shorter than options.knn (only up to its first knn entries are read; the
/// index answers where a short row does not settle a sample, and the candidate balls are
/// searched on a grid); the mesh is the same either way. Ignored by the scale-space pass,
/// whose smoothed copy has neighbours of its own.
struct LdtNeighborhoods {
  const KnnIndex* index = nullptr;  ///< built over exactly cloud.positions
  const KnnGraph* graph = nullptr;  ///< knn_graph of that index (only its ids are read; dist_sq may be empty)
};

/// Reconstructs a triangle mesh from `cloud`, which must carry oriented unit normals
/// (estimate and orient them first, e.g. with estimate_normals + orient_normals).
/// Internally the samples are processed in Morton (spatial) order, which is also the fixed
/// total order behind the "lowest index" tie-breaks of contention and repair: the mesh is the
/// same whatever order the input lists the samples in (up to equal Morton codes). Duplicates
/// still keep the lowest input index.
/// Throws Error(kInvalidArgument) when normals are missing, an option is out of range, the
/// reused neighbourhoods do not match the cloud, or the cloud fails validate();
/// Error(kDegenerate) for fewer than 3 points.
LdtResult reconstruct_ldt(const PointCloud& cloud, const LdtOptions& options = {});
LdtResult reconstruct_ldt(const PointCloud& cloud, const LdtOptions& options, const LdtNeighborhoods& reuse);

struct LdtPipelineOptions {
  NormalsPolicy normals = NormalsPolicy::kAuto;  ///< input normals or estimate + orient (DESIGN.md §1)
  std::size_t normals_k = 15;                    ///< PCA / orientation neighbourhood, ≥ 2
  /// threads and progress here serve every stage: "sort", the normals' "index", "knn", "pca",
  /// "orient" (when estimated), then the ldt.* stages.
  LdtOptions ldt;
};

struct LdtPipelineResult {
  LdtResult ldt;                   ///< in the input's ids, as reconstruct_ldt returns it
  bool normals_estimated = false;  ///< false: the input normals were used
  bool normals_orientable = true;  ///< false: the normal field admits no consistent orientation
  double sort_seconds = 0.0;       ///< the spatial sort (not in ldt.stage_seconds)
};

/// Raw points in, mesh out: sorts the samples spatially once, gets oriented normals per
/// options.normals (compute_oriented_normals) on a kNN graph of normals_k neighbours, and
/// runs reconstruct_ldt reusing that graph; the result is mapped back to the input's ids. Normals
/// are those compute_oriented_normals gives on the sorted copy (orientation tie-breaks follow
/// the spatial order, as LDT's do). Throws what those two throw.
LdtPipelineResult reconstruct_ldt_from_points(const PointCloud& cloud, const LdtPipelineOptions& options = {});
/// The same, taking the cloud over: it is released (left empty) as soon as the pipeline has
/// its own sorted copy, so a caller that needs it no more (the CLI) does not keep a second
/// copy of the positions alive through every stage. Same result as the const& overload.
LdtPipelineResult reconstruct_ldt_from_points(PointCloud&& cloud, const LdtPipelineOptions& options = {});

std::string_view to_string(PointStatus status);
std::string_view to_string(LdtMetric metric);
std::string_view to_string(SpacingRule rule);

}  // namespace tessera
