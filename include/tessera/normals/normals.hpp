#pragma once
// Normals (DESIGN.md §1; dissertation ch. 4 steps 1–2): PCA estimation from the k nearest
// neighbours and Hoppe's minimum-spanning-tree orientation (Hoppe et al. 1992, §3.3).
//
// Every function here is deterministic: the same input and options give bit-identical
// output for any thread count.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

enum class NormalStatus : std::uint8_t {
  kOk = 0,
  kCoincident,  ///< all neighbours coincide with the point: normal arbitrary (+z), confidence 0
  kCollinear,   ///< neighbours (nearly) on a line: normal arbitrary ⟂ line, confidence 0
  /// The PCA normal was more than 60° from a strong consensus of its neighbours' normals
  /// (typical at noisy open boundaries, where a one-sided neighbourhood is thinner across
  /// the boundary than the noise is deep): replaced by the consensus direction.
  kOutlier,
};

struct NormalOptions {
  /// Neighbourhood size: the point itself plus its k nearest OTHER points (k + 1 points
  /// enter the covariance; the same k is the degree of the kNN graph, KnnGraph semantics).
  /// Range ≥ 2. When the cloud has ≤ k points, all other points are used.
  std::size_t k = 15;
  int threads = 0;  ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress;  ///< stages "knn", "pca"
  bool replace_outliers = true;  ///< run the kOutlier consensus pass
  /// Refine the plane-fit normal by an order-2 jet fit in the PCA frame (needs k ≥ 8).
  bool quadric_refine = true;
};

/// λ_mid ≤ kCollinearRatio · λ_max (σ_mid/σ_max ≤ 1e-3) ⇒ kCollinear.
inline constexpr double kCollinearRatio = 1e-6;

struct NormalResult {
  Eigen::Matrix3Xd normals;          ///< 3 × n, unit length, never NaN (unoriented)
  std::vector<double> confidence;    ///< 1 − 3·λ_min / (λ0 + λ1 + λ2), in [0, 1]; 0 when flagged
  std::vector<NormalStatus> status;  ///< per point
  std::size_t flagged = 0;           ///< points whose status is not kOk
  std::size_t coincident = 0;        ///< of which kCoincident
  std::size_t collinear = 0;         ///< of which kCollinear
  std::size_t outliers = 0;          ///< of which kOutlier (those keep their confidence)
};

/// PCA normals: the eigenvector of the smallest eigenvalue of the covariance of the point
/// and its k nearest others about their centroid (DESIGN.md §1), then one consensus pass
/// (see NormalStatus::kOutlier; it reads only the PCA normals, so it is order-free). Throws
/// Error(kInvalidArgument) for k < 2, a cloud of < 3 points, or NaN/Inf positions.
NormalResult estimate_normals(const PointCloud& cloud, const NormalOptions& options = {});

/// Same, on a precomputed kNN graph of `cloud.positions` (knn_graph of a KnnIndex of them).
/// The k used is min(options.k, graph.k): a wider graph is fine, only the first k entries of
/// each row are read (KnnGraph's prefix property), so the result equals that of the graph
/// built with k. Throws Error(kInvalidArgument) when the graph's size differs from the
/// cloud's, or when that k is < 2.
NormalResult estimate_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options = {});

struct OrientOptions {
  std::size_t k = 15;  ///< kNN graph degree before symmetrisation, ≥ 2
  /// Edges whose direction is far out of both tangent planes (|n_i·ê|·|n_j·ê| above this,
  /// in [0, 1]) join two sheets rather than walk along one, and their sign is unreliable:
  /// they are left out of the spanning tree. 1 keeps every edge.
  double max_normal_alignment = 0.25;
  /// kNN components are bridged by their closest tangential pair when that pair is within
  /// bridge_factor × the k-th-neighbour distance of the searching point (0 = never bridge).
  double bridge_factor = 2.0;
  int threads = 0;            ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress;  ///< stages "knn", "orient"
};

