// Normal orientation (DESIGN.md §1; Hoppe, DeRose, Duchamp, McDonald, Stuetzle 1992, §3.3):
// propagate a sign along a minimum spanning tree of the symmetrised kNN graph, one root per
// connected component, then turn each component outward by a global vote.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <optional>
#include <string>

#include "core/parallel.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/graph.hpp"

namespace tessera {

namespace {

constexpr std::uint64_t kNoKey = std::numeric_limits<std::uint64_t>::max();
// Per-edge float weight bits (non-negative floats order like their bits); all ones (a NaN
// pattern no weight takes) marks an edge left out of the spanning tree.
constexpr std::uint32_t kNoWeight = std::numeric_limits<std::uint32_t>::max();
using EdgeWeights = std::vector<std::uint32_t, UninitializedAllocator<std::uint32_t>>;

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

// Union–find shared by threads. A root is only ever hooked (by compare-and-swap) under a
// smaller index, so every set's root is its lowest member whatever order the unions run
// in: partition and roots do not depend on the thread count.
class ConcurrentSets {
 public:
  ConcurrentSets(std::size_t n, int threads) : parent_(n) {
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) parent_[i] = static_cast<std::uint32_t>(i);
      });
    });
  }
  std::uint32_t find(std::uint32_t x) {
    for (;;) {
      const std::uint32_t p = at(x).load(std::memory_order_relaxed);
      if (p == x) return x;
      const std::uint32_t g = at(p).load(std::memory_order_relaxed);
      if (g == p) return p;
      // Path halving: g stays an ancestor of x for good (roots get hooked, never unhooked).
      at(x).store(g, std::memory_order_relaxed);
      x = g;
    }
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    for (;;) {
      a = find(a);
      b = find(b);
      if (a == b) return;
      if (a < b) std::swap(a, b);
      std::uint32_t expected = a;
      if (at(a).compare_exchange_weak(expected, b, std::memory_order_relaxed)) return;
    }
  }
  /// Each point's root (its set's lowest member); call after all unions.
  std::vector<std::uint32_t> roots(int threads) {
    std::vector<std::uint32_t> root(parent_.size());
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, root.size(), 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) root[i] = find(static_cast<std::uint32_t>(i));
      });
    });
    return root;
  }

 private:
  std::atomic_ref<std::uint32_t> at(std::uint32_t i) { return std::atomic_ref<std::uint32_t>(parent_[i]); }
  std::vector<std::uint32_t> parent_;
};

// Keeps the keys for which keep(key) holds, in their order (block-wise parallel compaction
// into an array of the survivors' size, so the input's memory is released). Call inside
// an arena (detail::with_threads).
template <class Keep>
void compact_keys(std::vector<std::uint64_t>& keys, Keep keep) {
  constexpr std::size_t kBlock = 1 << 14;
  const std::size_t m = keys.size();
  const std::size_t blocks = (m + kBlock - 1) / kBlock;
  std::vector<std::size_t> at(blocks + 1, 0);
  tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
    std::size_t c = 0;
    for (std::size_t t = b * kBlock; t < std::min(m, (b + 1) * kBlock); ++t) c += keep(keys[t]) ? 1 : 0;
    at[b + 1] = c;
  });
  for (std::size_t b = 0; b < blocks; ++b) at[b + 1] += at[b];
  std::vector<std::uint64_t> out(at[blocks]);
  tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
    std::size_t o = at[b];
    for (std::size_t t = b * kBlock; t < std::min(m, (b + 1) * kBlock); ++t) {
      if (keep(keys[t])) out[o++] = keys[t];
    }
  });
  keys.swap(out);
}

// The spanning forest grown so far, with Hoppe's sign propagation folded in: comp[i] is
// the representative of i's tree and parity[i] = 1 when propagation along the tree gives i
// the sign opposite to its representative's. Propagation across an edge keeps the sign when
// n_u·n_v > 0 and flips it when < 0, a relation symmetric in u, v, so the signs do not
// depend on which end is nearer the root; exactly perpendicular normals (n_u·n_v = 0) make
// the child +1 whatever its parent, which is not a parity: `zero_dot` then asks for the
// tree walk instead.
struct SpanningForest {
  std::vector<std::uint32_t> comp;
  std::vector<std::uint8_t> parity;
  std::vector<std::uint32_t> up;  // hook words (target | parity bit) of Borůvka's rounds
  std::vector<std::uint8_t> in_tree;  // per edge
  std::size_t tree_edges = 0;
  bool zero_dot = false;
};

