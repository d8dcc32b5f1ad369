#pragma once
// Private: the symmetric candidate graph P_p (§6.7) as the fans and the repair read it.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "tessera/core/uninitialized_allocator.hpp"

namespace tessera::detail {

/// 16-bit rows (CandidateGraph's storage; also the candidate stage's one-sided rows): entry j
/// of row p holds q − p, or an escape whose id is in the row's far list: far[j] for kFarBelow
/// (at the row's start), far[far_count − (len − j)] for kFarAbove (at its end).
struct Row16 {
  static constexpr std::int16_t kFarBelow = std::numeric_limits<std::int16_t>::min();
  static constexpr std::int16_t kFarAbove = std::numeric_limits<std::int16_t>::max();

  /// 16-bit form of candidate q in row p; a far id is appended to far_out.
  static std::int16_t encode(std::uint32_t p, std::uint32_t q, std::vector<std::uint32_t>& far_out) {
    const std::int64_t d = static_cast<std::int64_t>(q) - static_cast<std::int64_t>(p);
    if (d > kFarBelow && d < kFarAbove) return static_cast<std::int16_t>(d);
    far_out.push_back(q);
    return d < 0 ? kFarBelow : kFarAbove;
  }
  static bool escaped(std::int16_t d) { return d == kFarBelow || d == kFarAbove; }

  /// The id at j of row p (len entries, far ids far[0, far_count)).
  static std::uint32_t at(std::uint32_t p, const std::int16_t* row, std::size_t len, std::size_t j, const std::uint32_t* far,
                          std::size_t far_count) {
    const std::int16_t d = row[j];
    if (d == kFarBelow) [[unlikely]] return far[j];
    if (d == kFarAbove) [[unlikely]] return far[far_count - (len - j)];
    return static_cast<std::uint32_t>(static_cast<std::int64_t>(p) + d);
  }

  /// Where b is in row p, or len.
  static std::size_t find(std::uint32_t p, const std::int16_t* row, std::size_t len, std::uint32_t b, const std::uint32_t* far,
                          std::size_t far_count) {
    const std::int64_t d = static_cast<std::int64_t>(b) - static_cast<std::int64_t>(p);
    if (d > kFarBelow && d < kFarAbove) [[likely]] return find_near(row, len, static_cast<std::int16_t>(d));
    return find_far(len, b, d < 0, far, far_count);
  }
  /// Where the entry `want` (not an escape) is in the row, or len.
  static std::size_t find_near(const std::int16_t* row, std::size_t len, std::int16_t want) {
    // Branch-free binary search: the rows are short (a few dozen entries) and the searched
    // vertex is unpredictable, so mispredicted branches were most of the cost.
    if (len == 0) return len;
    const std::int16_t* base = row;
    for (std::size_t n = len; n > 1;) {
      const std::size_t half = n / 2;
      base = base[half] <= want ? base + half : base;
      n -= half;
    }
    return *base == want ? static_cast<std::size_t>(base - row) : len;
  }
  /// Where the escaped id b (below the row's sample or above it) is in the row, or len.
  static std::size_t find_far(std::size_t len, std::uint32_t b, bool below, const std::uint32_t* far, std::size_t far_count) {
    for (std::size_t i = 0; i < far_count; ++i) {
      if (far[i] == b) return below ? i : len - (far_count - i);
    }
    return len;
  }
};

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
  static constexpr std::uint64_t kNotFound = ~std::uint64_t{0};

  std::vector<std::uint64_t> offsets;  ///< n + 1
  std::vector<std::int16_t, UninitializedAllocator<std::int16_t>> deltas;  ///< q − p or an escape
  std::vector<std::uint32_t> far_begin;  ///< n + 1 (empty when there are no rows)
  std::vector<std::uint32_t> far;        ///< ids of the escaped entries

  std::size_t size() const { return offsets.empty() ? 0 : offsets.size() - 1; }
  /// Directed edges (entries of all rows).
  std::size_t entries() const { return deltas.size(); }
  std::size_t row_length(std::uint32_t p) const { return offsets[p + 1] - offsets[p]; }

  /// The id at position s (offsets[p] ≤ s < offsets[p + 1]) of row p.
  std::uint32_t at(std::uint32_t p, std::uint64_t s) const {
    const std::int16_t d = deltas[s];
    if (Row16::escaped(d)) [[unlikely]] {
      const std::uint64_t lo = offsets[p];
      return Row16::at(p, deltas.data() + lo, offsets[p + 1] - lo, s - lo, far.data() + far_begin[p], far_begin[p + 1] - far_begin[p]);
    }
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
    const std::uint64_t lo = offsets[a], len = offsets[a + 1] - lo;
    const std::int64_t d = static_cast<std::int64_t>(b) - static_cast<std::int64_t>(a);
    std::size_t j;
    if (d > Row16::kFarBelow && d < Row16::kFarAbove) [[likely]] {
      j = Row16::find_near(deltas.data() + lo, len, static_cast<std::int16_t>(d));
    } else {
      if (far_begin.empty()) return kNotFound;
      j = Row16::find_far(len, b, d < 0, far.data() + far_begin[a], far_begin[a + 1] - far_begin[a]);
    }
    return j == len ? kNotFound : lo + j;
  }

  /// The graph of the given rows (each sorted, no self entries): for tests and small inputs.
  static CandidateGraph from_rows(std::span<const std::vector<std::uint32_t>> rows) {
    CandidateGraph g;
    g.offsets.assign(1, 0);
    g.far_begin.assign(1, 0);
    for (std::size_t p = 0; p < rows.size(); ++p) {
      for (const std::uint32_t q : rows[p]) g.deltas.push_back(Row16::encode(static_cast<std::uint32_t>(p), q, g.far));
      g.offsets.push_back(g.deltas.size());
      g.far_begin.push_back(static_cast<std::uint32_t>(g.far.size()));
    }
    return g;
  }
};

}  // namespace tessera::detail
