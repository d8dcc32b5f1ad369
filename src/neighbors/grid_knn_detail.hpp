#pragma once
// Private: the all-points kNN graph on a uniform grid (knn_graph's fast path). Surface
// samples fill a thin shell of a 3D grid evenly, so the k nearest of a point lie in a
// handful of grid rows next to it, each a contiguous run of the cell-sorted points; that
// beats a kd-tree descent per query. The result is exactly the kd-tree's (same squared
// distances bit for bit, same canonical tie rule), which tests check.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "tessera/neighbors/knn_index.hpp"

namespace tessera::detail {

/// v.resize(n) of an empty vector, first asking the kernel to back the new block with huge
/// pages where it is large: the kNN graph's arrays are hundreds of MB at 1M points, and
/// faulting them in 4 KiB pages cost more than the zeroing itself. Only a hint (Linux,
/// transparent huge pages in madvise mode); the contents are the same either way.
template <class T>
void resize_fresh(std::vector<T>& v, std::size_t n) {
  v.reserve(n);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  const std::size_t bytes = n * sizeof(T);
  if (bytes >= 2 * kHuge) {
    const auto at = reinterpret_cast<std::uintptr_t>(v.data());
    const std::uintptr_t begin = (at + kHuge - 1) & ~(kHuge - 1), end = (at + bytes) & ~(kHuge - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
#endif
  v.resize(n);
}

/// Fills graph.indices / graph.dist_sq (n × k, k ≤ n − 1 already clamped by the caller;
/// dist_sq may be left empty, it is then not written)
/// with the k nearest other points of every point: ascending by squared distance
/// ((q−p)x² + (q−p)y²) + (q−p)z², ties by the lower index, self excluded by index.
/// Returns false, leaving the graph untouched, when the points are too unevenly spread
/// for one grid (far outliers, most points coincident); the caller then uses the kd-tree.
/// With `label` (n entries, a permutation), row i is stored at label[i] and its entries as
/// label[j]: the same graph relabelled (ties are still decided by the original indices).
bool grid_knn_graph(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, std::size_t k,
                    int threads, KnnGraph& graph, const std::uint32_t* label = nullptr);

/// knn_graph(index, options) with point i renamed rank[i] (`rank` a permutation of the
/// index's points): row rank[i] lists rank[j] for the j of row i, in the same order (ties
/// still decided by the original indices), and `order` is left empty. With rank the inverse
/// of index.spatial_order() this is the graph of the spatially sorted copy, for stages that
/// work there and map their results back bit-identically.
KnnGraph knn_graph_relabelled(const KnnIndex& index, const std::vector<std::uint32_t>& rank,
                              const KnnGraphOptions& options);

/// The same from the points and their spatial order (tessera::spatial_order(points)), with
/// no KnnIndex unless the grid declines them: a stage that only wants the graph then skips
/// the index's two copies of the points. `index` (nullable) is an index over `points` to
/// use on that kd-tree path. Same graph as the overload above.
KnnGraph knn_graph_relabelled(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& order,
                              const std::vector<std::uint32_t>& rank, const KnnGraphOptions& options,
                              const KnnIndex* index = nullptr);

}  // namespace tessera::detail
