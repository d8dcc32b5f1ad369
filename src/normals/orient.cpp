// Normal orientation (DESIGN.md §1; Hoppe, DeRose, Duchamp, McDonald, Stuetzle 1992, §3.3):
// propagate a sign along a minimum spanning tree of the symmetrised kNN graph, one root per
// connected component, then turn each component outward by a global vote.
//
// Memory: the symmetrised graph is never materialised. Its edges are the kNN rows' entries
// that symmetric_edge_mask() marks (2 bytes per point at k = 15), named by their slot (row
// position << rank bits | rank), which orders them exactly as symmetric_edges() lists them;
// weights are re-evaluated from the points where needed. Only the spanning forest's arcs
// between blocks of rows and the few left uncertain within them (8-byte keys; a block's own
// edges are held only while it is scanned) and per-point arrays are stored.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <mutex>
#include <optional>
#include <string>

#include "core/concurrent_sets.hpp"
#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/graph.hpp"

namespace tessera {

namespace {

using detail::ConcurrentSets;

constexpr std::uint64_t kNoKey = std::numeric_limits<std::uint64_t>::max();
constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
// Per-edge float weight bits (non-negative floats order like their bits, and their top bit
// is clear); all ones marks an edge left out of the spanning tree (spanning_forest_signs).
constexpr std::uint32_t kNoWeight = std::numeric_limits<std::uint32_t>::max();
// A Kruskal key: the 31 weight bits above a 33-bit edge slot. Slots increase in the order
// symmetric_edges() lists the edges, so (weight, slot) is the same strict order as the
// (weight, edge index) of an edge list.
constexpr int kSlotBits = 33;
constexpr std::uint64_t kSlotMask = (std::uint64_t{1} << kSlotBits) - 1;
inline std::uint64_t make_key(std::uint32_t weight_bits, std::uint64_t slot) {
  return std::uint64_t{weight_bits} << kSlotBits | slot;
}

using Bits = std::vector<std::uint64_t>;
inline bool test_bit(const Bits& bits, std::size_t i) { return (bits[i >> 6] >> (i & 63)) & 1u; }
inline void set_bit(Bits& bits, std::size_t i) { bits[i >> 6] |= std::uint64_t{1} << (i & 63); }
inline void set_bit_atomic(Bits& bits, std::size_t i) {
  std::atomic_ref<std::uint64_t>(bits[i >> 6]).fetch_or(std::uint64_t{1} << (i & 63), std::memory_order_relaxed);
}

// Union–find with path halving and union by size; merges are applied in a fixed order by
// the caller, so the resulting forest is deterministic.
class DisjointSets {
 public:
  explicit DisjointSets(std::size_t n) : parent_(n), size_(n, 1) { std::iota(parent_.begin(), parent_.end(), 0u); }
  /// Sets given as each point's representative (label[r] == r for a representative).
  explicit DisjointSets(const std::vector<std::uint32_t>& label) : parent_(label), size_(label.size(), 0) {
    for (const std::uint32_t r : label) ++size_[r];
  }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  bool unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    if (size_[a] < size_[b] || (size_[a] == size_[b] && a > b)) std::swap(a, b);
    parent_[b] = a;
    size_[a] += size_[b];
    return true;
  }
  std::uint32_t size_of(std::uint32_t x) { return size_[find(x)]; }

 private:
  std::vector<std::uint32_t> parent_;
  std::vector<std::uint32_t> size_;
};

// |n_i·ê|·|n_j·ê|: near 1 when the edge runs along both normals (two facing sheets),
// near 0 when it lies in both tangent planes (a walk along one surface).
double normal_alignment(const Eigen::Vector3d& pi, const Eigen::Vector3d& pj, const Eigen::Vector3d& ni,
                        const Eigen::Vector3d& nj) {
  const Eigen::Vector3d e = pj - pi;
  const double len_sq = e.squaredNorm();
  if (!(len_sq > 0.0)) return 0.0;
  return std::abs(ni.dot(e)) * std::abs(nj.dot(e)) / len_sq;
}

// 1 when the propagated sign flips across (a, b), 0 when it is kept; `zero` set when the
// normals are exactly perpendicular (or the product is not a number).
inline std::uint8_t flips_across(const Eigen::Matrix3Xd& normals, std::uint32_t a, std::uint32_t b, bool& zero) {
  const Eigen::Vector3d na = normals.col(static_cast<Eigen::Index>(a));
  const double d = na.dot(normals.col(static_cast<Eigen::Index>(b)));
  zero = !(d < 0.0) && !(d > 0.0);
  return d < 0.0 ? 1 : 0;
}

// The edges of the symmetrised kNN graph read off the rows (see the file comment): row
// position s holds point row(s); its rank-t entry is an edge when the mask says so, and
// `kept` (alignment ≤ max_normal_alignment) says whether it may enter the spanning tree.
// Slot s << shift | t names the edge; bit s·k + t indexes per-edge bit arrays.
class GraphEdges {
 public:
  GraphEdges(const KnnGraph& graph, std::size_t k, const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
             double max_alignment, int threads)
      : graph_(graph), pos_(positions), normals_(normals), n_(graph.size()), k_(k), stride_(graph.k), threads_(threads),
        max_alignment_(max_alignment) {
    shift_ = k_ <= 1 ? 0 : std::bit_width(k_ - 1);
    if (n_ > 0 && ((std::uint64_t{n_ - 1} << shift_) | (k_ == 0 ? 0 : k_ - 1)) > kSlotMask) {
      throw Error(ErrorCode::kInvalidArgument, "orient_normals: " + std::to_string(n_) + " points × k = " + std::to_string(k_) +
                                                   " exceed the orientation's edge slots");
    }
    if (graph.order.size() == n_ && !detail::is_identity(graph.order)) {
      order_ = &graph.order;
      position_ = detail::inverse_permutation(graph.order, threads);
    }
    mask_ = symmetric_edge_mask(graph, {.threads = threads, .k = k_, .positions = &positions, .one_sided = true});
    kept_.assign(mask_.emit.size(), 0);  // filled by kept_scan
  }

  bool is_kept(std::size_t bit) const noexcept { return test_bit(kept_, bit); }
  std::uint32_t row(std::size_t s) const noexcept { return order_ ? (*order_)[s] : static_cast<std::uint32_t>(s); }
  std::size_t position(std::uint32_t i) const noexcept { return position_.empty() ? i : position_[i]; }
  std::uint32_t neighbour(std::uint32_t i, std::size_t t) const noexcept { return graph_.indices[i * stride_ + t]; }

