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
  /// The points the graph was built on (3 × n, nullable); only checked against the graph's
  /// row count. Membership is read off the rows themselves (the rows are canonical), so
  /// neither these nor `graph.dist_sq` are needed and the edges are the same either way.
  const Eigen::Matrix3Xd* positions = nullptr;
  /// symmetric_edge_mask() only: also fill SymmetricEdgeMask::one_sided.
  bool one_sided = false;
};

/// The same symmetrised edge set without materialising it: which entries of the kNN rows
/// emit an edge. Bit s·k + t of `emit` is set when row(s) — graph.order[s] when the graph has
/// an order, else s — emits its t-th neighbour (t < k), i.e. when symmetric_edges() lists the
/// pair {row(s), neighbour}; symmetric_edges() lists exactly the set bits, ascending. So every
/// unordered pair appears once, and a consumer can walk the edges through the rows (fixed
/// stride, no index arrays) in symmetric_edges()' order. 2 bytes per point at k = 15.
struct SymmetricEdgeMask {
  std::size_t k = 0;                 ///< the row prefix used (options.k resolved)
  std::vector<std::uint64_t> emit;   ///< ⌈n·k / 64⌉ words
  /// With SymmetricEdgesOptions::one_sided (else empty): bit s·k + t is set when the row
  /// emits that edge and the neighbour's own row does not list row(s), i.e. the pair is one
  /// only row(s) knows about (a consumer walking the rows cannot see it from the other end).
  std::vector<std::uint64_t> one_sided;
  bool test(std::size_t bit) const noexcept { return (emit[bit >> 6] >> (bit & 63)) & 1u; }
};

/// The mask of symmetric_edges(graph, options); same contract, same errors.
SymmetricEdgeMask symmetric_edge_mask(const KnnGraph& graph, const SymmetricEdgesOptions& options = {});

/// The symmetrised edge set of `graph`, which must come from knn_graph(): membership of i
/// in row j means i is among row j's first k entries. Self loops are dropped. Throws Error(kInvalidArgument) when `options.positions` is given
/// with a column count other than the graph's row count.
UndirectedEdges symmetric_edges(const KnnGraph& graph, const SymmetricEdgesOptions& options = {});

}  // namespace tessera