// 1 when the propagated sign flips across (a, b), 0 when it is kept; `zero` set when the
// normals are exactly perpendicular (or the product is not a number).
inline std::uint8_t flips_across(const Eigen::Matrix3Xd& normals, std::uint32_t a, std::uint32_t b, bool& zero) {
  const Eigen::Vector3d na = normals.col(static_cast<Eigen::Index>(a));
  const double d = na.dot(normals.col(static_cast<Eigen::Index>(b)));
  zero = !(d < 0.0) && !(d > 0.0);
  return d < 0.0 ? 1 : 0;
}

// One candidate edge between two trees: its Kruskal key, the trees' current
// representatives a and b, in b's top bit whether the propagated sign flips from a's
// representative to b's across it, and in a's top bit whether its normals are exactly
// perpendicular (see SpanningForest).
struct Arc {
  std::uint64_t key;
  std::uint32_t a_zero;
  std::uint32_t b_rel;
};

constexpr std::uint32_t kParityBit = 1u << 31;  // n < 2^31 (checked by the caller)
constexpr std::uint32_t kIndexMask = kParityBit - 1;

// Walks i's hook chain to its root, composing the parities (hook word: target | parity).
inline std::uint32_t chain_root(const std::vector<std::uint32_t>& up, std::uint32_t i, std::uint8_t& parity) {
  std::uint32_t p = 0;
  for (std::uint32_t h = up[i]; (h & kIndexMask) != i; h = up[i]) {
    p ^= h;
    i = h & kIndexMask;
  }
  parity = static_cast<std::uint8_t>(p >> 31);
  return i;
}

