#pragma once
// The spatial index shared by every stage: k-nearest-neighbour and radius queries on a
// fixed 3D point set. Wraps nanoflann's kd-tree (src/neighbors/knn_index.cpp is the only
// file that includes it), built over a Morton-ordered copy of the points; indices in and
// out are always the caller's. All distances in and out are *squared* except `radius`.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace tessera {

/// All point indices of `points` (3 × n) in Morton (Z-curve) order: coordinates quantised to
/// 21 bits per axis over the bounding cube, bits interleaved, ties by index. The same order
/// KnnIndex::spatial_order() gives. Deterministic for any `threads` (0 = all cores).
/// Throws Error(kInvalidArgument) for more than 2^32 points.
std::vector<std::uint32_t> spatial_order(const Eigen::Matrix3Xd& points, int threads = 0);

class KnnIndex {
 public:
  /// Builds the index over a copy of `points` (3 × n). n may be 0 (queries return nothing).
  /// `threads` (0 = all cores; default one, as a library object built inside another
  /// stage's arena should not start its own) sorts the points spatially; the index does not
  /// depend on it.
  explicit KnnIndex(const Eigen::Matrix3Xd& points, int threads = 1);
  ~KnnIndex();
  KnnIndex(KnnIndex&&) noexcept;
  KnnIndex& operator=(KnnIndex&&) noexcept;
  KnnIndex(const KnnIndex&) = delete;
  KnnIndex& operator=(const KnnIndex&) = delete;

  std::size_t size() const noexcept;
  const Eigen::Matrix3Xd& points() const noexcept;
  /// All point indices in the index's internal Morton (Z-curve) order. Issuing many queries
  /// in this order is much more cache-friendly than index order on unsorted clouds.
  const std::vector<std::uint32_t>& spatial_order() const noexcept;

  /// The min(k, n) points nearest to `query`, ascending by squared distance, ties by index.
  /// The set itself is canonical too: among points tied at the k-th distance the lowest
  /// indices are taken, so a query with k' < k returns exactly the first k' of this one.
  /// A point of the set equal to `query` is included. Thread-safe (const).
  void knn(const Eigen::Vector3d& query, std::size_t k, std::vector<std::uint32_t>& indices,
           std::vector<double>& dist_sq) const;

  /// All points with ‖p − query‖ ≤ radius (radius NOT squared here), ascending by squared
  /// distance, ties by index. Thread-safe (const).
  void radius(const Eigen::Vector3d& query, double radius, std::vector<std::uint32_t>& indices,
              std::vector<double>& dist_sq) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// k nearest *other* points of every point, as a flat n × k array (CSR with fixed stride):
/// neighbours of point i are indices[i*k .. i*k+k), ascending by distance, ties by index.
/// When n − 1 < k the graph has stride n − 1. Rows are prefixes of each other across k: the
/// first k' entries of a row of the graph built with k ≥ k' equal that row of the graph built
/// with k' (ties resolved by the lowest index), so one graph can serve several consumers.
/// Rows and their order are decided on double squared distances; `dist_sq` keeps them
/// rounded to float (half the memory of the graph's largest array). Rounding is monotone,
/// so a row's dist_sq is non-decreasing, but equal floats may stand for unequal doubles:
/// decide membership by the indices (or by comparing unequal floats), never by equal ones.
/// Values below ~1e-45 round to 0, above ~3e38 to +inf. Empty when the graph was built
/// with KnnGraphOptions::distances = false.
/// Squared distance between two 3D points exactly as every kNN search here evaluates it
/// (a − b, summed x, y, z from 0, as nanoflann's L2_Simple_Adaptor does): a caller that
/// re-evaluates a graph's distances from the positions gets the very values its rows were
/// decided on, bit for bit.
inline double knn_dist_sq(const double* a, const double* b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  double r = 0.0;
  r += dx * dx;
  r += dy * dy;
  r += dz * dz;
  return r;
}

struct KnnGraph {
  std::size_t k = 0;
  std::vector<std::uint32_t> indices;
  std::vector<float> dist_sq;
  /// The rows in spatial (Morton) order, for cache-friendly passes over the graph; empty
  /// means index order. Only the visiting order of per-row work depends on it.
  std::vector<std::uint32_t> order;
  std::size_t size() const noexcept { return k == 0 ? 0 : indices.size() / k; }
};

struct KnnGraphOptions {
  std::size_t k = 15;  ///< neighbours per point, ≥ 1
  int threads = 0;     ///< 0 = all cores; the result does not depend on it
  /// Search on a uniform grid over the points (fast on surface samples) unless they are too
  /// unevenly spread, else with the kd-tree. false forces the kd-tree (for comparisons);
  /// the graph is identical either way.
  bool use_grid = true;
  /// Store `dist_sq`; false leaves it empty (a consumer that never reads the distances,
  /// as the normal estimation, then saves n·k floats written and faulted in). The indices
  /// are the same either way.
  bool distances = true;
};

/// Computes the kNN graph of the index's own points (self excluded by index; an exact
/// duplicate of a point is a neighbour at distance 0). Parallel over points.
KnnGraph knn_graph(const KnnIndex& index, const KnnGraphOptions& options = {});

}  // namespace tessera