  // Spanning-forest source interface (see boruvka): units are row positions.
  std::size_t units() const noexcept { return n_; }
  std::size_t bit_count() const noexcept { return n_ * k_; }
  std::size_t bit_of(std::uint64_t slot) const noexcept {
    return static_cast<std::size_t>(slot >> shift_) * k_ + static_cast<std::size_t>(slot & ((std::uint64_t{1} << shift_) - 1));
  }
  void endpoints(std::uint64_t slot, std::uint32_t& u, std::uint32_t& v) const noexcept {
    const std::uint32_t i = row(static_cast<std::size_t>(slot >> shift_));
    const std::uint32_t j = neighbour(i, static_cast<std::size_t>(slot & ((std::uint64_t{1} << shift_) - 1)));
    u = std::min(i, j);
    v = std::max(i, j);
  }
  // Kruskal weight bits of edge (u, v), u < v: Hoppe's 1 − |n_u·n_v| plus the alignment
  // penalty, so that walks along a sheet are preferred to hops between sheets.
  std::uint32_t weight_bits(std::uint32_t u, std::uint32_t v) const {
    const Eigen::Vector3d nu = normals_.col(u), nv = normals_.col(v);
    const double align = normal_alignment(pos_.col(u), pos_.col(v), nu, nv);
    const double w = std::max(0.0, 1.0 - std::abs(nu.dot(nv)) + align);
    return std::bit_cast<std::uint32_t>(static_cast<float>(w));
  }
  /// Decides which edges of row positions [s0, s1) whose neighbour j passes take(j) (tested
  /// before the edge is evaluated) are kept, writes their kept bits (whole words per call: s0
  /// a multiple of 64) and calls f(key, u, v) for the kept ones, in slot order, evaluating
  /// each edge once.
  template <class Take, class F>
  void kept_scan(std::size_t s0, std::size_t s1, Take&& take, F&& f) const {
    for_set_bits(mask_.emit, s0, s1, [&](std::size_t s, std::uint32_t i, std::size_t t, std::size_t bit) {
      const std::uint32_t j = neighbour(i, t);
      if (!take(j)) return;
      const std::uint32_t u = std::min(i, j), v = std::max(i, j);
      const Eigen::Vector3d nu = normals_.col(u), nv = normals_.col(v);
      const double align = normal_alignment(pos_.col(u), pos_.col(v), nu, nv);
      if (!(align <= max_alignment_)) return;
      set_bit(kept_, bit);
      const double w = std::max(0.0, 1.0 - std::abs(nu.dot(nv)) + align);
      f(make_key(std::bit_cast<std::uint32_t>(static_cast<float>(w)), std::uint64_t{s} << shift_ | t), u, v);
    });
  }
  /// Calls f(slot, u, v, bit) for the edges (only the kept ones with `kept_only`) of row
  /// positions [s0, s1), in slot order; u < v.
  template <class F>
  void for_edges(std::size_t s0, std::size_t s1, bool kept_only, F&& f) const {
    for_set_bits(kept_only ? kept_ : mask_.emit, s0, s1, [&](std::size_t s, std::uint32_t i, std::size_t t, std::size_t bit) {
      const std::uint32_t j = neighbour(i, t);
      f(std::uint64_t{s} << shift_ | t, std::min(i, j), std::max(i, j), bit);
    });
  }
  /// f(s, row(s), t, bit) for the set bits of rows [s0, s1), in order. A row's k bits are
  /// taken as one word and walked by their lowest set bit (no branch per entry).
  template <class F>
  void for_set_bits(const Bits& bits, std::size_t s0, std::size_t s1, F&& f) const {
    const std::uint64_t* w = bits.data();
    const std::size_t k = k_;
    for (std::size_t s = s0; s < s1; ++s) {
      const std::uint32_t i = row(s);
      const std::size_t base = s * k;
      for (std::size_t t0 = 0; t0 < k; t0 += 64) {
        const std::size_t len = std::min<std::size_t>(64, k - t0), at = base + t0;
        std::uint64_t word = w[at >> 6] >> (at & 63);
        if ((at & 63) + len > 64) word |= w[(at >> 6) + 1] << (64 - (at & 63));
        if (len < 64) word &= (std::uint64_t{1} << len) - 1;
        while (word != 0) {
          const auto t = t0 + static_cast<std::size_t>(std::countr_zero(word));
          word &= word - 1;
          f(s, i, t, base + t);
        }
      }
    }
  }
  /// body(s0, s1) over all row positions by blocks of 64·64 rows, in parallel.
  template <class Body>
  void for_blocks(Body&& body) const {
    constexpr std::size_t kRows = 64 * 64;
    detail::with_threads(threads_, [&] {
      tbb::parallel_for(std::size_t{0}, (n_ + kRows - 1) / kRows, [&](std::size_t b) { body(b * kRows, std::min(n_, (b + 1) * kRows)); });
    });
  }
  std::size_t block_count() const noexcept { return (n_ + 64 * 64 - 1) / (64 * 64); }
  /// body(b, s0, s1) for block b of for_blocks, in parallel.
  template <class Body>
  void for_blocks_indexed(Body&& body) const {
    constexpr std::size_t kRows = 64 * 64;
    detail::with_threads(threads_, [&] {
      tbb::parallel_for(std::size_t{0}, block_count(), [&](std::size_t b) { body(b, b * kRows, std::min(n_, (b + 1) * kRows)); });
    });
  }
  /// Sum of reduce(s0, s1) over the blocks of for_blocks.
  template <class Reduce>
  std::size_t count_blocks(Reduce&& reduce) const {
    constexpr std::size_t kRows = 64 * 64;
    std::size_t total = 0;
    detail::with_threads(threads_, [&] {
      total = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, (n_ + kRows - 1) / kRows, 1), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t b = r.begin(); b != r.end(); ++b) acc += reduce(b * kRows, std::min(n_, (b + 1) * kRows));
            return acc;
          },
          std::plus<>());
    });
    return total;
  }

  /// The edges {i, j} that only row j lists (i ∉ its own row's first k): the one direction a
  /// point cannot find from its own row. CSR over i; call before for_each_incidence.
  void build_reverse() {
    rev_offset_.assign(n_ + 1, 0);
    auto each = [&](auto&& body) {
      for_blocks([&](std::size_t s0, std::size_t s1) {
        for_set_bits(mask_.one_sided, s0, s1, [&](std::size_t, std::uint32_t i, std::size_t t, std::size_t) { body(i, neighbour(i, t)); });
      });
    };
    each([&](std::uint32_t, std::uint32_t j) { std::atomic_ref<std::uint32_t>(rev_offset_[j + 1]).fetch_add(1, std::memory_order_relaxed); });
    for (std::size_t i = 0; i < n_; ++i) rev_offset_[i + 1] += rev_offset_[i];
    rev_.resize(rev_offset_[n_]);
    std::vector<std::uint32_t> fill(rev_offset_.begin(), rev_offset_.end() - 1);
    // Entries of a list land in any order: for_each_incidence orders them by row itself.
    each([&](std::uint32_t i, std::uint32_t j) {
      rev_[std::atomic_ref<std::uint32_t>(fill[j]).fetch_add(1, std::memory_order_relaxed)] = i;
    });
  }
  void drop_reverse() {
    std::vector<std::uint32_t>().swap(rev_offset_);
    IndexArray().swap(rev_);
    Bits().swap(mask_.one_sided);
  }
  /// Calls f(order, j) for every edge {i, j}, where `order` sorts the edges of i as
  /// symmetric_edges() lists them (ascending; equal only for one edge).
  template <class F>
  void for_each_incidence(std::uint32_t i, F&& f) const {
    const std::size_t s = position(i);
    for (std::size_t t = 0; t < k_; ++t) {
      const std::uint32_t j = neighbour(i, t);
      if (j == i) continue;
      // Not emitted here: row j lists i and emits the pair (symmetric_edges' rule).
      if (test_bit(mask_.emit, s * k_ + t)) {
        f(std::uint64_t{s} << shift_ | t, j);
      } else {
        f(std::uint64_t{position(j)} << shift_, j);
      }
    }
    for (std::uint32_t a = rev_offset_[i]; a < rev_offset_[i + 1]; ++a) f(std::uint64_t{position(rev_[a])} << shift_, rev_[a]);
  }

 private:
  const KnnGraph& graph_;
  const Eigen::Matrix3Xd& pos_;
  const Eigen::Matrix3Xd& normals_;
  std::size_t n_, k_, stride_;
  int threads_;
  double max_alignment_;
  int shift_ = 0;
  const std::vector<std::uint32_t>* order_ = nullptr;
  std::vector<std::uint32_t> position_;
  SymmetricEdgeMask mask_;
  mutable Bits kept_;
  std::vector<std::uint32_t> rev_offset_;
  IndexArray rev_;
};

// An explicit edge list with given keys (spanning_forest_signs): units are edges, a slot
// is the edge index.
class EdgeListSource {
 public:
  EdgeListSource(const UndirectedEdges& edges, const std::vector<std::uint32_t>& weight) : edges_(edges), weight_(weight) {}
  std::size_t units() const noexcept { return edges_.size(); }
  static constexpr std::size_t block_units() { return 1 << 14; }
  std::size_t bit_count() const noexcept { return edges_.size(); }
  std::size_t bit_of(std::uint64_t slot) const noexcept { return static_cast<std::size_t>(slot); }
  void endpoints(std::uint64_t slot, std::uint32_t& u, std::uint32_t& v) const noexcept {
    u = edges_.u[static_cast<std::size_t>(slot)];
    v = edges_.v[static_cast<std::size_t>(slot)];
  }
  template <class F>
  void first_scan(std::size_t e0, std::size_t e1, bool, F&& f) const {
    scan(e0, e1, [](std::uint32_t, std::uint32_t) { return true; }, f);
  }
  template <class Pred, class F>
  void scan(std::size_t e0, std::size_t e1, Pred&& pred, F&& f) const {
    for (std::size_t e = e0; e < e1; ++e) {
      if (weight_[e] != kNoWeight && pred(edges_.u[e], edges_.v[e])) f(make_key(weight_[e], e), edges_.u[e], edges_.v[e]);
    }
  }

 private:
  const UndirectedEdges& edges_;
  const std::vector<std::uint32_t>& weight_;
};

// The spanning forest grown so far, with Hoppe's sign propagation folded in: comp[i] is
// the root of i's tree and parity[i] = 1 when propagation along the tree gives i the sign
// opposite to its root's. Propagation across an edge keeps the sign when n_u·n_v > 0 and
// flips it when < 0, a relation symmetric in u, v, so the signs do not depend on which end
// is nearer the root; exactly perpendicular normals (n_u·n_v = 0) make the child +1 whatever
// its parent, which is not a parity: `zero_dot` then asks for the tree walk instead.
struct SpanningForest {
  std::vector<std::uint32_t> comp;
  std::vector<std::uint8_t> parity;
  Bits in_tree;  // per edge bit (the source's bit_of)
  std::size_t tree_edges = 0;
  bool zero_dot = false;
};

constexpr std::uint32_t kParityBit = 1u << 31;  // n < 2^31 (checked by the caller)
constexpr std::uint32_t kIndexMask = kParityBit - 1;

// The state of the forest while it grows: word[i] = r | parity << 31, r a root of i's tree
// (as of some round) and parity i's sign relative to r's; up[r] = the same for a root r once
// it is hooked (r's own index while a root). Following up from word[i] gives i's current
// root and parity; a point's word is refreshed whenever an arc through it is looked at.
struct GrowingForest {
  std::vector<std::uint32_t> word, up;
  std::vector<std::uint64_t> best;  // per root: the lightest arc's key (kNoKey: none)
  Bits in_tree;
  std::size_t tree_edges = 0;
  bool zero_dot = false;
  /// n points, each its own tree (parity 0), over a source of `edge_bits` kept-edge bits.
  GrowingForest(std::size_t n, std::size_t edge_bits) : word(n), best(n, kNoKey), in_tree((edge_bits + 63) / 64, 0) {
    std::iota(word.begin(), word.end(), 0u);
    up = word;
  }
  // The lightest arc of every tree: an atomic minimum, so independent of the order.
  void offer(std::uint32_t c, std::uint64_t key) {
    std::atomic_ref<std::uint64_t> slot(best[c]);
    std::uint64_t cur = slot.load(std::memory_order_relaxed);
    while (key < cur && !slot.compare_exchange_weak(cur, key, std::memory_order_relaxed)) {
    }
  }
  std::uint32_t root_word(std::uint32_t i) const {
    std::uint32_t w = word[i];
    for (std::uint32_t h = up[w & kIndexMask]; (h & kIndexMask) != (w & kIndexMask); h = up[w & kIndexMask]) {
      w = (h & kIndexMask) | ((w ^ h) & kParityBit);
    }
    return w;
  }
};

