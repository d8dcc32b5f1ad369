#include "tessera/neighbors/graph.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <string>

#include "core/parallel.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace {

// True when i is among the first k entries of row j. Rows are the k smallest of all other
// points by (squared distance, index) (knn_graph's canonical rule, and squared distances
// are exactly symmetric), so one comparison with row j's k-th entry usually decides it.
// The stored distances are rounded to float, which keeps strict order (rounding is
// monotone) but may merge unequal doubles: an equal float asks the row itself.
inline bool row_contains(const KnnGraph& graph, std::size_t k, std::size_t j, std::uint32_t i, float d_sq) {
  const std::size_t last = j * graph.k + k - 1;
  const float dk = graph.dist_sq[last];
  if (d_sq != dk) return d_sq < dk;
  const std::uint32_t* row = graph.indices.data() + j * graph.k;
  return std::find(row, row + k, i) != row + k;
}

// The same test on the exact doubles, re-evaluated from the points (`kth_sq[j]` = row j's
// k-th squared distance): only an exact tie asks the row.
inline bool row_contains_exact(const KnnGraph& graph, std::size_t k, std::size_t j, std::uint32_t i, double d_sq,
                               const std::vector<double>& kth_sq) {
  if (d_sq != kth_sq[j]) return d_sq < kth_sq[j];
  const std::uint32_t* row = graph.indices.data() + j * graph.k;
  return std::find(row, row + k, i) != row + k;
}

}  // namespace

UndirectedEdges symmetric_edges(const KnnGraph& graph, const SymmetricEdgesOptions& options) {
  UndirectedEdges edges;
  const std::size_t n = graph.size();
  const std::size_t stride = graph.k;
  const std::size_t k = options.k == 0 ? stride : std::min(options.k, stride);
  if (n == 0) return edges;
  const Eigen::Matrix3Xd* pos = options.positions;
  if (pos != nullptr && static_cast<std::size_t>(pos->cols()) != n) {
    throw Error(ErrorCode::kInvalidArgument, "symmetric_edges: " + std::to_string(pos->cols()) + " points for a graph of " +
                                                 std::to_string(n) + " rows");
  }
  // Each row's k-th squared distance, re-evaluated once (the stored floats are not read).
  std::vector<double> kth_sq;
  if (pos != nullptr && k > 0) {
    kth_sq.resize(n);
    detail::with_threads(options.threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t j = r.begin(); j != r.end(); ++j) {
          kth_sq[j] = knn_dist_sq(pos->col(static_cast<Eigen::Index>(j)).data(), pos->col(graph.indices[j * stride + k - 1]).data());
        }
      });
    });
  }
  // Row i emits (i, j) for j > i, and (j, i) for j < i unless row j already lists i.
  auto emits = [&](std::size_t i, std::size_t t) {
    const std::uint32_t j = graph.indices[i * stride + t];
    if (j == i) return false;
    if (j > i) return true;
    if (pos != nullptr) {
      const double d_sq = knn_dist_sq(pos->col(static_cast<Eigen::Index>(i)).data(), pos->col(j).data());
      return !row_contains_exact(graph, k, j, static_cast<std::uint32_t>(i), d_sq, kth_sq);
    }
    return !row_contains(graph, k, j, static_cast<std::uint32_t>(i), graph.dist_sq[i * stride + t]);
  };
  // Rows are visited in the graph's spatial order when it has one (cache-friendly).
  auto row = [&](std::size_t s) -> std::size_t { return graph.order.size() == n ? graph.order[s] : s; };
  constexpr std::size_t kBlock = 4096;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::size_t> offset(blocks + 1, 0);
  // Pass 1 decides every (row, rank) once and keeps the verdict; pass 2 only compacts (the
  // arrays are first touched by these parallel passes, not zero-filled).
  std::vector<std::uint8_t, UninitializedAllocator<std::uint8_t>> emit(n * k);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t count = 0;
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t s = b * kBlock; s < end; ++s) {
        const std::size_t i = row(s);
        for (std::size_t t = 0; t < k; ++t) {
          const bool e = emits(i, t);
          emit[s * k + t] = e ? 1 : 0;
          count += e ? 1 : 0;
        }
      }
      offset[b + 1] = count;
    });
    for (std::size_t b = 0; b < blocks; ++b) offset[b + 1] += offset[b];
    edges.u.resize(offset[blocks]);
    edges.v.resize(offset[blocks]);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t out = offset[b];
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t s = b * kBlock; s < end; ++s) {
        const std::size_t i = row(s);
        for (std::size_t t = 0; t < k; ++t) {
          if (!emit[s * k + t]) continue;
          const std::uint32_t j = graph.indices[i * stride + t];
          const auto ii = static_cast<std::uint32_t>(i);
          edges.u[out] = std::min(ii, j);
          edges.v[out] = std::max(ii, j);
          ++out;
        }
      }
    });
  });
  return edges;
}

}  // namespace tessera
