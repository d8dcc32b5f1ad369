#pragma once
// Graphs derived from a kNN graph: the symmetrised (undirected) edge set used by normal
// orientation (DESIGN.md §1) and anything else that needs "i and j are neighbours when
// either lists the other".

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <utility>
#include <vector>

#include "tessera/core/uninitialized_allocator.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

/// Point indices in an array that is filled in parallel after it is sized.
using IndexArray = std::vector<std::uint32_t, UninitializedAllocator<std::uint32_t>>;

/// Undirected edges as two parallel arrays: edge e joins u[e] < v[e]. Every unordered pair
/// {i, j} with j ∈ N(i) or i ∈ N(j) appears exactly once. Order: by the row that emits it
/// (the smaller index when j ∈ N(i) for i < j, else the larger one), rows taken in
/// graph.order when present (else index order), then by neighbour rank in that row —
/// deterministic and independent of the thread count.
struct UndirectedEdges {
  IndexArray u;
  IndexArray v;
  std::size_t size() const noexcept { return u.size(); }
};

struct SymmetricEdgesOptions {
  int threads = 0;  ///< 0 = all cores; the result does not depend on it
  /// Use only the first k entries of each row (the graph of the k nearest, KnnGraph's prefix
  /// property); 0 or ≥ graph.k uses all of them.
  std::size_t k = 0;
  /// The points the graph was built on (3 × n, nullable). When given, membership is decided
  /// on squared distances re-evaluated from them with knn_dist_sq() (the doubles the rows
  /// were decided on), so `graph.dist_sq` is not read and may be empty; the edges are the
  /// same either way.
  const Eigen::Matrix3Xd* positions = nullptr;
};

/// The symmetrised edge set of `graph`, which must come from knn_graph(): membership of i
/// in row j is decided from row j's k-th entry by the canonical (distance, index) rule.
/// Self loops are dropped. Throws Error(kInvalidArgument) when `options.positions` is given
/// with a column count other than the graph's row count.
UndirectedEdges symmetric_edges(const KnnGraph& graph, const SymmetricEdgesOptions& options = {});

}  // namespace tessera