// Adds to the forest the minimum spanning forest edges among `arcs` (Kruskal keys,
// distinct, each joining two different trees; every point's word holds its current root) by
// Borůvka's rounds (Borůvka 1926; the parallel form of Chung & Condon 1996): every tree
// takes its lightest arc, all those are added at once and the trees they join are merged by
// pointer jumping. With distinct keys the minimum spanning forest is unique, so this is
// exactly the forest Kruskal's scan of the sorted keys gives, for any thread count. The
// arcs hold keys only (endpoints are read off the source by slot); one pass per round moves
// their endpoints' words to the new roots (one hook away: every arc endpoint was refreshed
// the round before), drops the arcs now inside a tree and offers the others for the next
// round, so the rounds shrink with the forest. The arcs come in chunks (one per block of
// units, each compacted in place) and already offered (f.best) by the caller.
// On return every word holds its root again and every offer slot is empty.
template <class Source>
void boruvka(const Source& src, std::vector<std::vector<std::uint64_t>>& arcs, const Eigen::Matrix3Xd& normals,
             GrowingForest& f, int threads) {
  const std::size_t n = f.word.size();
  std::size_t remaining = 0;
  for (const auto& chunk : arcs) remaining += chunk.size();
  std::atomic<bool> zero_dot{false};
  auto offer = [&](std::uint32_t c, std::uint64_t key) { f.offer(c, key); };
  auto word_of = [&](std::uint32_t i) { return std::atomic_ref<std::uint32_t>(f.word[i]).load(std::memory_order_relaxed); };
  detail::with_threads(threads, [&] {
    std::vector<std::uint32_t> reps;  // trees with an arc, ascending
    std::size_t with_arc = 0;
    for (std::uint32_t c = 0; c < n; ++c) with_arc += f.best[c] != kNoKey ? 1 : 0;
    reps.reserve(with_arc);
    for (std::uint32_t c = 0; c < n; ++c) {
      if (f.best[c] != kNoKey) reps.push_back(c);
    }
    while (remaining > 0) {
      // Each tree hooks onto the tree across its lightest arc; of two trees that chose the
      // same arc (keys are distinct) the lower one stays a root, so the hooks form a forest.
      const std::size_t added = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, reps.size(), 4096), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t s = r.begin(); s != r.end(); ++s) {
              const std::uint32_t c = reps[s];
              const std::uint64_t key = f.best[c];
              if (key == kNoKey) continue;
              const std::uint64_t slot = key & kSlotMask;
              std::uint32_t u = 0, v = 0;
              src.endpoints(slot, u, v);
              const std::uint32_t wu = word_of(u), wv = word_of(v);
              const std::uint32_t cu = wu & kIndexMask, cv = wv & kIndexMask;
              const std::uint32_t other = cu == c ? cv : cu;
              if (f.best[other] == key && c < other) continue;
              bool zero = false;
              const std::uint32_t rel = flips_across(normals, u, v, zero) ^ ((wu ^ wv) >> 31);
              f.up[c] = other | (rel << 31);
              set_bit_atomic(f.in_tree, src.bit_of(slot));
              if (zero) zero_dot.store(true, std::memory_order_relaxed);
              ++acc;
            }
            return acc;
          },
          std::plus<>());
      f.tree_edges += added;
      // Every hooked tree straight to its new root, composing the parities on the way (the
      // hooks form a forest). A hook word holds target and parity together, so any word read
      // — another tree's, already moved up or not — is a consistent pair on the same path,
      // and every word ends at the same root and parity for any interleaving.
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, reps.size(), 4096), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t s = r.begin(); s != r.end(); ++s) {
          const std::uint32_t c = reps[s];
          std::atomic_ref<std::uint32_t> mine(f.up[c]);
          std::uint32_t h = mine.load(std::memory_order_relaxed);
          if ((h & kIndexMask) == c) continue;
          for (;;) {
            const std::uint32_t t = h & kIndexMask;
            const std::uint32_t ht = std::atomic_ref<std::uint32_t>(f.up[t]).load(std::memory_order_relaxed);
            if ((ht & kIndexMask) == t) break;
            h = (ht & kIndexMask) | ((h ^ ht) & kParityBit);
          }
          mine.store(h, std::memory_order_relaxed);
        }
      });
      // Trees still roots (one without an arc this round never gets one again).
      std::size_t kept_reps = 0;
      for (const std::uint32_t c : reps) {
        if (f.best[c] != kNoKey && (f.up[c] & kIndexMask) == c) reps[kept_reps++] = c;
        f.best[c] = kNoKey;
      }
      reps.resize(kept_reps);
      if (added == 0) break;
      // Endpoints to their new roots; arcs now inside one tree can never be chosen again,
      // the others are offered for the next round. Each chunk is compacted in place.
      auto refresh = [&](std::uint32_t x) {
        std::atomic_ref<std::uint32_t> wx(f.word[x]);
        const std::uint32_t w = wx.load(std::memory_order_relaxed);
        const std::uint32_t h = f.up[w & kIndexMask];
        if ((h & kIndexMask) == (w & kIndexMask)) return w;
        const std::uint32_t moved = (h & kIndexMask) | ((w ^ h) & kParityBit);
        wx.store(moved, std::memory_order_relaxed);
        return moved;
      };
      remaining = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, arcs.size(), 1), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t b = r.begin(); b != r.end(); ++b) {
              std::vector<std::uint64_t>& chunk = arcs[b];
              std::size_t o = 0;
              for (const std::uint64_t key : chunk) {
                std::uint32_t u = 0, v = 0;
                src.endpoints(key & kSlotMask, u, v);
                const std::uint32_t cu = refresh(u) & kIndexMask, cv = refresh(v) & kIndexMask;
                if (cu == cv) continue;
                chunk[o++] = key;
                offer(cu, key);
                offer(cv, key);
              }
              chunk.resize(o);
              acc += o;
            }
            return acc;
          },
          std::plus<>());
    }
    for (const std::uint32_t c : reps) f.best[c] = kNoKey;
    // Every point's word to its root (a few hooks at most: one per round it was not looked at).
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) f.word[i] = f.root_word(static_cast<std::uint32_t>(i));
    });
  });
  if (zero_dot.load()) f.zero_dot = true;
}

// The grown forest as comp / parity arrays (every word holds its root).
SpanningForest finished(GrowingForest& forest, int threads) {
  const std::size_t n = forest.word.size();
  SpanningForest out;
  std::vector<std::uint32_t>().swap(forest.up);
  std::vector<std::uint64_t>().swap(forest.best);
  out.comp.resize(n);
  out.parity.resize(n);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        out.comp[i] = forest.word[i] & kIndexMask;
        out.parity[i] = static_cast<std::uint8_t>(forest.word[i] >> 31);
      }
    });
  });
  out.in_tree = std::move(forest.in_tree);
  out.tree_edges = forest.tree_edges;
  out.zero_dot = forest.zero_dot;
  return out;
}

// The minimum spanning forest of the source's kept edges by filter rounds (Osipov, Sanders,
// Singler 2009, "The filter-Kruskal minimum spanning tree algorithm"): each round takes the
// ~`budget` lightest keys still joining two trees (a key bound from a fixed sample of
// units, so it depends only on the data) and adds their forest by Borůvka's rounds; edges
// lighter than the bound are then inside a tree, and the next round filters the rest.
// Any split gives the same (unique) forest; the bound only caps the arcs held at once.
// For explicit edge lists (spanning_forest_signs); the kNN graph's forest is grown by
// grow_forest_blocks.
template <class Source>
SpanningForest grow_forest(const Source& src, const Eigen::Matrix3Xd& normals, std::size_t n, std::size_t budget,
                           int threads) {
  GrowingForest forest(n, src.bit_count());
  auto crossing = [&](std::uint32_t u, std::uint32_t v) { return ((forest.word[u] ^ forest.word[v]) & kIndexMask) != 0; };
  const std::size_t units = src.units(), per = Source::block_units();
  const std::size_t blocks = (units + per - 1) / per;
  std::uint64_t lo = 0;
  // The first round (all points apart) also tells the source which edges are kept; it runs
  // even for a single point, so that is always settled.
  for (bool first = true; first || forest.tree_edges + 1 < n; first = false) {
    const std::size_t stride = std::max<std::size_t>(1, units / 2048);
    std::vector<std::uint64_t> sample;
    for (std::size_t s = 0; s < units; s += stride) {
      auto take = [&](std::uint64_t key, std::uint32_t, std::uint32_t) {
        if (key >= lo) sample.push_back(key);
      };
      if (first) {
        src.first_scan(s, s + 1, false, take);
      } else {
        src.scan(s, s + 1, crossing, take);
      }
    }
    std::uint64_t hi = kNoKey;
    if (static_cast<double>(sample.size()) * static_cast<double>(stride) > static_cast<double>(budget) && sample.size() >= 2) {
      const auto at = std::clamp<std::size_t>(budget / stride, 1, sample.size() - 1);
      std::nth_element(sample.begin(), sample.begin() + static_cast<std::ptrdiff_t>(at), sample.end());
      hi = sample[at];
    }
    // The keys in [lo, hi) still joining two trees, in slot order.
    // Per block of units, the arcs Borůvka then works on in place (chunks); each reserved
    // for a little more than the sample predicts, so they rarely grow by doubling.
    const double expected = std::min(static_cast<double>(budget), static_cast<double>(sample.size()) * static_cast<double>(stride));
    const auto reserve = static_cast<std::size_t>(1.1 * expected / static_cast<double>(blocks)) + 16;
    std::vector<std::vector<std::uint64_t>> found(blocks);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
        found[b].reserve(reserve);
        auto take = [&](std::uint64_t key, std::uint32_t u, std::uint32_t v) {
          if (key < lo || key >= hi) return;
          found[b].push_back(key);
          forest.offer(forest.word[u] & kIndexMask, key);
          forest.offer(forest.word[v] & kIndexMask, key);
        };
        if (first) {
          src.first_scan(b * per, std::min(units, (b + 1) * per), true, take);
        } else {
          src.scan(b * per, std::min(units, (b + 1) * per), crossing, take);
        }
      });
    });
    std::size_t total = 0;
    for (const auto& chunk : found) total += chunk.size();
    if (total > 0) boruvka(src, found, normals, forest, threads);
    std::vector<std::vector<std::uint64_t>>().swap(found);
    if (hi == kNoKey) break;
    lo = hi;
  }
  return finished(forest, threads);
}

// A kept edge with both ends in one block of rows: its key and the ends' offsets in the block.
struct LocalArc {
  std::uint64_t key;
  std::uint16_t u, v;
};