// Adds to `forest` the minimum spanning forest edges among the keys with lo ≤ key < hi
// (Kruskal keys: weight bits << 32 | edge index, all distinct; keys[e] is edge e's) by
// Borůvka's rounds (Borůvka 1926; the parallel form of Chung & Condon 1996): every tree
// takes its lightest outgoing edge, all those are added at once and the trees they join are
// merged by pointer jumping. With distinct keys the minimum spanning forest is unique, so
// this is exactly the forest Kruskal's scan of the sorted keys gives, for any thread count;
// called for the light keys and then the heavy ones it is filter-Kruskal's forest (edges
// inside a tree of the light forest are dropped first). Only the current trees and the
// arcs between them are visited in a round (arcs carry their trees' representatives), so
// the rounds shrink with the forest.
void boruvka(const EdgeWeights& weight, std::uint64_t lo, std::uint64_t hi, const UndirectedEdges& edges,
             const Eigen::Matrix3Xd& normals, SpanningForest& forest, int threads) {
  const std::size_t n = forest.comp.size();
  std::vector<std::uint32_t>& comp = forest.comp;
  std::vector<std::uint8_t>& parity = forest.parity;
  std::vector<std::uint32_t>& up = forest.up;
  constexpr std::size_t kBlock = 1 << 14;
  std::atomic<bool> zero_dot{false};
  std::vector<std::uint64_t> best(n, kNoKey);
  // The lightest arc of every tree: an atomic minimum, so independent of the order.
  auto offer = [&](std::uint32_t c, std::uint64_t key) {
    std::atomic_ref<std::uint64_t> slot(best[c]);
    std::uint64_t cur = slot.load(std::memory_order_relaxed);
    while (key < cur && !slot.compare_exchange_weak(cur, key, std::memory_order_relaxed)) {
    }
  };
  detail::with_threads(threads, [&] {
    // Arcs between different trees, relabelled to the trees' representatives: counted per
    // block, then written (no per-block buffers left behind in the heap).
    std::vector<Arc, UninitializedAllocator<Arc>> arcs;
    {
      const std::size_t m = weight.size();
      const std::size_t blocks = (m + kBlock - 1) / kBlock;
      std::vector<std::size_t> at(blocks + 1, 0);
      auto wanted = [&](std::size_t e) {
        if (weight[e] == kNoWeight) return false;
        const std::uint64_t key = std::uint64_t{weight[e]} << 32 | e;
        return key >= lo && key < hi && comp[edges.u[e]] != comp[edges.v[e]];
      };
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
        std::size_t c = 0;
        for (std::size_t e = b * kBlock; e < std::min(m, (b + 1) * kBlock); ++e) c += wanted(e) ? 1 : 0;
        at[b + 1] = c;
      });
      for (std::size_t b = 0; b < blocks; ++b) at[b + 1] += at[b];
      arcs.resize(at[blocks]);
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
        std::size_t o = at[b];
        for (std::size_t e = b * kBlock; e < std::min(m, (b + 1) * kBlock); ++e) {
          if (!wanted(e)) continue;
          const std::uint64_t key = std::uint64_t{weight[e]} << 32 | e;
          const std::uint32_t u = edges.u[e], v = edges.v[e];
          const std::uint32_t cu = comp[u], cv = comp[v];
          bool zero = false;
          const std::uint32_t rel = flips_across(normals, u, v, zero) ^ parity[u] ^ parity[v];
          arcs[o++] = {key, cu | (zero ? kParityBit : 0u), cv | (rel << 31)};
          offer(cu, key);
          offer(cv, key);
        }
      });
    }
    if (arcs.empty()) return;
    // Trees with an arc, ascending.
    std::vector<std::uint32_t> reps;
    for (std::uint32_t c = 0; c < n; ++c) {
      if (best[c] != kNoKey) reps.push_back(c);
    }
    while (!arcs.empty()) {
      // Each tree hooks onto the tree across its lightest arc (found by that arc: keys are
      // distinct); of two trees that chose the same arc the lower one stays a root, so the
      // hooks form a forest.
      const std::size_t added = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, arcs.size(), 8192), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t t = r.begin(); t != r.end(); ++t) {
              const Arc& arc = arcs[t];
              const std::uint32_t a = arc.a_zero & kIndexMask, b = arc.b_rel & kIndexMask, rel = arc.b_rel & kParityBit;
              const bool a_picks = best[a] == arc.key, b_picks = best[b] == arc.key;
              if (!a_picks && !b_picks) continue;
              if (a_picks && (!b_picks || a > b)) {
                up[a] = b | rel;
              } else {
                up[b] = a | rel;
              }
              forest.in_tree[static_cast<std::size_t>(arc.key & 0xffffffffu)] = 1;
              if (arc.a_zero & kParityBit) zero_dot.store(true, std::memory_order_relaxed);
              ++acc;
            }
            return acc;
          },
          std::plus<>());
      forest.tree_edges += added;
      // Pointer jumping to the hook trees' roots, composing the parities on the way. A hook
      // word holds target and parity together, so any word read is a consistent pair and the
      // in-place updates reach the same fixed point for any interleaving.
      for (bool changed = true; changed;) {
        changed = tbb::parallel_reduce(
            tbb::blocked_range<std::size_t>(0, reps.size(), 4096), false,
            [&](const tbb::blocked_range<std::size_t>& r, bool acc) {
              for (std::size_t s = r.begin(); s != r.end(); ++s) {
                const std::uint32_t c = reps[s];
                std::atomic_ref<std::uint32_t> mine(up[c]);
                const std::uint32_t h = mine.load(std::memory_order_relaxed);
                const std::uint32_t t = h & kIndexMask;
                if (t == c) continue;
                const std::uint32_t ht = std::atomic_ref<std::uint32_t>(up[t]).load(std::memory_order_relaxed);
                if ((ht & kIndexMask) == t) continue;
                mine.store((ht & kIndexMask) | ((h ^ ht) & kParityBit), std::memory_order_relaxed);
                acc = true;
              }
              return acc;
            },
            [](bool x, bool y) { return x || y; });
      }
      // Trees still roots (one without an arc this round never gets one again).
      std::vector<std::uint32_t> next_reps;
      for (const std::uint32_t c : reps) {
        if (best[c] != kNoKey && (up[c] & kIndexMask) == c) next_reps.push_back(c);
        best[c] = kNoKey;
      }
      reps.swap(next_reps);
      if (added == 0) break;
      // Arcs now inside one tree can never be chosen again; the others move to the roots and
      // are offered for the next round. Compacted in place per block, then the blocks are
      // moved down in order (each lands at or below its own start: no second array).
      const std::size_t m = arcs.size();
      const std::size_t blocks = (m + kBlock - 1) / kBlock;
      std::vector<std::size_t> at(blocks + 1, 0);
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
        std::size_t o = b * kBlock;
        for (std::size_t t = b * kBlock; t < std::min(m, (b + 1) * kBlock); ++t) {
          const Arc arc = arcs[t];
          const std::uint32_t ha = up[arc.a_zero & kIndexMask], hb = up[arc.b_rel & kIndexMask];
          const std::uint32_t a = ha & kIndexMask, bb = hb & kIndexMask;
          if (a == bb) continue;
          arcs[o++] = {arc.key, a | (arc.a_zero & kParityBit), bb | ((arc.b_rel ^ ha ^ hb) & kParityBit)};
          offer(a, arc.key);
          offer(bb, arc.key);
        }
        at[b + 1] = o - b * kBlock;
      });
      for (std::size_t b = 0; b < blocks; ++b) {
        const std::size_t count = at[b + 1];
        at[b + 1] = at[b] + count;
        std::copy_n(arcs.begin() + static_cast<std::ptrdiff_t>(b * kBlock), count, arcs.begin() + static_cast<std::ptrdiff_t>(at[b]));
      }
      arcs.resize(at[blocks]);
    }
  });
  if (zero_dot.load()) forest.zero_dot = true;
  // Every point's representative and parity: its hook chain (at most one hop per round).
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        std::uint8_t p = 0;
        comp[i] = chain_root(up, static_cast<std::uint32_t>(i), p);
        parity[i] = p;
      }
    });
  });
}

