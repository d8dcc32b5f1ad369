#pragma once
// Private pieces of the normals stage, exposed to tests.

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "tessera/normals/normals.hpp"

namespace tessera::detail {

struct PcaNormal {
  Eigen::Vector3d normal;  ///< unit, unoriented
  double confidence = 0.0;
  NormalStatus status = NormalStatus::kOk;
  double ambiguity = 0.0;  ///< λ_min / λ_mid: near 1 when the normal direction is ill-defined
};

/// λ_min / λ_mid above this: estimate_on_graph re-estimates on the kNN graph's 2-ring (and
/// fits the jet only when the 2-ring does not win).
inline constexpr double kAmbiguous = 0.3;

/// PCA normal of the point `self` and the `count` points listed in `neighbours` (all
/// columns of `points`). Covariance from one pass of sums over the offsets q − self (small,
/// so the centring loses nothing to the coordinates' magnitude); smallest eigenpair by
/// Newton on the characteristic polynomial with a residual check, else Eigen's solvers (see
/// smallest_eigenvector). With `refine`, the normal is refined by quadric_normal when the
/// ambiguity is ≤ `refine_max_ambiguity`.
PcaNormal pca_normal(const Eigen::Matrix3Xd& points, std::uint32_t self, const std::uint32_t* neighbours,
                     std::size_t count, bool refine = false,
                     double refine_max_ambiguity = std::numeric_limits<double>::infinity());

/// Normal of the least-squares quadric height field over the frame (normal, major axis),
/// centred at the point; `offsets` holds the `count` neighbours' q − p as x, y, z triples
/// (the point itself is the implicit sample 0). Returns `normal` when the fit is
/// ill-conditioned, too far from it, or does not remove most of `plane_residual` (Σ of
/// squared plane-fit heights).
Eigen::Vector3d quadric_normal(const double* offsets, std::size_t count, const Eigen::Vector3d& normal,
                               const Eigen::Vector3d& major, double plane_residual);

/// Solves the symmetric positive definite 6 × 6 system a·x = b (row-major a) by LDLᵀ
/// without pivoting; false when a pivot is ≤ 1e-8 × the largest (ill-conditioned) or not
/// finite, x then unspecified.
bool solve_spd6(const std::array<double, 36>& a, const std::array<double, 6>& b, std::array<double, 6>& x);

/// Smallest-eigenvalue eigenvector (unit) and the eigenvalues (ascending) of a symmetric
/// 3×3 matrix. Without `major`: Newton on the characteristic polynomial of the unit-trace
/// matrix from 0 and the longest cross product of two rows of cov − λ_min·I, accepted when
/// it converged and its residual is ≤ 1e-10 × λ_max (what fails: λ_min ≈ λ_mid, rank ≤ 1,
/// a non-PSD matrix). Otherwise, and always when `major` (the largest eigenvalue's vector)
/// is wanted: Eigen's closed form with the same residual check, redone by the iterative
/// solver when poor; `used_fallback` says whether that iterative solver was needed.
void smallest_eigenvector(const Eigen::Matrix3d& cov, Eigen::Vector3d& vector, Eigen::Vector3d& values,
                          bool& used_fallback, Eigen::Vector3d* major = nullptr);

/// The body of estimate_normals_with_graph. Every sum, the 2-ring's included, runs in the
/// order of the graph's rows, which list the same points in the same order under any
/// labelling: on a spatially sorted copy with the relabelled graph
/// (detail::knn_graph_relabelled) the result is bit-identical to the caller's order, and
/// map_back() returns it there.
NormalResult estimate_on_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options);

/// The result for the cloud in caller order from the one on its copy sorted by `order`
/// (copy position s holds caller point order[s]).
NormalResult map_back(const NormalResult& sorted_result, const std::vector<std::uint32_t>& order, int threads);

/// True when order[s] == s for all s (a cloud already in spatial order).
bool is_identity(const std::vector<std::uint32_t>& order);
/// rank[order[s]] = s.
std::vector<std::uint32_t> inverse_permutation(const std::vector<std::uint32_t>& order, int threads);
/// Columns m.col(order[0]), m.col(order[1]), …
Eigen::Matrix3Xd permuted_columns(const Eigen::Matrix3Xd& m, const std::vector<std::uint32_t>& order, int threads);

/// A copy of m (3 × n) written by fixed chunks on `threads`: a serial copy of the normals
/// at 1M points (24 MB, first touch included) was several ms of one core.
Eigen::Matrix3Xd copied_columns(const Eigen::Matrix3Xd& m, int threads);

/// A unit vector ⟂ `dir` (unit), chosen deterministically from its smallest component.
Eigen::Vector3d any_perpendicular(const Eigen::Vector3d& dir);

}  // namespace tessera::detail

namespace tessera::detail {

/// The cloud's normals scaled to unit length; throws Error(kInvalidArgument) naming the
/// point when one is missing, zero or non-finite.
Eigen::Matrix3Xd normalized_normals(const PointCloud& cloud, const char* what);

}  // namespace tessera::detail

#include "tessera/neighbors/graph.hpp"

namespace tessera::detail {

/// The minimum spanning forest of `edges` under `keys` (keys[e] = non-negative float weight
/// bits << 32 | e; all ones = left out) as orient_normals grows it (filter rounds of parallel
/// Borůvka, each over the ~`light` lightest keys still joining two trees; 0 = as few as
/// possible per round): in_tree[e] = 1 for its edges, exactly
/// Kruskal's forest for any thread count. `sign` gets Hoppe's propagation from each
/// component's lowest point (+1; a child keeps its parent's sign when n_p·n_c > 0, else
/// flips), `component` the components numbered by their lowest point. Returns false,
/// leaving sign and component unset, when a tree edge's normals are exactly perpendicular
/// (orient_normals then walks the tree). `normals` 3 × n, unit; n < 2^31, else
/// Error(kInvalidArgument), also when keys.size() != edges.size() or a key's weight bits are
/// negative.
bool spanning_forest_signs(const UndirectedEdges& edges, const std::vector<std::uint64_t>& keys,
                           const Eigen::Matrix3Xd& normals, std::size_t light, int threads, std::vector<std::uint8_t>& in_tree,
                           std::vector<std::int8_t>& sign, std::vector<std::uint32_t>& component);

/// orient_normals' own spanning forest of the symmetrised kNN graph (the first k entries of
/// `graph`'s rows over `positions`, unit `normals`, both 3 × n), its rows taken in blocks of
/// `block_rows` (a multiple of 64 in [64, 65536], else Error(kInvalidArgument); orient_normals
/// uses 4096). Per edge e of symmetric_edges(graph, {.k = k}): keys[e] = its float weight bits
/// << 32 | e, all ones when it is left out (alignment above `max_alignment`), and
/// in_tree[e] = 1 for the forest's edges, which are Kruskal's on those keys whatever the block
/// size and thread count. For tests; n < 2^31, k ≤ graph.k.
void orientation_forest(const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals, const KnnGraph& graph,
                        std::size_t k, double max_alignment, std::size_t block_rows, int threads,
                        std::vector<std::uint64_t>& keys, std::vector<std::uint8_t>& in_tree);

/// compute_oriented_normals, moving `cloud` into the result (OrientedNormals::cloud) instead
/// of copying it; results identical. The LDT pipeline hands it its sorted copy.
OrientedNormals compute_oriented_normals_consuming(PointCloud&& cloud, const OrientedNormalsOptions& options);

}  // namespace tessera::detail