// Stable LSD radix sort of arcs by their keys' 31 weight bits (3 digits of 11, 11 and 9
// bits; a digit all arcs share is skipped). The arcs come in slot order, so this is key order.
void sort_by_weight(std::vector<LocalArc>& arcs, std::vector<LocalArc>& tmp) {
  constexpr int kDigitBits[] = {11, 11, 9};
  std::array<std::uint32_t, 2048> count{};
  int shift = kSlotBits;
  tmp.resize(arcs.size());
  for (const int bits : kDigitBits) {
    const std::uint64_t mask = (std::uint64_t{1} << bits) - 1;
    count.fill(0);
    for (const LocalArc& a : arcs) ++count[(a.key >> shift) & mask];
    if (count[(arcs.front().key >> shift) & mask] != arcs.size()) {
      std::uint32_t sum = 0;
      for (std::uint32_t& c : count) {
        const std::uint32_t here = c;
        c = sum;
        sum += here;
      }
      for (const LocalArc& a : arcs) tmp[count[(a.key >> shift) & mask]++] = a;
      arcs.swap(tmp);
    }
    shift += bits;
  }
}

// The minimum spanning forest of the kept edges, mostly found block by block (rows in
// blocks of `block_rows`, a multiple of 64; the rows are spatially sorted, so a block is a
// compact patch and most edges have both ends in it). Per block, Kruskal's scan of its
// local edges in key order (in cache) keeps two union–finds: `conn` over every edge taken so
// far and `cert` over the edges known to be in the forest. An edge whose ends `conn`
// already joins is the heaviest of a cycle, so it is in no minimum spanning forest (cycle
// property) and is dropped. Otherwise it is certain when it is lighter than every other
// edge leaving the `cert` tree of one of its ends (cut property; Osipov, Sanders & Singler
// 2009 use the same two properties to filter): `least` bounds those from below, from the
// edges to other blocks (their exact keys, gathered first) and from the local edges left
// uncertain. The uncertain edges and the edges between blocks are then joined by parallel
// Borůvka rounds over the contracted trees. Certain edges are in the (unique) forest and
// dropped ones are not, so the result is exactly Kruskal's forest for any block size and
// thread count; the signs are carried along as parities as in GrowingForest.
SpanningForest grow_forest_blocks(const GraphEdges& g, const Eigen::Matrix3Xd& normals, std::size_t block_rows, int threads) {
  const std::size_t n = g.units();
  GrowingForest forest(n, g.bit_count());
  const std::size_t blocks = (n + block_rows - 1) / block_rows;
  auto block_of = [&](std::uint32_t i) { return g.position(i) / block_rows; };
  // 1. The edges between blocks: kept bits, keys (the Borůvka arcs of step 3) and, per
  //    point, the lightest of them at it (`least`, an atomic minimum: order-free).
  std::vector<std::vector<std::uint64_t>> arcs(blocks);
  std::vector<std::uint64_t>& least = forest.best;  // reused as Borůvka's offers in step 3
  auto lower = [&](std::uint32_t i, std::uint64_t key) { forest.offer(i, key); };
  detail::with_threads(threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      const std::size_t s0 = b * block_rows, s1 = std::min(n, s0 + block_rows);
      g.kept_scan(
          s0, s1, [&](std::uint32_t j) { return block_of(j) != b; },
          [&](std::uint64_t key, std::uint32_t u, std::uint32_t v) {
            arcs[b].push_back(key);
            lower(u, key);
            lower(v, key);
          });
    });
  });
  // 2. Per block, Kruskal's scan of the local edges (see above).
  std::atomic<std::size_t> certain{0};
  std::atomic<bool> zero_dot{false};
  detail::with_threads(threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      const std::size_t s0 = b * block_rows, s1 = std::min(n, s0 + block_rows), m = s1 - s0;
      std::vector<LocalArc> local, tmp;
      local.reserve(8 * m);
      g.kept_scan(
          s0, s1, [&](std::uint32_t j) { return block_of(j) == b; },
          [&](std::uint64_t key, std::uint32_t u, std::uint32_t v) {
            local.push_back({key, static_cast<std::uint16_t>(g.position(u) - s0), static_cast<std::uint16_t>(g.position(v) - s0)});
          });
      if (local.empty()) return;
      sort_by_weight(local, tmp);
      std::vector<LocalArc>().swap(tmp);
      std::vector<std::uint32_t> conn(m), cert(m);  // cert: parent | parity << 31
      std::vector<std::uint64_t> bound(m);          // per cert root: `least` of its tree
      std::iota(conn.begin(), conn.end(), 0u);
      std::iota(cert.begin(), cert.end(), 0u);
      for (std::size_t x = 0; x < m; ++x) bound[x] = least[g.row(s0 + x)];
      auto find_conn = [&](std::uint32_t x) {
        while (conn[x] != x) {
          conn[x] = conn[conn[x]];
          x = conn[x];
        }
        return x;
      };
      auto find_cert = [&](std::uint32_t x) {  // root | parity of x relative to it
        std::uint32_t parity = 0;
        for (;;) {
          const std::uint32_t wx = cert[x], p = wx & kIndexMask;
          if (p == x) return x | parity;
          const std::uint32_t wp = cert[p], gp = wp & kIndexMask;
          if (gp == p) return p | (parity ^ (wx & kParityBit));
          cert[x] = gp | ((wx ^ wp) & kParityBit);  // path halving, parities composed
          parity ^= (wx ^ wp) & kParityBit;
          x = gp;
        }
      };
      std::size_t added = 0;
      bool zero = false;
      for (const LocalArc& a : local) {
        const std::uint32_t cu = find_conn(a.u), cv = find_conn(a.v);
        if (cu == cv) continue;
        conn[std::max(cu, cv)] = std::min(cu, cv);
        const std::uint32_t ru = find_cert(a.u), rv = find_cert(a.v);
        const std::uint32_t ra = ru & kIndexMask, rb = rv & kIndexMask;
        if (a.key < bound[ra] || a.key < bound[rb]) {
          const std::uint64_t slot = a.key & kSlotMask;
          const std::uint32_t u = g.row(s0 + a.u), v = g.row(s0 + a.v);
          bool z = false;
          const std::uint32_t rel = flips_across(normals, u, v, z) ^ ((ru ^ rv) >> 31);
          zero = zero || z;
          const std::uint32_t keep = std::min(ra, rb), hooked = std::max(ra, rb);
          cert[hooked] = keep | (rel << 31);
          bound[keep] = std::min(bound[ra], bound[rb]);
          set_bit(forest.in_tree, g.bit_of(slot));
          ++added;
        } else {
          bound[ra] = std::min(bound[ra], a.key);
          bound[rb] = std::min(bound[rb], a.key);
          arcs[b].push_back(a.key);
        }
      }
      for (std::uint32_t x = 0; x < m; ++x) {
        const std::uint32_t r = find_cert(x);
        forest.word[g.row(s0 + x)] = g.row(s0 + (r & kIndexMask)) | (r & kParityBit);
      }
      certain.fetch_add(added, std::memory_order_relaxed);
      if (zero) zero_dot.store(true, std::memory_order_relaxed);
    });
  });
  forest.tree_edges = certain.load();
  forest.zero_dot = zero_dot.load();
  // 3. The rest by Borůvka's rounds over the blocks' trees: offer every arc to both trees.
  std::fill(least.begin(), least.end(), kNoKey);
  std::size_t total = 0;
  for (const auto& chunk : arcs) total += chunk.size();
  if (total > 0) {
    detail::with_threads(threads, [&] {
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
        for (const std::uint64_t key : arcs[b]) {
          std::uint32_t u = 0, v = 0;
          g.endpoints(key & kSlotMask, u, v);
          forest.offer(forest.word[u] & kIndexMask, key);
          forest.offer(forest.word[v] & kIndexMask, key);
        }
      });
    });
    boruvka(g, arcs, normals, forest, threads);
  }
  return finished(forest, threads);
}

// Hoppe's propagated signs from each component's lowest point (+1), i.e. each point's
// parity relative to that root's; components numbered in order of their roots. Returns
// the number of components. Only for a forest without `zero_dot`.
std::size_t parity_signs(const SpanningForest& forest, int threads, std::vector<std::int8_t>& sign,
                         std::vector<std::uint32_t>& comp_of) {
  const std::size_t n = forest.comp.size();
  std::vector<std::uint32_t> low(n, kNone), number(n, 0);
  std::size_t comps = 0;
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t c = forest.comp[i];
    if (low[c] != kNone) continue;
    low[c] = i;
    number[c] = static_cast<std::uint32_t>(comps++);
  }
  sign.resize(n);
  comp_of.resize(n);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::uint32_t c = forest.comp[i];
        comp_of[i] = number[c];
        sign[i] = forest.parity[i] != forest.parity[low[c]] ? -1 : 1;
      }
    });
  });
  return comps;
}

// A component's flux must exceed this share of Σ|terms| to count as an inside/outside vote.
constexpr double kMinFluxShare = 0.05;

// A cluster of disagreeing edges' endpoints at least this large (and ≥ 2k) is a seam.
constexpr std::size_t kMinSeamPoints = 24;
// ... and at least this × √(component size): a Möbius seam runs across the whole strip, so
// it grows like the strip's width in samples (∝ √n at a fixed aspect ratio: 200–280 points
// on a 20k-point strip, 4–6× this bound), while a cluster left by a scan's registration
// error stays a fixed size as the scan gets denser (46 points on the 71k-point srb_dc_scan,
// a third of this bound).
constexpr double kMinSeamSqrtShare = 0.5;
// Seam edges lie in both tangent planes: |n_i·ê|·|n_j·ê| below this.
constexpr double kSeamMaxAlignment = 0.05;

constexpr int kRepairSweeps = 8;

// The bridge search's grid: declined when more than this many points share a point's cell
// on average (too uneven: the kd-tree is used); a ball of more than this × (2k + 2) points
// is cut to its nearest by selection rather than sorted.
constexpr double kBridgeGridOccupancy = 256.0;
constexpr std::size_t kBridgeMaxBall = 64;
// ... unless the large balls taken so far hold fewer than this × n points together.
constexpr std::size_t kBridgeBigBallBudget = 4;

// The spanning forest's blocks of rows (a multiple of 64; ≤ 2^16 for LocalArc's offsets):
// a block's local edges and union–finds stay in cache.
constexpr std::size_t kBlockRows = 4096;