// The spanning forest of the kept edges (weight[e] = edge e's float weight bits, its key
// weight << 32 | e; kNoWeight = left out), the lightest ~`light` first (filter-Kruskal's
// split, see step 2 of orient_normals_with_graph).
SpanningForest grow_forest(const EdgeWeights& weight, const UndirectedEdges& edges, const Eigen::Matrix3Xd& normals,
                           std::size_t n, std::size_t light, int threads) {
  SpanningForest forest;
  forest.comp.resize(n);
  std::iota(forest.comp.begin(), forest.comp.end(), 0u);
  forest.parity.assign(n, 0);
  forest.up = forest.comp;
  forest.in_tree.assign(edges.size(), 0);
  // The pivot from a fixed sample of the keys (left-out ones sort last), so it depends only
  // on the keys; it only divides the work, the forest does not depend on it.
  const std::size_t m = weight.size();
  std::uint64_t pivot = kNoKey;
  if (m > light) {
    const std::size_t stride = std::max<std::size_t>(1, m / 8192);
    std::vector<std::uint64_t> sample;
    for (std::size_t e = 0; e < m; e += stride) sample.push_back(weight[e] == kNoWeight ? kNoKey : std::uint64_t{weight[e]} << 32 | e);
    const double share = static_cast<double>(light) / static_cast<double>(m);
    const auto at = std::min(sample.size() - 1, static_cast<std::size_t>(share * static_cast<double>(sample.size())));
    std::nth_element(sample.begin(), sample.begin() + static_cast<std::ptrdiff_t>(at), sample.end());
    pivot = sample[at];
  }
  boruvka(weight, 0, pivot, edges, normals, forest, threads);
  if (forest.tree_edges + 1 < n && pivot != kNoKey) boruvka(weight, pivot, kNoKey, edges, normals, forest, threads);
  std::vector<std::uint32_t>().swap(forest.up);
  return forest;
}

// Hoppe's propagated signs from each component's lowest point (+1), i.e. each point's
// parity relative to that root's; components numbered in order of their roots. Returns
// the number of components. Only for a forest without `zero_dot`.
std::size_t parity_signs(const SpanningForest& forest, int threads, std::vector<std::int8_t>& sign,
                         std::vector<std::uint32_t>& comp_of) {
  const std::size_t n = forest.comp.size();
  constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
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

// |n_i·ê|·|n_j·ê|: near 1 when the edge runs along both normals (two facing sheets),
// near 0 when it lies in both tangent planes (a walk along one surface).
double normal_alignment(const Eigen::Vector3d& pi, const Eigen::Vector3d& pj, const Eigen::Vector3d& ni,
                        const Eigen::Vector3d& nj) {
  const Eigen::Vector3d e = pj - pi;
  const double len_sq = e.squaredNorm();
  if (!(len_sq > 0.0)) return 0.0;
  return std::abs(ni.dot(e)) * std::abs(nj.dot(e)) / len_sq;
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

// Filter-Kruskal's first round takes about this many edges per point (a surface's spanning
// tree has one per point; the lightest two per point leave few trees to join).
constexpr std::size_t kLightEdgesPerPoint = 2;

// One neighbour in a point's incidence list, with the edge's vote weight.
struct Incidence {
  std::uint32_t neighbour;
  float weight;
};

// Every point's neighbours over `edges` (CSR: adj[offset[i] .. offset[i+1])), listed in
// ascending edge order: the order a serial scatter of the edges gives, which fixes the
// order of every per-point sum over them; each entry carries weight(e), evaluated once per
// edge. Fixed edge ranges are counted and scattered in parallel, range c's entries of a
// point placed after those of ranges < c, so the layout does not depend on how many ranges
// there are.
template <class Weight>
void incident_lists(const UndirectedEdges& edges, std::size_t n, int threads, Weight weight,
                    std::vector<std::uint32_t>& offset, std::vector<Incidence, UninitializedAllocator<Incidence>>& adj) {
  const std::size_t m = edges.size();
  const auto ranges = static_cast<std::size_t>(std::clamp(detail::resolve_threads(threads), 1, 8));
  const std::size_t per = (m + ranges - 1) / ranges;
  std::vector<std::uint32_t> at(ranges * n, 0);  // per range: counts, then write positions
  offset.assign(n + 1, 0);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(std::size_t{0}, ranges, [&](std::size_t c) {
      std::uint32_t* count = at.data() + c * n;
      for (std::size_t e = c * per; e < std::min(m, (c + 1) * per); ++e) {
        ++count[edges.u[e]];
        ++count[edges.v[e]];
      }
    });
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        std::uint32_t total = 0;
        for (std::size_t c = 0; c < ranges; ++c) total += at[c * n + i];
        offset[i + 1] = total;
      }
    });
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        std::uint32_t pos = offset[i];
        for (std::size_t c = 0; c < ranges; ++c) {
          const std::uint32_t count = at[c * n + i];
          at[c * n + i] = pos;
          pos += count;
        }
      }
    });
    adj.resize(offset[n]);
    tbb::parallel_for(std::size_t{0}, ranges, [&](std::size_t c) {
      std::uint32_t* fill = at.data() + c * n;
      for (std::size_t e = c * per; e < std::min(m, (c + 1) * per); ++e) {
        const std::uint32_t u = edges.u[e], v = edges.v[e];
        const float w = weight(e);
        adj[fill[u]++] = {v, w};
        adj[fill[v]++] = {u, w};
      }
    });
  });
}

