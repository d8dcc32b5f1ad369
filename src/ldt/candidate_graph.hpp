#pragma once
// Private: the symmetric candidate graph P_p (§6.7) as the fans and the repair read it.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "tessera/core/uninitialized_allocator.hpp"

namespace tessera::detail {

/// Symmetric candidate graph in CSR form; every row sorted by index. All mesh edges the
/// repair may create are edges of this graph.
///
/// Stored in 16 bits per entry: entry s of row p holds q − p. The samples are spatially
/// sorted, so ~99% of candidates lie within ±32k places of their sample (1M uniform torus:
/// 253k of 23.1M entries farther; bunny_scans_aligned 109k of 10.5M); the others hold an
/// escape (kFarBelow for q < p − 32767, kFarAbove for q > p + 32766) and their ids are in
/// `far`, row p's at far[far_begin[p], far_begin[p + 1]) in row order: the escapes below at
/// the row's start, those above at its end. The escapes keep every row ascending as int16,
/// so a row is binary-searched as it is, and an entry keeps its position (the repair's slots
/// are numbered by position). As 32-bit ids the graph was the largest block under the repair
/// (42 of its 128 MB on bunny_scans_aligned).
struct CandidateGraph {
  static constexpr std::int16_t kFarBelow = std::numeric_limits<std::int16_t>::min();
  static constexpr std::int16_t kFarAbove = std::numeric_limits<std::int16_t>::max();
  static constexpr std::uint64_t kNotFound = ~std::uint64_t{0};

  std::vector<std::uint64_t> offsets;  ///< n + 1
  std::vector<std::int16_t, UninitializedAllocator<std::int16_t>> deltas;  ///< q − p or an escape
  std::vector<std::uint32_t> far_begin;  ///< n + 1 (empty when there are no rows)
  std::vector<std::uint32_t> far;        ///< ids of the escaped entries

  std::size_t size() const { return offsets.empty() ? 0 : offsets.size() - 1; }
  /// Directed edges (entries of all rows).
  std::size_t entries() const { return deltas.size(); }
  std::size_t row_length(std::uint32_t p) const { return offsets[p + 1] - offsets[p]; }

  /// 16-bit form of candidate q in row p; far ids are appended to far_out.
  static std::int16_t encode(std::uint32_t p, std::uint32_t q, std::vector<std::uint32_t>& far_out) {
    const std::int64_t d = static_cast<std::int64_t>(q) - static_cast<std::int64_t>(p);
    if (d > kFarBelow && d < kFarAbove) return static_cast<std::int16_t>(d);
    far_out.push_back(q);
    return d < 0 ? kFarBelow : kFarAbove;
  }

  /// The id at position s (offsets[p] ≤ s < offsets[p + 1]) of row p.
  std::uint32_t at(std::uint32_t p, std::uint64_t s) const {
    const std::int16_t d = deltas[s];
    if (d == kFarBelow) [[unlikely]] return far[far_begin[p] + (s - offsets[p])];
    if (d == kFarAbove) [[unlikely]] return far[far_begin[p + 1] - (offsets[p + 1] - s)];
    return static_cast<std::uint32_t>(static_cast<std::int64_t>(p) + d);
  }

  /// Row p as ids, written to out (row_length(p) entries).
  void row(std::uint32_t p, std::uint32_t* out) const {
    for (std::uint64_t s = offsets[p]; s < offsets[p + 1]; ++s) *out++ = at(p, s);
  }
  std::vector<std::uint32_t> row(std::uint32_t p) const {
    std::vector<std::uint32_t> out(row_length(p));
    row(p, out.data());
    return out;
  }

  /// The position of b in a's row, or kNotFound.
  std::uint64_t find(std::uint32_t a, std::uint32_t b) const {
    const std::uint64_t lo = offsets[a], hi = offsets[a + 1];
    const std::int64_t d = static_cast<std::int64_t>(b) - static_cast<std::int64_t>(a);
    if (d > kFarBelow && d < kFarAbove) [[likely]] {
      // Branch-free binary search: the rows are short (a few dozen entries) and the searched
      // vertex is unpredictable, so mispredicted branches were most of the cost.
      std::uint64_t len = hi - lo;
      if (len == 0) return kNotFound;
      const std::int16_t want = static_cast<std::int16_t>(d);
      const std::int16_t* base = deltas.data() + lo;
      while (len > 1) {
        const std::uint64_t half = len / 2;
        base = base[half] <= want ? base + half : base;
        len -= half;
      }
      return *base == want ? static_cast<std::uint64_t>(base - deltas.data()) : kNotFound;
    }
    if (far_begin.empty()) return kNotFound;
    const std::uint32_t fb = far_begin[a], fe = far_begin[a + 1];
    for (std::uint32_t i = fb; i < fe; ++i) {
      if (far[i] == b) return d < 0 ? lo + (i - fb) : hi - (fe - i);
    }
    return kNotFound;
  }

  /// The graph of the given rows (each sorted, no self entries): for tests and small inputs.
  static CandidateGraph from_rows(std::span<const std::vector<std::uint32_t>> rows) {
    CandidateGraph g;
    g.offsets.assign(1, 0);
    g.far_begin.assign(1, 0);
    for (std::size_t p = 0; p < rows.size(); ++p) {
      for (const std::uint32_t q : rows[p]) g.deltas.push_back(encode(static_cast<std::uint32_t>(p), q, g.far));
      g.offsets.push_back(g.deltas.size());
      g.far_begin.push_back(static_cast<std::uint32_t>(g.far.size()));
    }
    return g;
  }
};

}  // namespace tessera::detail