// Every graph edge votes in the sign repair, discounted by how far it leaves the tangent
// planes (so a point whose own edges were all dropped is still repaired by its neighbours).
inline float vote_weight(const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals, std::uint32_t u, std::uint32_t v) {
  const Eigen::Vector3d nu = normals.col(u), nv = normals.col(v);
  const double align = normal_alignment(positions.col(u), positions.col(v), nu, nv);
  return static_cast<float>(nu.dot(nv) * (1.0 - align));
}

// Whether the signs agree across edge (u, v) (the patch repair's test): sign_u·sign_v·n_u·n_v > 0.
inline bool agrees_across(const Eigen::Matrix3Xd& normals, const std::vector<std::int8_t>& sign, std::uint32_t u, std::uint32_t v) {
  return sign[u] * sign[v] * static_cast<float>(normals.col(u).dot(normals.col(v))) > 0.0f;
}

// Jacobi sweeps (all points read the previous signs): a point flips when its edges'
// weighted vote disagrees with it. Each point's vote is defined as the sum over its edges in
// symmetric_edges' order; as only its sign is used, it may be summed in any order when far
// enough from 0 (see `sure`), and is summed in order otherwise.
// Returns, when no sign changed, the number of kept edges that disagree under the signs
// (repair_patches' first count, taken in the first sweep's pass over the edges).
std::optional<std::size_t> repair_signs(GraphEdges& g, const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
                                        int threads, std::vector<std::int8_t>& sign) {
  const std::size_t n = sign.size();
  bool have_reverse = false;
  auto need_reverse = [&] {
    if (!have_reverse) g.build_reverse();
    have_reverse = true;
  };
  using Entry = std::pair<std::uint64_t, std::uint32_t>;
  // The vote summed in the edges' order, as the repair defines it.
  auto ordered_vote = [&](std::uint32_t i, std::vector<Entry>& list) {
    list.clear();
    g.for_each_incidence(i, [&](std::uint64_t order, std::uint32_t j) { list.emplace_back(order, j); });
    for (std::size_t a = 1; a < list.size(); ++a) {
      const Entry x = list[a];
      std::size_t b = a;
      for (; b > 0 && list[b - 1].first > x.first; --b) list[b] = list[b - 1];
      list[b] = x;
    }
    double vote = 0.0;
    for (const auto& [order, j] : list) {
      vote += sign[j] * static_cast<double>(vote_weight(positions, normals, std::min(i, j), std::max(i, j)));
    }
    return vote;
  };
  // Only the vote's sign is used. Summed in any other order, it differs from the ordered sum
  // by at most 2·γ_d·Σ|terms| (γ_d ≈ d·2⁻⁵³, d terms, each exact in double), so beyond
  // 4·(d + 1)·2⁻⁵³·Σ|terms| both have the same sign; only closer votes (exact cancellations)
  // are summed again in order. All terms zero: the vote is 0 in any order.
  auto sure = [](double vote, double magnitude, std::size_t terms) {
    return magnitude == 0.0 || std::abs(vote) > 4.0 * static_cast<double>(terms + 1) * 0x1p-53 * magnitude;
  };
  auto vote_of = [&](std::uint32_t i, std::vector<Entry>& list) {
    double vote = 0.0, magnitude = 0.0;
    std::size_t terms = 0;
    g.for_each_incidence(i, [&](std::uint64_t, std::uint32_t j) {
      const double w = static_cast<double>(vote_weight(positions, normals, std::min(i, j), std::max(i, j)));
      vote += sign[j] * w;
      magnitude += std::abs(w);
      ++terms;
    });
    if (magnitude == 0.0) return 0.0;
    return sure(vote, magnitude, terms) ? vote : ordered_vote(i, list);
  };
  auto decide = [&](std::size_t i, double vote) {
    const double mine = sign[i] * vote;
    return mine < 0.0 ? static_cast<std::int8_t>(-sign[i]) : sign[i];
  };
  std::vector<std::int8_t> next(n);
  std::vector<std::uint8_t> dirty;
  std::size_t disagreeing = 0;
  bool changed_any = false;
  for (int sweep = 0; sweep < kRepairSweeps; ++sweep) {
    std::size_t changed = 0;
    if (sweep == 0) {
      // The first sweep votes everywhere: edge by edge, each weight evaluated once. A block
      // of rows adds into the points it holds and lists the rest, added after in any order
      // (the sums need not be in order, see `sure`).
      struct Far {
        std::uint32_t point, other;
        float weight;
      };
      std::vector<double> vote(n, 0.0), magnitude(n, 0.0);
      std::vector<std::uint32_t> terms(n, 0);
      std::vector<std::vector<Far>> far(g.block_count());
      std::vector<std::size_t> disagree(g.block_count(), 0);
      g.for_blocks_indexed([&](std::size_t b, std::size_t s0, std::size_t s1) {
        auto add = [&](std::uint32_t p, std::uint32_t q, float w) {
          const std::size_t at = g.position(p);
          if (at < s0 || at >= s1) {
            far[b].push_back({p, q, w});
            return;
          }
          vote[p] += sign[q] * static_cast<double>(w);
          magnitude[p] += std::abs(static_cast<double>(w));
          ++terms[p];
        };
        std::size_t bad = 0;
        g.for_edges(s0, s1, false, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t bit) {
          const float w = vote_weight(positions, normals, u, v);
          add(u, v, w);
          add(v, u, w);
          if (g.is_kept(bit) && !agrees_across(normals, sign, u, v)) ++bad;
        });
        disagree[b] = bad;
      });
      disagreeing = std::accumulate(disagree.begin(), disagree.end(), std::size_t{0});
      for (const auto& list : far) {
        for (const Far& f : list) {
          vote[f.point] += sign[f.other] * static_cast<double>(f.weight);
          magnitude[f.point] += std::abs(static_cast<double>(f.weight));
          ++terms[f.point];
        }
      }
      std::vector<std::vector<Far>>().swap(far);
      std::atomic<bool> unsure{false};
      detail::with_threads(threads, [&] {
        changed = tbb::parallel_reduce(
            tbb::blocked_range<std::size_t>(0, n, 8192), std::size_t{0},
            [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
              for (std::size_t i = r.begin(); i != r.end(); ++i) {
                if (!sure(vote[i], magnitude[i], terms[i])) {
                  terms[i] = kNone;  // summed again in order below
                  unsure.store(true, std::memory_order_relaxed);
                  continue;
                }
                next[i] = decide(i, magnitude[i] == 0.0 ? 0.0 : vote[i]);
                acc += next[i] != sign[i] ? 1 : 0;
              }
              return acc;
            },
            std::plus<>());
      });
      if (unsure.load()) {
        need_reverse();
        detail::with_threads(threads, [&] {
          changed += tbb::parallel_reduce(
              tbb::blocked_range<std::size_t>(0, n, 8192), std::size_t{0},
              [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
                std::vector<Entry> list;
                for (std::size_t i = r.begin(); i != r.end(); ++i) {
                  if (terms[i] != kNone) continue;
                  next[i] = decide(i, ordered_vote(static_cast<std::uint32_t>(i), list));
                  acc += next[i] != sign[i] ? 1 : 0;
                }
                return acc;
              },
              std::plus<>());
        });
      }
    } else {
      detail::with_threads(threads, [&] {
        changed = tbb::parallel_reduce(
            tbb::blocked_range<std::size_t>(0, n, 4096), std::size_t{0},
            [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
              std::vector<Entry> list;
              for (std::size_t i = r.begin(); i != r.end(); ++i) {
                if (!dirty[i]) {
                  next[i] = sign[i];
                  continue;
                }
                next[i] = decide(i, vote_of(static_cast<std::uint32_t>(i), list));
                acc += next[i] != sign[i] ? 1 : 0;
              }
              return acc;
            },
            std::plus<>());
      });
    }
    if (changed > 0 && sweep + 1 < kRepairSweeps) {
      // A vote changes only when a neighbour's sign did, so the next sweep re-evaluates the
      // neighbours of the points that changed (the others would keep theirs).
      need_reverse();
      dirty.assign(n, 0);
      detail::with_threads(threads, [&] {
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            if (next[i] == sign[i]) continue;
            g.for_each_incidence(static_cast<std::uint32_t>(i), [&](std::uint64_t, std::uint32_t j) {
              std::atomic_ref<std::uint8_t>(dirty[j]).store(1, std::memory_order_relaxed);
            });
          }
        });
      });
    }
    sign.swap(next);
    if (changed == 0) break;
    changed_any = true;
  }
  g.drop_reverse();
  if (changed_any) return std::nullopt;
  return disagreeing;
}