void repair_signs(const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals, const UndirectedEdges& edges,
                  int threads, std::vector<std::int8_t>& sign) {
  const std::size_t n = sign.size();
  std::vector<std::uint32_t> offset;
  std::vector<Incidence, UninitializedAllocator<Incidence>> adj;
  // Every graph edge votes, discounted by how far it leaves the tangent planes (so a point
  // whose own edges were all dropped is still repaired by its neighbours).
  auto weight = [&](std::size_t e) {
    const std::uint32_t u = edges.u[e], v = edges.v[e];
    const Eigen::Vector3d nu = normals.col(u), nv = normals.col(v);
    const double align = normal_alignment(positions.col(u), positions.col(v), nu, nv);
    return static_cast<float>(nu.dot(nv) * (1.0 - align));
  };
  incident_lists(edges, n, threads, weight, offset, adj);
  std::vector<std::int8_t> next(n);
  for (int sweep = 0; sweep < kRepairSweeps; ++sweep) {
    std::size_t changed = 0;
    detail::with_threads(threads, [&] {
      changed = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, n, 4096), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t i = r.begin(); i != r.end(); ++i) {
              double vote = 0.0;
              for (std::uint32_t a = offset[i]; a < offset[i + 1]; ++a) {
                vote += sign[adj[a].neighbour] * static_cast<double>(adj[a].weight);
              }
              const double mine = sign[i] * vote;
              next[i] = mine < 0.0 ? static_cast<std::int8_t>(-sign[i]) : sign[i];
              acc += next[i] != sign[i] ? 1 : 0;
            }
            return acc;
          },
          std::plus<>());
    });
    sign.swap(next);
    if (changed == 0) break;
  }
}

