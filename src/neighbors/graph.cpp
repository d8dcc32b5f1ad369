#include "tessera/neighbors/graph.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>

#include "core/parallel.hpp"

namespace tessera {

namespace {

// True when i is among row j's neighbours. Rows are sorted by distance, so the scan stops
// as soon as the distance exceeds d(i, j) (squared distances are exactly symmetric).
bool row_contains(const KnnGraph& graph, std::size_t k, std::size_t j, std::uint32_t i, double d_sq) {
  const std::uint32_t* idx = graph.indices.data() + j * graph.k;
  const double* dist = graph.dist_sq.data() + j * graph.k;
  if (dist[k - 1] < d_sq) return false;
  for (std::size_t t = 0; t < k && dist[t] <= d_sq; ++t) {
    if (idx[t] == i) return true;
  }
  return false;
}

}  // namespace

UndirectedEdges symmetric_edges(const KnnGraph& graph, const SymmetricEdgesOptions& options) {
  UndirectedEdges edges;
  const std::size_t n = graph.size();
  const std::size_t stride = graph.k;
  const std::size_t k = options.k == 0 ? stride : std::min(options.k, stride);
  if (n == 0) return edges;
  // Row i emits (i, j) for j > i, and (j, i) for j < i unless row j already lists i.
  auto emits = [&](std::size_t i, std::size_t t) {
    const std::uint32_t j = graph.indices[i * stride + t];
    if (j == i) return false;
    if (j > i) return true;
    return !row_contains(graph, k, j, static_cast<std::uint32_t>(i), graph.dist_sq[i * stride + t]);
  };
  // Rows are visited in the graph's spatial order when it has one (cache-friendly).
  auto row = [&](std::size_t s) -> std::size_t { return graph.order.size() == n ? graph.order[s] : s; };
  constexpr std::size_t kBlock = 4096;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::size_t> offset(blocks + 1, 0);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t count = 0;
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t s = b * kBlock; s < end; ++s) {
        const std::size_t i = row(s);
        for (std::size_t t = 0; t < k; ++t) count += emits(i, t) ? 1 : 0;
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
          if (!emits(i, t)) continue;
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