// Pieces = components of the agreeing kept edges. Every kept edge between two pieces
// disagrees. Pieces other than the largest are visited by size (descending, ties by lowest
// point index) and flipped when the |n·n|-weighted vote of their boundary edges under the
// current signs is negative; sequential, so deterministic. A Möbius seam does not separate
// the strip, so it survives this and is reported in step 7. The pieces are found by the
// concurrent union–find, whose roots are each piece's lowest point.
// `known_disagreeing`: the count of disagreeing kept edges under `sign` when the caller has it.
std::size_t repair_patches(const GraphEdges& g, const Eigen::Matrix3Xd& normals, int threads, std::vector<std::int8_t>& sign,
                           std::optional<std::size_t> known_disagreeing, bool& any_disagreeing) {
  const std::size_t n = sign.size();
  std::size_t flipped_patches = 0;
  auto dot_of = [&](std::uint32_t u, std::uint32_t v) { return static_cast<float>(normals.col(u).dot(normals.col(v))); };
  auto agrees = [&](std::uint32_t u, std::uint32_t v) { return agrees_across(normals, sign, u, v); };
  // When every kept edge agrees, each lies inside a piece and no piece has a boundary: the
  // passes below would stop at once, so that common case is settled by the count (the
  // caller's, else the first pass's).
  any_disagreeing = !known_disagreeing || *known_disagreeing > 0;
  if (!any_disagreeing) return 0;
  for (int pass = 0; pass < 2; ++pass) {
    ConcurrentSets pieces(n, threads);
    std::vector<std::size_t> bad(g.block_count(), 0);
    g.for_blocks_indexed([&](std::size_t b, std::size_t s0, std::size_t s1) {
      std::size_t c = 0;
      g.for_edges(s0, s1, true, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t) {
        if (agrees(u, v)) {
          pieces.unite(u, v);
        } else {
          ++c;
        }
      });
      bad[b] = c;
    });
    if (pass == 0 && !known_disagreeing && std::accumulate(bad.begin(), bad.end(), std::size_t{0}) == 0) {
      any_disagreeing = false;
      return 0;
    }
    const std::vector<std::uint32_t> root = std::move(pieces).roots(threads);
    // Boundary edges (kept, between two pieces) by slot, ascending.
    std::vector<std::vector<std::uint64_t>> found(g.block_count());
    g.for_blocks_indexed([&](std::size_t b, std::size_t s0, std::size_t s1) {
      g.for_edges(s0, s1, true, [&](std::uint64_t slot, std::uint32_t u, std::uint32_t v, std::size_t) {
        if (root[u] != root[v]) found[b].push_back(slot);
      });
    });
    std::vector<std::uint64_t> boundary_slots;
    for (auto& f : found) boundary_slots.insert(boundary_slots.end(), f.begin(), f.end());
    std::vector<std::vector<std::uint64_t>>().swap(found);
    if (boundary_slots.empty()) break;
    std::vector<std::uint32_t> bu(boundary_slots.size()), bv(boundary_slots.size());
    for (std::size_t e = 0; e < boundary_slots.size(); ++e) g.endpoints(boundary_slots[e], bu[e], bv[e]);
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[root[i]];
    // Boundary edges per piece (CSR over piece roots, edge order kept).
    std::vector<std::uint32_t> offset(n + 1, 0);
    for (std::size_t e = 0; e < bu.size(); ++e) {
      ++offset[root[bu[e]] + 1];
      ++offset[root[bv[e]] + 1];
    }
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    std::vector<std::uint32_t> boundary(offset[n]);
    {
      std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
      for (std::size_t e = 0; e < bu.size(); ++e) {
        boundary[fill[root[bu[e]]]++] = static_cast<std::uint32_t>(e);
        boundary[fill[root[bv[e]]]++] = static_cast<std::uint32_t>(e);
      }
    }
    // Piece roots with a boundary, lowest member (= root) first, then by size.
    std::vector<std::uint32_t> order;
    for (std::size_t e = 0; e < bu.size(); ++e) {
      order.push_back(root[bu[e]]);
      order.push_back(root[bv[e]]);
    }
    std::sort(order.begin(), order.end());
    order.erase(std::unique(order.begin(), order.end()), order.end());
    std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return size[a] > size[b]; });
    std::vector<std::uint8_t> flip(n, 0);
    std::size_t flips_this_pass = 0;
    // The largest piece anchors its component; the others may flip.
    for (std::size_t o = 1; o < order.size(); ++o) {
      const std::uint32_t r = order[o];
      double vote = 0.0;
      for (std::uint32_t a = offset[r]; a < offset[r + 1]; ++a) {
        const std::uint32_t e = boundary[a];
        const std::uint32_t u = bu[e], v = bv[e];
        const double su = sign[u] * (flip[root[u]] ? -1 : 1), sv = sign[v] * (flip[root[v]] ? -1 : 1);
        vote += su * sv * static_cast<double>(dot_of(u, v));
      }
      if (vote < 0.0) {
        flip[r] = 1;
        ++flips_this_pass;
      }
    }
    if (flips_this_pass == 0) break;
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          if (flip[root[i]]) sign[i] = static_cast<std::int8_t>(-sign[i]);
        }
      });
    });
    flipped_patches += flips_this_pass;
  }
  return flipped_patches;
}

struct BridgeCandidate {
  double dist_sq;
  std::uint32_t u, v;
  bool operator<(const BridgeCandidate& o) const {
    return dist_sq != o.dist_sq ? dist_sq < o.dist_sq : (u != o.u ? u < o.u : v < o.v);
  }
};

// Joins spanning-forest components through their closest tangential pairs. Each point of a
// component other than the largest looks at its 2k + 1 nearest points and proposes, per
// foreign component, the nearest one within bridge_factor × its k-th-neighbour distance
// (`kth_sq(i)`). Proposals are merged Kruskal-style by (distance, u, v), so the result is
// deterministic.
//
// Only the nearest points within the reach matter, so they are found by a ball query on a
// grid (BallGrid: the same squared distances as the kNN search, bit for bit), sorted by
// (distance, index) and cut to the 2k + 2 nearest: exactly the prefix of KnnIndex::knn
// within the reach, without building a kd-tree of the whole cloud for a few querying points
// (that build was a fifth of the orientation on the noisy bunny scans). A kd-tree is still
// built when the grid declines the points, or when far outliers' huge balls add up to too
// many points.
template <class KthSq>
std::size_t bridge_components(const PointCloud& cloud, const Eigen::Matrix3Xd& normals, const KthSq& kth_sq, std::size_t k,
                              const OrientOptions& options, const std::vector<std::uint32_t>& morton_order, DisjointSets& sets,
                              std::vector<std::uint32_t>& tree_u, std::vector<std::uint32_t>& tree_v) {
  const std::size_t n = cloud.size();
  if (k == 0) return 0;
  std::vector<std::uint32_t> label(n);
  std::uint32_t largest = 0;
  for (std::uint32_t i = 0; i < n; ++i) {
    label[i] = sets.find(i);
    if (sets.size_of(i) > sets.size_of(largest) || (sets.size_of(i) == sets.size_of(largest) && label[i] < label[largest])) {
      largest = i;
    }
  }
  const std::uint32_t largest_label = label[largest];
  const std::size_t kb = std::min(n, 2 * k + 2);
  // The grid's cell: the median reach of the querying points (any cell gives the same hits).
  std::vector<double> reaches;
  for (std::uint32_t i = 0; i < n; ++i) {
    if (label[i] != largest_label) reaches.push_back(options.bridge_factor * std::sqrt(static_cast<double>(kth_sq(i))));
  }
  if (reaches.empty()) return 0;
  std::nth_element(reaches.begin(), reaches.begin() + static_cast<std::ptrdiff_t>(reaches.size() / 2), reaches.end());
  const double cell = reaches[reaches.size() / 2];
  std::vector<double>().swap(reaches);
  detail::BallGrid grid;
  const bool on_grid = grid.build(cloud.positions, morton_order, cell, kBridgeGridOccupancy, options.threads);
  // The kd-tree fallback, built at most once (the index does not depend on the thread count).
  std::once_flag tree_once;
  std::optional<KnnIndex> tree;
  auto kd_tree = [&]() -> const KnnIndex& {
    std::call_once(tree_once, [&] { tree.emplace(cloud.positions, 1); });
    return *tree;
  };
  std::atomic<std::size_t> big_ball_points{0};
  constexpr std::size_t kBlock = 256;
  std::vector<std::vector<BridgeCandidate>> proposals((n + kBlock - 1) / kBlock);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, proposals.size(), [&](std::size_t b) {
      std::vector<std::uint32_t> idx, seen;
      std::vector<double> d2;
      detail::BallGrid::Hits hits;
      std::vector<std::pair<double, std::uint32_t>> near;
      for (std::size_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i) {
        if (label[i] == largest_label) continue;
        const Eigen::Vector3d pi = cloud.positions.col(static_cast<Eigen::Index>(i));
        const Eigen::Vector3d ni = normals.col(static_cast<Eigen::Index>(i));
        const double reach = options.bridge_factor * std::sqrt(static_cast<double>(kth_sq(static_cast<std::uint32_t>(i))));
        const double reach_sq = reach * reach;
        bool found = false;
        if (on_grid) {
          grid.ball(pi.data(), reach_sq, hits);
          // A large ball (a far outlier's reach) is only taken while the large balls' points
          // add up to a few times the cloud: beyond that the kd-tree is cheaper.
          const bool small = hits.count <= kBridgeMaxBall * kb;
          if (small || big_ball_points.fetch_add(hits.count, std::memory_order_relaxed) + hits.count <= kBridgeBigBallBudget * n) {
            near.clear();
            for (std::size_t h = 0; h < hits.count; ++h) near.emplace_back(hits.d_sq[h], hits.ids[h]);
            const std::size_t keep = std::min(kb, near.size());
            const auto cut = near.begin() + static_cast<std::ptrdiff_t>(keep);
            if (small) {
              std::partial_sort(near.begin(), cut, near.end());
            } else {
              std::nth_element(near.begin(), cut, near.end());
              std::sort(near.begin(), cut);
            }
            idx.resize(keep);
            d2.resize(keep);
            for (std::size_t t = 0; t < keep; ++t) {
              d2[t] = near[t].first;
              idx[t] = near[t].second;
            }
            found = true;
          }
        }
        if (!found) kd_tree().knn(pi, kb, idx, d2);
        seen.clear();
        for (std::size_t t = 0; t < idx.size() && d2[t] <= reach_sq; ++t) {
          const std::uint32_t j = idx[t];
          const std::uint32_t lj = label[j];
          if (lj == label[i] || std::find(seen.begin(), seen.end(), lj) != seen.end()) continue;
          const Eigen::Vector3d pj = cloud.positions.col(static_cast<Eigen::Index>(j));
          const Eigen::Vector3d nj = normals.col(static_cast<Eigen::Index>(j));
          if (normal_alignment(pi, pj, ni, nj) > options.max_normal_alignment) continue;
          seen.push_back(lj);
          const auto ii = static_cast<std::uint32_t>(i);
          proposals[b].push_back({d2[t], std::min(ii, j), std::max(ii, j)});
        }
      }
    });
  });
  std::vector<BridgeCandidate> all;
  for (auto& p : proposals) all.insert(all.end(), p.begin(), p.end());
  std::sort(all.begin(), all.end());
  std::size_t bridges = 0;
  for (const auto& b : all) {
    if (sets.unite(b.u, b.v)) {
      tree_u.push_back(b.u);
      tree_v.push_back(b.v);
      ++bridges;
    }
  }
  return bridges;
}

}  // namespace