struct OrientResult {
  Eigen::Matrix3Xd normals;             ///< 3 × n, consistently oriented per component
  std::vector<std::uint32_t> component; ///< component id per point (0 = largest, ties: lowest point index)
  std::size_t components = 0;
  std::size_t bridges = 0;              ///< edges added to join kNN components of one surface
  std::size_t flipped = 0;              ///< normals flipped relative to the input
  std::size_t repaired_patches = 0;     ///< patches flipped after propagation (cut off by disagreeing edges)
  /// false when some component admits no consistent orientation (e.g. a Möbius strip):
  /// the normals are still the MST propagation, but a user must know.
  bool orientable = true;
  /// Tangential graph edges whose normals clearly disagree after orientation (n_i·n_j < −0.5).
  std::size_t inconsistent_edges = 0;
  /// Points in the largest connected cluster of inconsistent edges' endpoints; a component
  /// of m points whose cluster reaches max(24, 2k, ⌈0.5·√m⌉) points is judged
  /// non-orientable (a seam across a Möbius-like strip grows like √m; noise clusters do not).
  std::size_t largest_seam = 0;
  std::vector<std::uint32_t> non_orientable_components;  ///< ids of components judged non-orientable
};

/// Orients `cloud.normals` (which must be present; they are normalised first) by
/// propagation along a minimum spanning tree of the symmetrised kNN graph with edge weight
/// 1 − |n_i·n_j| + |n_i·ê|·|n_j·ê| (Hoppe 1992 §3.3 plus a penalty for edges leaving the
/// tangent plane). One root per component; each component is then turned so that its
/// area-weighted flux Σ a_i n_i·(p_i − c) is positive (divergence theorem: outward for a
/// closed surface), or, when that vote is too weak (flat open sheets), so that its mean
/// normal points along + of its dominant axis. Throws Error(kInvalidArgument) when normals
/// are missing, zero or non-finite, or for k < 2.
OrientResult orient_normals(const PointCloud& cloud, const OrientOptions& options = {});

/// Same, on a precomputed kNN graph of `cloud.positions`. The k used is min(options.k,
/// graph.k): only the first k entries of each row are read, so a wider graph gives the same
/// result as the graph built with k. Throws Error(kInvalidArgument) also for options.k < 2.
OrientResult orient_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const OrientOptions& options = {});

// ---- "make sure a cloud has oriented normals" (used by `tessera normals`, `reconstruct`) ----

enum class NormalsPolicy : std::uint8_t {
  kAuto,      ///< use the cloud's normals when present, else estimate and orient
  kInput,     ///< use the cloud's normals; Error(kInvalidArgument) when absent
  kEstimate,  ///< always estimate and orient, ignoring any input normals
};

/// "auto", "input", "estimate" ↔ policy.
std::optional<NormalsPolicy> parse_normals_policy(std::string_view name);
std::string_view to_string(NormalsPolicy policy);

struct OrientedNormalsOptions {
  NormalsPolicy policy = NormalsPolicy::kAuto;
  std::size_t k = 15;  ///< NormalOptions::k and OrientOptions::k (one shared kNN graph)
  /// When normals are estimated, build the kNN graph with max(k, graph_k) neighbours and
  /// return it (OrientedNormals::graph) for a later stage that needs more than k; estimation
  /// and orientation read only its first k (the normals do not depend on graph_k).
  std::size_t graph_k = 0;
  /// Keep KnnGraph::dist_sq in the returned graph. Estimation and orientation do not read
  /// the stored distances (they re-evaluate the few they need from the positions), so a
  /// caller that does not need them either (LDT) passes false: the kNN search then does not
  /// store them at all (a third of the graph's memory at k = 32).
  bool graph_distances = true;
  int threads = 0;
  ProgressCallback progress;  ///< stages "index", "knn", "pca", "orient"
};

struct OrientedNormals {
  PointCloud cloud;  ///< the input with unit normals; when estimated also the attributes
                     ///< "confidence" and "normal_status" (NormalStatus as a number)
  bool estimated = false;    ///< false: the input normals were used (only normalised)
  NormalResult estimate;     ///< filled when estimated
  OrientResult orientation;  ///< filled when estimated
  /// When estimated: the index over cloud.positions and its kNN graph with
  /// max(k, graph_k) neighbours (KnnGraph semantics), for the caller to reuse. Empty
  /// (nullopt / size 0) when the input normals were used.
  std::optional<KnnIndex> index;
  KnnGraph graph;
};

/// Applies the policy. Input normals are used as they are, only normalised (DESIGN.md §1);
/// a zero or non-finite input normal throws Error(kInvalidArgument) under kInput and makes
/// kAuto estimate instead.
OrientedNormals compute_oriented_normals(const PointCloud& cloud, const OrientedNormalsOptions& options = {});

/// Shorthand: compute_oriented_normals(cloud, {policy, k, 0, threads}).cloud.
PointCloud with_oriented_normals(const PointCloud& cloud, NormalsPolicy policy = NormalsPolicy::kAuto,
                                 std::size_t k = 15, int threads = 0);

}  // namespace tessera
