#include "tessera/neighbors/graph.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <bit>
#include <string>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace {

// The rank of i among the first k entries of row j, k when absent: the definition itself,
// read off the row without a branch per entry (k compares on one or two cache lines). The
// rows being canonical (knn_graph), this equals deciding by distance against row j's k-th
// entry, and needs neither the stored floats nor the points.
inline std::size_t rank_in_row(const std::uint32_t* row, std::size_t k, std::uint32_t i) {
  std::size_t at = k;
  for (std::size_t t = k; t-- > 0;) at = row[t] == i ? t : at;
  return at;
}

// The same rank, four entries per compare (SSE2, the x86-64 baseline): the scalar walk was
// about 40% of the mask's time. Reads the first k rounded up to 4 entries from `row`, so the
// caller checks they lie in the array; k ≤ 64.
inline std::size_t rank_in_row_wide(const std::uint32_t* row, std::size_t k, std::uint32_t i) {
#if defined(__SSE2__)
  const __m128i key = _mm_set1_epi32(static_cast<int>(i));
  std::uint64_t hits = 0;
  for (std::size_t t = 0; t < k; t += 4) {
    const __m128i four = _mm_loadu_si128(reinterpret_cast<const __m128i*>(row + t));
    const auto m = static_cast<unsigned>(_mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(four, key))));
    hits |= std::uint64_t{m} << t;
  }
  if (k < 64) hits &= (std::uint64_t{1} << k) - 1;
  return hits == 0 ? k : static_cast<std::size_t>(std::countr_zero(hits));
#else
  return rank_in_row(row, k, i);
#endif
}

}  // namespace

SymmetricEdgeMask symmetric_edge_mask(const KnnGraph& graph, const SymmetricEdgesOptions& options) {
  SymmetricEdgeMask mask;
  const std::size_t n = graph.size();
  const std::size_t stride = graph.k;
  const std::size_t k = options.k == 0 ? stride : std::min(options.k, stride);
  mask.k = k;
  if (n == 0) return mask;
  const Eigen::Matrix3Xd* pos = options.positions;
  if (pos != nullptr && static_cast<std::size_t>(pos->cols()) != n) {
    throw Error(ErrorCode::kInvalidArgument, "symmetric_edges: " + std::to_string(pos->cols()) + " points for a graph of " +
                                                 std::to_string(n) + " rows");
  }
  const std::uint32_t* indices = graph.indices.data();
  const std::size_t total = graph.indices.size(), k_wide = (k + 3) / 4 * 4;
  const bool wide = k <= 64;
  // Row i emits (i, j) for j > i, and (j, i) for j < i unless row j already lists i. Only
  // row i lists the pair when j < i (that is why it emits), or for j > i when row j does not
  // list i: row j's own look at i (as its lower neighbour) marks the pair as listed twice.
  std::vector<std::uint32_t> position;
  if (options.one_sided && graph.order.size() == n) {
    // A permutation's inverse: disjoint writes, in parallel (a serial pass of ~3 ms at 1M).
    detail::resize_fresh(position, n, options.threads);
    detail::with_threads(options.threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 65536), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t s = r.begin(); s != r.end(); ++s) position[graph.order[s]] = static_cast<std::uint32_t>(s);
      });
    });
  }
  mask.emit.assign((n * k + 63) / 64, 0);
  if (options.one_sided) mask.one_sided.assign(mask.emit.size(), 0);
  // A block of 64·64 rows covers whole words (64·k bits), so blocks never share a word; a
  // mark in an earlier block's row is kept and set after the parallel pass.
  constexpr std::size_t kRows = 64 * 64;
  const std::size_t blocks = (n + kRows - 1) / kRows;
  std::vector<std::vector<std::size_t>> later(options.one_sided ? blocks : 0);
  auto set = [](std::vector<std::uint64_t>& bits, std::size_t bit) { bits[bit >> 6] |= std::uint64_t{1} << (bit & 63); };
  const std::uint32_t* order = graph.order.size() == n ? graph.order.data() : nullptr;
  const std::uint32_t* position_of = position.empty() ? nullptr : position.data();
  const bool one_sided = options.one_sided;
  std::uint64_t* emit = mask.emit.data();
  std::uint64_t* marked = one_sided ? mask.one_sided.data() : nullptr;
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      const std::size_t begin = b * kRows, end = std::min(n, (b + 1) * kRows);
      for (std::size_t s = begin; s < end; ++s) {
        const std::size_t i = order != nullptr ? order[s] : s;
        const auto ii = static_cast<std::uint32_t>(i);
        const std::uint32_t* row_i = indices + i * stride;
        // A row's emit bits gathered in a register (k ≤ 64) and stored once, not per entry.
        std::uint64_t row_bits = 0;
        for (std::size_t t = 0; t < k; ++t) {
          const std::uint32_t j = row_i[t];
          if (j == i) continue;
          if (j < i) {
            const std::size_t row_j = std::size_t{j} * stride;
            const std::size_t at = wide && row_j + k_wide <= total ? rank_in_row_wide(indices + row_j, k, ii)
                                                                    : rank_in_row(indices + row_j, k, ii);
            if (at < k) {
              if (one_sided) {
                const std::size_t pj = position_of == nullptr ? std::size_t{j} : std::size_t{position_of[j]};
                if (pj >= begin && pj < end) {
                  marked[(pj * k + at) >> 6] |= std::uint64_t{1} << ((pj * k + at) & 63);
                } else {
                  later[b].push_back(pj * k + at);
                }
              }
              continue;
            }
          }
          if (wide) {
            row_bits |= std::uint64_t{1} << t;
          } else {
            set(mask.emit, s * k + t);
          }
        }
        if (row_bits != 0) {
          const std::size_t at = s * k;
          emit[at >> 6] |= row_bits << (at & 63);
          if ((at & 63) + k > 64 && (at & 63) != 0) emit[(at >> 6) + 1] |= row_bits >> (64 - (at & 63));
        }
      }
    });
    // Marked = listed by both rows; the rest of the emitted ones are one-sided.
    if (options.one_sided) {
      for (const auto& marks : later) {
        for (const std::size_t bit : marks) set(mask.one_sided, bit);
      }
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mask.emit.size(), 4096), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t w = r.begin(); w != r.end(); ++w) mask.one_sided[w] = mask.emit[w] & ~mask.one_sided[w];
      });
    }
  });
  return mask;
}

UndirectedEdges symmetric_edges(const KnnGraph& graph, const SymmetricEdgesOptions& options) {
  UndirectedEdges edges;
  const std::size_t n = graph.size();
  if (n == 0) return edges;
  const SymmetricEdgeMask mask = symmetric_edge_mask(graph, options);
  const std::size_t k = mask.k, stride = graph.k;
  auto row = [&](std::size_t s) -> std::size_t { return graph.order.size() == n ? graph.order[s] : s; };
  // The set bits in order, counted per block of rows, then written (the arrays are first
  // touched by these parallel passes, not zero-filled).
  constexpr std::size_t kBlock = 4096;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::size_t> offset(blocks + 1, 0);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t count = 0;
      const std::size_t end = std::min(n, (b + 1) * kBlock);
      for (std::size_t s = b * kBlock; s < end; ++s) {
        for (std::size_t t = 0; t < k; ++t) count += mask.test(s * k + t) ? 1 : 0;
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
          if (!mask.test(s * k + t)) continue;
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