namespace detail {

bool spanning_forest_signs(const UndirectedEdges& edges, const std::vector<std::uint64_t>& keys,
                           const Eigen::Matrix3Xd& normals, std::size_t light, int threads, std::vector<std::uint8_t>& in_tree,
                           std::vector<std::int8_t>& sign, std::vector<std::uint32_t>& component) {
  const auto n = static_cast<std::size_t>(normals.cols());
  if (keys.size() != edges.size() || n >= (std::size_t{1} << 31) || edges.size() > kSlotMask) {
    throw Error(ErrorCode::kInvalidArgument, "spanning_forest_signs: one key per edge, < 2^31 points and < 2^33 edges");
  }
  std::vector<std::uint32_t> weight(keys.size());
  for (std::size_t e = 0; e < keys.size(); ++e) {
    if (keys[e] != kNoKey && ((keys[e] & 0xffffffffu) != e || (keys[e] >> 63) != 0)) {
      throw Error(ErrorCode::kInvalidArgument,
                  "spanning_forest_signs: key " + std::to_string(e) + " does not end in its index or has a negative weight");
    }
    weight[e] = keys[e] == kNoKey ? kNoWeight : static_cast<std::uint32_t>(keys[e] >> 32);
  }
  SpanningForest forest = grow_forest(EdgeListSource(edges, weight), normals, n, light, threads);
  in_tree.assign(edges.size(), 0);
  for (std::size_t e = 0; e < edges.size(); ++e) in_tree[e] = test_bit(forest.in_tree, e) ? 1 : 0;
  if (forest.zero_dot) return false;
  parity_signs(forest, threads, sign, component);
  return true;
}

void orientation_forest(const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals, const KnnGraph& graph,
                        std::size_t k, double max_alignment, std::size_t block_rows, int threads,
                        std::vector<std::uint64_t>& keys, std::vector<std::uint8_t>& in_tree) {
  if (block_rows < 64 || block_rows > 65536 || block_rows % 64 != 0) {
    throw Error(ErrorCode::kInvalidArgument, "orientation_forest: block_rows must be a multiple of 64 in [64, 65536]");
  }
  if (static_cast<std::size_t>(normals.cols()) != graph.size() || positions.cols() != normals.cols() || k > graph.k ||
      graph.size() >= (std::size_t{1} << 31)) {
    throw Error(ErrorCode::kInvalidArgument, "orientation_forest: mismatched sizes");
  }
  GraphEdges g(graph, k, positions, normals, max_alignment, threads);
  const SpanningForest forest = grow_forest_blocks(g, normals, block_rows, threads);
  keys.clear();
  in_tree.clear();
  g.for_edges(0, graph.size(), false, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t bit) {
    const std::uint64_t e = keys.size();
    keys.push_back(g.is_kept(bit) ? std::uint64_t{g.weight_bits(u, v)} << 32 | e : kNoKey);
    in_tree.push_back(test_bit(forest.in_tree, bit) ? 1 : 0);
  });
}

Eigen::Matrix3Xd normalized_normals(const PointCloud& cloud, const char* what) {
  if (!cloud.has_normals()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": the cloud has no normals");
  }
  Eigen::Matrix3Xd out(3, cloud.normals.cols());
  for (Eigen::Index j = 0; j < cloud.normals.cols(); ++j) {
    const Eigen::Vector3d v = cloud.normals.col(j);
    const double len = v.norm();
    if (!std::isfinite(len) || !(len > 0.0)) {
      throw Error(ErrorCode::kInvalidArgument,
                  std::string(what) + ": normal of point " + std::to_string(j) + " is zero or not finite");
    }
    out.col(j) = v / len;
  }
  return out;
}

}  // namespace detail