// Pieces = components of the agreeing kept edges. Every kept edge between two pieces
// disagrees. Pieces other than the largest are visited by size (descending, ties by lowest
// point index) and flipped when the |n·n|-weighted vote of their boundary edges under the
// current signs is negative; sequential, so deterministic. A Möbius seam does not separate
// the strip, so it survives this and is reported in step 7. The pieces are found by the
// concurrent union–find, whose roots are each piece's lowest point.
std::size_t repair_patches(const Eigen::Matrix3Xd& normals, const UndirectedEdges& edges,
                           const std::vector<std::uint8_t>& kept, int threads, std::vector<std::int8_t>& sign) {
  const std::size_t n = sign.size();
  const std::size_t m = edges.size();
  std::size_t flipped_patches = 0;
  // When every kept edge agrees, each lies inside a piece and no piece has a boundary: the
  // passes below would stop at once, so that common case is settled by one count.
  std::size_t disagreeing = 0;
  detail::with_threads(threads, [&] {
    disagreeing = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, m, 8192), std::size_t{0},
        [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
          for (std::size_t e = r.begin(); e != r.end(); ++e) {
            if (!kept[e]) continue;
            const std::uint32_t u = edges.u[e], v = edges.v[e];
            const auto d = static_cast<float>(normals.col(u).dot(normals.col(v)));
            acc += sign[u] * sign[v] * d > 0.0f ? 0 : 1;
          }
          return acc;
        },
        std::plus<>());
  });
  if (disagreeing == 0) return 0;
  std::vector<float> dot(m, 0.0f);  // n_u·n_v of kept edges
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t e = r.begin(); e != r.end(); ++e) {
        if (kept[e]) dot[e] = static_cast<float>(normals.col(edges.u[e]).dot(normals.col(edges.v[e])));
      }
    });
  });
  for (int pass = 0; pass < 2; ++pass) {
    ConcurrentSets pieces(n, threads);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t e = r.begin(); e != r.end(); ++e) {
          if (!kept[e]) continue;
          const std::uint32_t u = edges.u[e], v = edges.v[e];
          if (sign[u] * sign[v] * dot[e] > 0.0f) pieces.unite(u, v);
        }
      });
    });
    const std::vector<std::uint32_t> root = pieces.roots(threads);
    // Boundary edges (kept, between two pieces), ascending.
    std::vector<std::uint64_t> boundary_edges(m);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t e = r.begin(); e != r.end(); ++e) {
          boundary_edges[e] = kept[e] && root[edges.u[e]] != root[edges.v[e]] ? e : kNoKey;
        }
      });
      compact_keys(boundary_edges, [](std::uint64_t e) { return e != kNoKey; });
    });
    if (boundary_edges.empty()) break;
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[root[i]];
    // Boundary edges per piece (CSR over piece roots, edge order kept).
    std::vector<std::uint32_t> offset(n + 1, 0);
    for (const std::uint64_t e : boundary_edges) {
      ++offset[root[edges.u[e]] + 1];
      ++offset[root[edges.v[e]] + 1];
    }
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    std::vector<std::uint32_t> boundary(offset[n]);
    {
      std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
      for (const std::uint64_t e : boundary_edges) {
        boundary[fill[root[edges.u[e]]]++] = static_cast<std::uint32_t>(e);
        boundary[fill[root[edges.v[e]]]++] = static_cast<std::uint32_t>(e);
      }
    }
    // Piece roots with a boundary, lowest member (= root) first, then by size.
    std::vector<std::uint32_t> order;
    for (const std::uint64_t e : boundary_edges) {
      order.push_back(root[edges.u[e]]);
      order.push_back(root[edges.v[e]]);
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
        const std::uint32_t u = edges.u[e], v = edges.v[e];
        const double su = sign[u] * (flip[root[u]] ? -1 : 1), sv = sign[v] * (flip[root[v]] ? -1 : 1);
        vote += su * sv * static_cast<double>(dot[e]);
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
// (`kth_sq`). Proposals are merged Kruskal-style by (distance, u, v), so the result is
// deterministic.
std::size_t bridge_components(const PointCloud& cloud, const Eigen::Matrix3Xd& normals, const std::vector<float>& kth_sq,
                              std::size_t k, const OrientOptions& options, DisjointSets& sets,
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
  const KnnIndex index(cloud.positions);
  const std::size_t kb = std::min(n, 2 * k + 2);
  std::vector<std::vector<BridgeCandidate>> proposals(n);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<std::uint32_t> idx, seen;
      std::vector<double> d2;
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        if (label[i] == largest_label) continue;
        const Eigen::Vector3d pi = cloud.positions.col(static_cast<Eigen::Index>(i));
        const Eigen::Vector3d ni = normals.col(static_cast<Eigen::Index>(i));
        const double reach = options.bridge_factor * std::sqrt(static_cast<double>(kth_sq[i]));
        const double reach_sq = reach * reach;
        index.knn(pi, kb, idx, d2);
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
          proposals[i].push_back({d2[t], std::min(ii, j), std::max(ii, j)});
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
  if (keys.size() != edges.size() || n >= (std::size_t{1} << 31)) {
    throw Error(ErrorCode::kInvalidArgument, "spanning_forest_signs: one key per edge and < 2^31 points");
  }
  EdgeWeights weight(keys.size());
  for (std::size_t e = 0; e < keys.size(); ++e) {
    if (keys[e] != kNoKey && (keys[e] & 0xffffffffu) != e) {
      throw Error(ErrorCode::kInvalidArgument, "spanning_forest_signs: key " + std::to_string(e) + " does not end in its index");
    }
    weight[e] = keys[e] == kNoKey ? kNoWeight : static_cast<std::uint32_t>(keys[e] >> 32);
  }
  SpanningForest forest = grow_forest(weight, edges, normals, n, light, threads);
  in_tree = forest.in_tree;
  if (forest.zero_dot) return false;
  parity_signs(forest, threads, sign, component);
  return true;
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
  const Eigen::Matrix3Xd normals = detail::normalized_normals(cloud, "orient_normals");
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

  OrientResult result;
  result.normals = normals;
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
  std::vector<float> kth_sq(n, 1.0f);
  if (k > 0) {
    parallel_points([&](std::size_t i) {
      kth_sq[i] = static_cast<float>(knn_dist_sq(pos.col(static_cast<Eigen::Index>(i)).data(), pos.col(graph.indices[i * stride + k - 1]).data()));
    });
  }

  // 1. Symmetrised kNN graph, weights, and the kept edges' Kruskal keys.
  const UndirectedEdges edges = symmetric_edges(graph, {.threads = threads, .k = k, .positions = &pos});
  const std::size_t m = edges.size();
  if (m >= std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: more than 2^32 graph edges");
  }
  EdgeWeights weight(m);
  // Hoppe's 1 − |n_i·n_j| plus the alignment penalty, so that walks along a sheet are
  // preferred to hops between sheets. Non-negative floats order like their bit patterns;
  // the edge index in the low bits breaks ties deterministically.
  auto edge_key = [&](std::size_t e, bool& keep) {
    const std::uint32_t u = edges.u[e], v = edges.v[e];
    const Eigen::Vector3d nu = col(normals, u), nv = col(normals, v);
    const double align = normal_alignment(col(pos, u), col(pos, v), nu, nv);
    keep = align <= options.max_normal_alignment;
    const double w = std::max(0.0, 1.0 - std::abs(nu.dot(nv)) + align);
    return (std::uint64_t{std::bit_cast<std::uint32_t>(static_cast<float>(w))} << 32) | e;
  };
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t e = r.begin(); e != r.end(); ++e) {
        bool keep = false;
        const std::uint64_t key = edge_key(e, keep);
        weight[e] = keep ? static_cast<std::uint32_t>(key >> 32) : kNoWeight;
      }
    });
  });
  // 2. The minimum spanning forest of the kept edges, filtered (Osipov, Sanders, Singler
  //    2009, "The filter-Kruskal minimum spanning tree algorithm"): the forest of the
  //    lightest ~kLightEdgesPerPoint·n edges first; of the rest only those joining two of
  //    its trees can still enter (Borůvka drops the others before its first round). Both
  //    by parallel Borůvka rounds, which give exactly Kruskal's forest (distinct keys), with
  //    the signs of Hoppe's propagation carried along as parities.
  report(options.progress, "orient", 0.3);
  SpanningForest forest = grow_forest(weight, edges, normals, n, kLightEdgesPerPoint * n, threads);
  std::vector<std::uint8_t> kept(m);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t e = r.begin(); e != r.end(); ++e) kept[e] = weight[e] != kNoWeight ? 1 : 0;
    });
  });
  EdgeWeights().swap(weight);
  report(options.progress, "orient", 0.5);

  // Tree edges as lists (bridges are appended), for the bridge step and the tree walk.
  std::vector<std::uint32_t> tree_u, tree_v;
  auto list_tree = [&] {
    tree_u.reserve(forest.tree_edges);
    tree_v.reserve(forest.tree_edges);
    for (std::size_t e = 0; e < m; ++e) {
      if (!forest.in_tree[e]) continue;
      tree_u.push_back(edges.u[e]);
      tree_v.push_back(edges.v[e]);
    }
  };
  bool walk_tree = forest.zero_dot;

  // 3. Bridge kNN components that continue one surface: the closest tangential pair
  //    between two components, when close relative to the local spacing.
  if (forest.tree_edges + 1 < n && options.bridge_factor > 0.0) {
    list_tree();
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[forest.comp[i]];
    const std::uint32_t most = *std::max_element(size.begin(), size.end());
    const auto tied = std::count(size.begin(), size.end(), most);
    std::optional<DisjointSets> sets;
    if (tied > 1) {
      // Several largest components: the one kept from proposing is chosen by union–find
      // representative, so rebuild the sets exactly as Kruskal's scan merged them (the tree
      // edges in key order).
      std::vector<std::uint64_t> tree_keys;
      tree_keys.reserve(forest.tree_edges);
      for (std::size_t e = 0; e < m; ++e) {
        bool keep = false;
        if (forest.in_tree[e]) tree_keys.push_back(edge_key(e, keep));
      }
      std::sort(tree_keys.begin(), tree_keys.end());
      sets.emplace(n);
      for (const std::uint64_t key : tree_keys) {
        const auto e = static_cast<std::size_t>(key & 0xffffffffu);
        sets->unite(edges.u[e], edges.v[e]);
      }
    } else {
      sets.emplace(forest.comp);
    }
    const std::size_t before = tree_u.size();
    result.bridges = bridge_components(cloud, normals, kth_sq, k, options, *sets, tree_u, tree_v);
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
    }
  }
  report(options.progress, "orient", 0.6);

  // 4. Signs from one root per component (the lowest index): a child is flipped when its
  //    normal disagrees with its parent's (Hoppe §3.3), i.e. sign = its parity relative to
  //    the root's. Components are numbered in order of their roots.
  std::vector<std::int8_t> sign(n, 0);
  std::vector<std::uint32_t> comp_of(n, 0);
  std::size_t comps = 0;
  if (!walk_tree) {
    comps = parity_signs(forest, threads, sign, comp_of);
  } else {
    // Exactly perpendicular normals on a tree edge: walk the tree from each root.
    if (tree_u.empty() && forest.tree_edges > 0) list_tree();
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
  repair_signs(pos, normals, edges, threads, sign);
  // 4c. Patch repair: a patch reached through one bad tree edge is cut off from the rest by
  //     disagreeing edges only; flip it when they outweigh the agreeing ones.
  result.repaired_patches = repair_patches(normals, edges, kept, threads, sign);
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
    const double area = static_cast<double>(kth_sq[i]);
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
  parallel_points([&](std::size_t i) { result.component[i] = rank[comp_of[i]]; });
  result.components = comps;

  // 7. Consistency check: kept (tangential) graph edges whose oriented normals disagree.
  //    On an orientable surface the repair leaves few, scattered ones; a Möbius strip keeps
  //    a seam of them across its width that no choice of signs removes. The seam is found as
  //    the largest connected cluster of their endpoints (linked by bad or kept edges), which
  //    grows with the strip's width in samples while noise clusters stay a few points.
  std::vector<std::uint8_t> marked(n, 0);
  std::vector<std::uint8_t> bad_edge(m, 0);
  detail::with_threads(threads, [&] {
    result.inconsistent_edges = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, m, 8192), std::size_t{0},
        [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
          for (std::size_t e = r.begin(); e != r.end(); ++e) {
            if (!kept[e]) continue;
            const std::uint32_t u = edges.u[e], v = edges.v[e];
            if (comp_of[u] != comp_of[v]) continue;
            // Clear disagreement only (> 120°): a lone normal near 90° to its neighbours is
            // noise. And clearly tangential edges only: across a thin wall, correctly oriented
            // normals are antiparallel too, but such an edge leaves the tangent planes; a seam
            // edge does not.
            const Eigen::Vector3d nu = result.normals.col(u), nv = result.normals.col(v);
            if (nu.dot(nv) < -0.5 && normal_alignment(pos.col(u), pos.col(v), nu, nv) < kSeamMaxAlignment) {
              bad_edge[e] = 1;
              std::atomic_ref<std::uint8_t>(marked[u]).store(1, std::memory_order_relaxed);
              std::atomic_ref<std::uint8_t>(marked[v]).store(1, std::memory_order_relaxed);
              ++acc;
            }
          }
          return acc;
        },
        std::plus<>());
  });
  std::vector<std::size_t> seam(comps, 0);
  if (result.inconsistent_edges > 0) {
    ConcurrentSets clusters(n, threads);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t e = r.begin(); e != r.end(); ++e) {
          if (bad_edge[e] || (kept[e] && marked[edges.u[e]] && marked[edges.v[e]])) clusters.unite(edges.u[e], edges.v[e]);
        }
      });
    });
    const std::vector<std::uint32_t> root = clusters.roots(threads);
    std::vector<std::uint32_t> size(n, 0);
    for (std::size_t i = 0; i < n; ++i) ++size[root[i]];
    for (std::uint32_t i = 0; i < n; ++i) {
      if (marked[i]) seam[comp_of[i]] = std::max<std::size_t>(seam[comp_of[i]], size[root[i]]);
    }
  }
  for (std::size_t c = 0; c < comps; ++c) {
    const auto by_size = static_cast<std::size_t>(std::ceil(kMinSeamSqrtShare * std::sqrt(static_cast<double>(count[c]))));
    const std::size_t min_seam = std::max({kMinSeamPoints, 2 * k, by_size});
    result.largest_seam = std::max(result.largest_seam, seam[c]);
    if (seam[c] >= min_seam) result.non_orientable_components.push_back(rank[c]);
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