OrientResult orient_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const OrientOptions& options) {
  const std::size_t n = cloud.size();
  OrientResult result;
  // The unit normals, oriented in place at step 5: read as `normals` until then.
  result.normals = detail::normalized_normals(cloud, "orient_normals");
  const Eigen::Matrix3Xd& normals = result.normals;
  if (graph.size() != n) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: kNN graph has " + std::to_string(graph.size()) +
                                                 " rows for " + std::to_string(n) + " points");
  }
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: k must be at least 2, got " + std::to_string(options.k));
  }
  if (n >= (std::size_t{1} << 31)) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: more than 2^31 points");
  }
  // The first k entries of each row are the k-nearest graph (KnnGraph's prefix property).
  const std::size_t stride = graph.k;
  const std::size_t k = std::min(options.k, stride);
  if (!(options.max_normal_alignment >= 0.0 && options.max_normal_alignment <= 1.0)) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: max_normal_alignment must be in [0, 1]");
  }
  if (!(options.bridge_factor >= 0.0) || !std::isfinite(options.bridge_factor)) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: bridge_factor must be finite and ≥ 0");
  }
  report(options.progress, "orient", 0.0);
  const Eigen::Matrix3Xd& pos = cloud.positions;
  auto col = [](const Eigen::Matrix3Xd& m, std::uint32_t i) { return m.col(static_cast<Eigen::Index>(i)); };

  result.component.assign(n, 0);
  if (n == 0) {
    report(options.progress, "orient", 1.0);
    return result;
  }
  const int threads = options.threads;
  auto parallel_points = [&](auto&& body) {
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) body(i);
      });
    });
  };

  // Each point's squared k-th-neighbour distance, re-evaluated from the positions and
  // rounded to float as knn_graph stores it (the graph's distances are not read).
  auto kth_sq = [&](std::uint32_t i) {
    return k == 0 ? 1.0f : static_cast<float>(knn_dist_sq(pos.col(i).data(), pos.col(graph.indices[i * stride + k - 1]).data()));
  };

  // 1. The symmetrised kNN graph, read off the rows; which edges may enter the tree.
  GraphEdges g(graph, k, pos, normals, options.max_normal_alignment, threads);
  // 2. The minimum spanning forest of the kept edges under the Kruskal keys (weight,
  //    symmetric_edges' order), by filter rounds of parallel Borůvka, which give exactly
  //    Kruskal's forest (distinct keys), with the signs of Hoppe's propagation carried along
  //    as parities.
  report(options.progress, "orient", 0.3);
  SpanningForest forest = grow_forest_blocks(g, normals, kBlockRows, threads);
  report(options.progress, "orient", 0.5);

  // Tree edges as lists (bridges are appended), for the bridge step and the tree walk.
  std::vector<std::uint32_t> tree_u, tree_v;
  auto list_tree = [&] {
    tree_u.reserve(forest.tree_edges);
    tree_v.reserve(forest.tree_edges);
    g.for_edges(0, n, true, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t bit) {
      if (!test_bit(forest.in_tree, bit)) return;
      tree_u.push_back(u);
      tree_v.push_back(v);
    });
  };
  bool walk_tree = forest.zero_dot;
  if (walk_tree) list_tree();

  // 3. Bridge kNN components that continue one surface: the closest tangential pair
  //    between two components, when close relative to the local spacing.
  if (forest.tree_edges + 1 < n && options.bridge_factor > 0.0) {
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[forest.comp[i]];
    const std::uint32_t most = *std::max_element(size.begin(), size.end());
    const auto tied = std::count(size.begin(), size.end(), most);
    std::vector<std::uint32_t>().swap(size);
    std::optional<DisjointSets> sets;
    if (tied > 1) {
      // Several largest components: the one kept from proposing is chosen by union–find
      // representative, so rebuild the sets exactly as Kruskal's scan merged them (the tree
      // edges in key order).
      std::vector<std::uint64_t> tree_keys;
      tree_keys.reserve(forest.tree_edges);
      g.for_edges(0, n, true, [&](std::uint64_t slot, std::uint32_t u, std::uint32_t v, std::size_t bit) {
        if (test_bit(forest.in_tree, bit)) tree_keys.push_back(make_key(g.weight_bits(u, v), slot));
      });
      std::sort(tree_keys.begin(), tree_keys.end());
      sets.emplace(n);
      for (const std::uint64_t key : tree_keys) {
        std::uint32_t u = 0, v = 0;
        g.endpoints(key & kSlotMask, u, v);
        sets->unite(u, v);
      }
    } else {
      sets.emplace(forest.comp);
    }
    const std::size_t before = tree_u.size();
    const std::vector<std::uint32_t> index_order;  // empty: the points are in index order
    result.bridges = bridge_components(cloud, normals, kth_sq, k, options, graph.order.size() == n ? graph.order : index_order,
                                       *sets, tree_u, tree_v);
    // Merge the parities across the bridges: a union–find with parity over the trees'
    // representatives (few bridges, sequential).
    if (result.bridges > 0) {
      std::vector<std::uint32_t> up(n);
      std::iota(up.begin(), up.end(), 0u);
      std::vector<std::uint8_t> up_parity(n, 0);
      auto find = [&](std::uint32_t x, std::uint8_t& p) {
        p = 0;
        std::uint32_t r = x;
        while (up[r] != r) {
          p ^= up_parity[r];
          r = up[r];
        }
        // Compress: every node on the path points at r with its own parity to r.
        std::uint8_t q = p;
        while (up[x] != x) {
          const std::uint32_t nx = up[x];
          const std::uint8_t px = up_parity[x];
          up[x] = r;
          up_parity[x] = q;
          q ^= px;
          x = nx;
        }
        return r;
      };
      for (std::size_t t = before; t < tree_u.size(); ++t) {
        const std::uint32_t a = tree_u[t], b = tree_v[t];
        bool zero = false;
        const std::uint8_t flip = flips_across(normals, a, b, zero);
        if (zero) walk_tree = true;
        std::uint8_t pa = 0, pb = 0;
        const std::uint32_t ra = find(forest.comp[a], pa), rb = find(forest.comp[b], pb);
        if (ra == rb) continue;  // cannot happen: bridges join different components
        up[rb] = ra;
        up_parity[rb] = static_cast<std::uint8_t>(flip ^ forest.parity[a] ^ forest.parity[b] ^ pa ^ pb);
      }
      for (std::uint32_t c = 0; c < n; ++c) {
        std::uint8_t p = 0;
        if (forest.comp[c] == c) find(c, p);
      }
      parallel_points([&](std::size_t i) {
        const std::uint32_t c = forest.comp[i];
        forest.parity[i] ^= up_parity[c];
        forest.comp[i] = up[c];
      });
      if (walk_tree && before == 0) {
        // The tree walk needs the forest's own edges too (listed before the bridges).
        std::vector<std::uint32_t> bu(tree_u.begin(), tree_u.end()), bv(tree_v.begin(), tree_v.end());
        tree_u.clear();
        tree_v.clear();
        list_tree();
        tree_u.insert(tree_u.end(), bu.begin(), bu.end());
        tree_v.insert(tree_v.end(), bv.begin(), bv.end());
      }
    }
  }
  report(options.progress, "orient", 0.6);

  // 4. Signs from one root per component (the lowest index): a child is flipped when its
  //    normal disagrees with its parent's (Hoppe §3.3), i.e. sign = its parity relative to
  //    the root's. Components are numbered in order of their roots (in result.component
  //    until step 6 ranks them).
  std::vector<std::int8_t> sign(n, 0);
  std::vector<std::uint32_t>& comp_of = result.component;
  std::size_t comps = 0;
  if (!walk_tree) {
    comps = parity_signs(forest, threads, sign, comp_of);
  } else {
    // Exactly perpendicular normals on a tree edge: walk the tree from each root.
    std::vector<std::uint32_t> offset(n + 1, 0), adj(2 * tree_u.size());
    for (std::size_t t = 0; t < tree_u.size(); ++t) {
      ++offset[tree_u[t] + 1];
      ++offset[tree_v[t] + 1];
    }
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::size_t t = 0; t < tree_u.size(); ++t) {
      adj[fill[tree_u[t]]++] = tree_v[t];
      adj[fill[tree_v[t]]++] = tree_u[t];
    }
    std::vector<std::uint32_t> queue;
    queue.reserve(n);
    for (std::uint32_t root = 0; root < n; ++root) {
      if (sign[root] != 0) continue;
      const auto c = static_cast<std::uint32_t>(comps++);
      sign[root] = 1;
      comp_of[root] = c;
      queue.clear();
      queue.push_back(root);
      for (std::size_t head = 0; head < queue.size(); ++head) {
        const std::uint32_t p = queue[head];
        const Eigen::Vector3d np = static_cast<double>(sign[p]) * col(normals, p);
        for (std::uint32_t a = offset[p]; a < offset[p + 1]; ++a) {
          const std::uint32_t q = adj[a];
          if (sign[q] != 0) continue;
          sign[q] = np.dot(col(normals, q)) < 0.0 ? -1 : 1;
          comp_of[q] = c;
          queue.push_back(q);
        }
      }
    }
  }
  forest = SpanningForest{};
  std::vector<std::uint32_t>().swap(tree_u);
  std::vector<std::uint32_t>().swap(tree_v);
  report(options.progress, "orient", 0.7);

  // 4b. Local repair: a point whose graph edges, weighted by |n_i·n_j|, mostly disagree with
  //     it was reached through one bad tree edge (a noisy normal near 90°); flip it. Jacobi
  //     sweeps (all points read the previous signs) keep this independent of the thread
  //     count; a few sweeps suffice because wrong points are isolated.
  const std::optional<std::size_t> disagreeing = repair_signs(g, pos, normals, threads, sign);
  // 4c. Patch repair: a patch reached through one bad tree edge is cut off from the rest by
  //     disagreeing edges only; flip it when they outweigh the agreeing ones.
  bool any_disagreeing = true;
  result.repaired_patches = repair_patches(g, normals, threads, sign, disagreeing, any_disagreeing);
  report(options.progress, "orient", 0.8);

  // 5. Outward vote per component. By the divergence theorem the flux ∮ n·(p − c) dA of a
  //    closed surface is 3·volume > 0 for outward normals; the area element of a sample is
  //    taken ∝ its squared k-th-neighbour distance so uneven density does not bias it.
  std::vector<Eigen::Vector3d> centroid(comps, Eigen::Vector3d::Zero());
  std::vector<std::size_t> count(comps, 0);
  for (std::size_t i = 0; i < n; ++i) {
    centroid[comp_of[i]] += col(pos, static_cast<std::uint32_t>(i));
    ++count[comp_of[i]];
  }
  for (std::size_t c = 0; c < comps; ++c) centroid[c] /= static_cast<double>(count[c]);
  std::vector<double> flux(comps, 0.0), flux_abs(comps, 0.0);
  std::vector<Eigen::Vector3d> mean_normal(comps, Eigen::Vector3d::Zero());
  for (std::size_t i = 0; i < n; ++i) {
    const auto ii = static_cast<std::uint32_t>(i);
    const std::uint32_t c = comp_of[i];
    const double area = static_cast<double>(kth_sq(ii));
    const Eigen::Vector3d ni = static_cast<double>(sign[i]) * col(normals, ii);
    const double f = area * ni.dot(col(pos, ii) - centroid[c]);
    flux[c] += f;
    flux_abs[c] += std::abs(f);
    mean_normal[c] += area * ni;
  }
  std::vector<std::int8_t> comp_flip(comps, 1);
  for (std::size_t c = 0; c < comps; ++c) {
    if (std::abs(flux[c]) > kMinFluxShare * flux_abs[c]) {
      comp_flip[c] = flux[c] < 0.0 ? -1 : 1;
    } else {
      // A flat open sheet has no inside: point the mean normal along + of its dominant axis.
      Eigen::Index axis = 0;
      mean_normal[c].cwiseAbs().maxCoeff(&axis);
      comp_flip[c] = mean_normal[c](axis) < 0.0 ? -1 : 1;
    }
  }
  detail::with_threads(threads, [&] {
    result.flipped = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, 8192), std::size_t{0},
        [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            sign[i] = static_cast<std::int8_t>(sign[i] * comp_flip[comp_of[i]]);
            if (sign[i] < 0) {
              result.normals.col(static_cast<Eigen::Index>(i)) *= -1.0;
              ++acc;
            }
          }
          return acc;
        },
        std::plus<>());
  });

  // 6. Component ids: by size, descending; ties by the lowest point index (= root order).
  std::vector<std::uint32_t> order(comps);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return count[a] > count[b]; });
  std::vector<std::uint32_t> rank(comps);
  for (std::uint32_t r = 0; r < comps; ++r) rank[order[r]] = r;
  parallel_points([&](std::size_t i) { result.component[i] = rank[result.component[i]]; });
  result.components = comps;

  // 7. Consistency check: kept (tangential) graph edges whose oriented normals disagree.
  //    On an orientable surface the repair leaves few, scattered ones; a Möbius strip keeps
  //    a seam of them across its width that no choice of signs removes. The seam is found as
  //    the largest connected cluster of their endpoints (linked by bad or kept edges), which
  //    grows with the strip's width in samples while noise clusters stay a few points.
  //    (Components are compared by rank now, which is the same partition.)
  //    A bad edge is a disagreeing one under the final signs, and when the patch repair found
  //    no disagreeing edge it changed nothing, nor did step 5 within a component: then there
  //    is none to look for.
  const std::vector<std::uint32_t>& rank_of = result.component;
  std::vector<std::uint8_t> marked(any_disagreeing ? n : 0, 0);
  if (any_disagreeing) result.inconsistent_edges = g.count_blocks([&](std::size_t s0, std::size_t s1) {
    std::size_t acc = 0;
    g.for_edges(s0, s1, true, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t) {
      if (rank_of[u] != rank_of[v]) return;
      // Clear disagreement only (> 120°): a lone normal near 90° to its neighbours is
      // noise. And clearly tangential edges only: across a thin wall, correctly oriented
      // normals are antiparallel too, but such an edge leaves the tangent planes; a seam
      // edge does not.
      const Eigen::Vector3d nu = result.normals.col(u), nv = result.normals.col(v);
      if (nu.dot(nv) < -0.5 && normal_alignment(pos.col(u), pos.col(v), nu, nv) < kSeamMaxAlignment) {
        std::atomic_ref<std::uint8_t>(marked[u]).store(1, std::memory_order_relaxed);
        std::atomic_ref<std::uint8_t>(marked[v]).store(1, std::memory_order_relaxed);
        ++acc;
      }
    });
    return acc;
  });
  std::vector<std::size_t> seam(comps, 0);  // by rank
  if (result.inconsistent_edges > 0) {
    // A bad edge is kept and marks both its ends, so "bad or kept between marked points" is
    // "kept between marked points".
    ConcurrentSets clusters(n, threads);
    g.for_blocks([&](std::size_t s0, std::size_t s1) {
      g.for_edges(s0, s1, true, [&](std::uint64_t, std::uint32_t u, std::uint32_t v, std::size_t) {
        if (marked[u] && marked[v]) clusters.unite(u, v);
      });
    });
    const std::vector<std::uint32_t> root = std::move(clusters).roots(threads);
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[root[i]];
    for (std::uint32_t i = 0; i < n; ++i) {
      if (marked[i]) seam[rank_of[i]] = std::max<std::size_t>(seam[rank_of[i]], size[root[i]]);
    }
  }
  for (std::size_t c = 0; c < comps; ++c) {
    const auto by_size = static_cast<std::size_t>(std::ceil(kMinSeamSqrtShare * std::sqrt(static_cast<double>(count[c]))));
    const std::size_t min_seam = std::max({kMinSeamPoints, 2 * k, by_size});
    result.largest_seam = std::max(result.largest_seam, seam[rank[c]]);
    if (seam[rank[c]] >= min_seam) result.non_orientable_components.push_back(rank[c]);
  }
  std::sort(result.non_orientable_components.begin(), result.non_orientable_components.end());
  result.orientable = result.non_orientable_components.empty();
  report(options.progress, "orient", 1.0);
  return result;
}

OrientResult orient_normals(const PointCloud& cloud, const OrientOptions& options) {
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: k must be at least 2, got " + std::to_string(options.k));
  }
  validate(cloud, "orient_normals");
  detail::normalized_normals(cloud, "orient_normals");
  report(options.progress, "knn", 0.0);
  const KnnIndex index(cloud.positions, options.threads);
  const KnnGraph graph = knn_graph(index, {.k = options.k, .threads = options.threads});
  report(options.progress, "knn", 1.0);
  return orient_normals_with_graph(cloud, graph, options);
}

}  // namespace tessera
