// Reconciling the local LDT fans into an oriented 2-manifold.
//
// Design. Every candidate edge (a, b) of the symmetric candidate graph has two directed
// slots, a→b in a's row and b→a in b's row; a slot holds the one face that uses that directed
// edge, or none. (Stored compactly: only the candidate triangles' own directed edges own
// storage from the start, about a quarter of the graph's; any other edge gets it when a face
// first uses it. See build_slots().) A face set is an oriented 2-manifold (with boundary) exactly when
//   (1) every directed edge is used by at most one face — then an undirected edge has at most
//       two faces and, if two, they traverse it in opposite directions (consistent
//       orientation; two overlapping "folded" triangles from a contended quad always repeat a
//       directed edge, so this also rejects overlaps), and
//   (2) the faces around every vertex form one fan (one path or one cycle in its link).
// The fans of §4.6 are oriented counter-clockwise about each vertex's normal, so the
// triangles that all three vertices see (the consistency rule) already satisfy (1); only
// (2) can fail there, where a neighbourhood disagreed.
// The pass is serial and greedy in a fixed order, hence deterministic:
//   A. add every triangle seen by all three vertices (§4.6, §7.3.1);
//   E. make every vertex one fan: keep its largest fan (ties: lowest face id), drop the
//      faces of the others, repeat on the vertices that touched;
//   B/C. add back triangles seen by two, then by one vertex, in the order of the lowest vertex
//      that sees them (the dissertation's contention rule: the lowest index wins), when they
//      keep (1) and (2): no used directed edge, no vertex whose fan is already closed, and at
//      a vertex that has faces the new triangle must share one of its two edges there;
//   D. trace boundary loops; a 3-edge loop gets its triangle (Fig. 7.3); a loop of up to
//      max_hole_edges edges whose samples mostly had closed local cells (so it is a hole left
//      by inconsistent neighbourhoods, not a sampled boundary) is ear-clipped in the plane of
//      its mean normal, using only diagonals that are candidate edges (mutual candidates);
//      in the last D (after F) a loop that ear clipping cannot triangulate (it does not
//      project to a simple polygon: holes around tips, across folds) is triangulated in 3D
//      instead, with the shortest diagonals in total (fill_shortest), when it faces the way
//      of the faces around it (an island's own outline faces the other way; filling it would
//      make a two-sided bubble); and a loop longer than max_hole_edges that is a slit, its two
//      sides within about a sample spacing of each other (the cracks along sharp creases,
//      where the fans on the two faces disagree), is filled the same way (is_slit());
//   G. (in each round, before D) bridge strip-shaped gaps between two components: for a hole
//      half-edge a→b and a hole half-edge x→y of another component's loop facing it (x a
//      candidate of b, y of a), add the quad (a, b, x), (a, x, y). One triangle alone would
//      pinch x; the pair attaches to both sides. Both triangles must face the way of their
//      vertices' normals (within ~87°; 60° in the scale-space mode) and be no slivers. Two
//      loops of one component are never bridged (that would add a handle), nor is one loop
//      split (measured: no gain);
//   then B, C, G, D, E twice more, since removals open room for new triangles;
//   F. close notches: a boundary vertex b between hole half-edges a→b, b→c gets the ear
//      (a, b, c) when the ear is sharp (∠abc ≤ 100°), b's faces plus the ear turn 2π about b
//      (±30°: no overlap), and the ear faces the normals. Rims of scans and the cracks left
//      where neighbouring fans picked different diagonals of cocircular quads (exact grids)
//      close this way, from their ends inwards (each ear makes its neighbours the next
//      candidates). It runs after D, which fills small holes better as one polygon, and is
//      followed by step I and one more D (with the 3D fallback) and E;
//   I. join islands: components of ≤ 16 faces next to one at least 64× larger (as step H
//      finds them; on clean scans a few faces left in a hole of the surface, or over it where
//      neighbourhoods disagreed) lose their faces, and steps B/C run once more on the
//      triangles at their samples (no slivers), which may now attach them to the surface
//      around them. An island whose samples do not all get faces loses what was added at
//      them and gets its own faces back, so its samples stay used;
//   H. (scale-space mode only) drop debris: components of ≤ 16 faces next to one at least 64×
//      larger — flaps and tiny closed bubbles between the layers of overlapping scans (what
//      step I could not join).
// Every step after A is serial and visits vertices in index order, so the result does not
// depend on the thread count. Anything still open is reported as boundary.
//
// Steps B–G on noisy, overlapping scans. There a third of the samples are on a boundary
// and step D walks ~10^5 loop vertices per round, so the serial steps were most of the
// repair. Their outcome is unchanged; they get there with less work:
//  - the boundary tests read a vertex's own row only (gather_corners: u→v is used exactly
//    for the third vertices u of v's faces), never searching other vertices' rows;
//  - read-only parts run first in parallel: step D's hole half-edge of every boundary
//    vertex, step G's hole_next of every loop vertex and the loop tests of its bridge
//    candidates, step F's tests before try_add; the serial pass reads them again only at
//    vertices changed since (stamp_: the time of the last change at each vertex), or only
//    keeps the tests that can change (a loop gone stale);
//  - step B skips a triangle whose three vertices have not changed since it was last
//    tried (try_add reads nothing else, so it would give the same answer);
//  - step E visits only the vertices where a fan may have split: a strict try_add extends
//    the one fan at each vertex, so only the other additions and removals mark vertices;
//  - ear clipping (step D) projects the loop once and keeps per ear what holds while its
//    three vertices stay (convexity, allowed diagonal, a point inside it or its score).
// RepairSettings::reference_steps runs these steps without the shortcuts, the oracle of the
// tests (tests/ldt/repair_steps_test.cpp).
//
// Step A in parallel. At 1M points step A adds ~2M triangles, of which a clean sample
// leaves nearly all, so its serial loop was most of the repair's time. Its outcome is that
// loop's, computed in parallel: a triangle is refused by (a) tests that do not depend on the
// order (repeated vertex, zero area, an edge that is no candidate edge), (b) a directed edge
// already used, (c) its reverse already added (a "pillow"), or (d) a vertex whose fan is
// already closed. Each triangle claims its three directed edges (atomic compare-and-swap); an
// edge claimed twice marks its two vertices. At an unmarked vertex x the claimed triangles'
// link (w → u for triangle (x, w, u)) is then a set of paths and cycles; x is "good" when it
// is paths only, or one cycle of three or more: no proper subset of its triangles then closes
// its fan, so (d) never fires at x, whatever the order. A triangle with three good vertices
// uses no contested edge and has no reverse, so the serial loop adds it: it is added. The
// others (none on the 1M-point torus, more on noisy or overlapping scans) are replayed
// serially in candidate order; their outcome depends only on each other, since every
// triangle at a vertex that is not good is replayed. Face ids are candidate indices, which
// order the faces as the serial loop numbers them. Face and open-edge counts and the
// vertices with two fans (the only ones step E must visit) come from the same link walks.
// RepairSettings::serial_step_a runs the serial loop, the oracle of the tests.

#include "ldt/repair.hpp"

#include "core/concurrent_sets.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <array>
#include <atomic>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <unordered_map>
#include <utility>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace tessera::detail {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
constexpr std::uint64_t kNoSlot = std::numeric_limits<std::uint64_t>::max();
/// slot() of a candidate edge that has no slot of its own (yet): kSpare | its graph position.
/// It holds no face; try_add gives it a slot when a face first uses it.
constexpr std::uint64_t kSpare = std::uint64_t{1} << 63;
/// Step F: a boundary corner is a notch when the ear that would close it is at most this
/// sharp (a mild bend of a sampled boundary, or a round hole of more than ~4 samples, is
/// never this sharp, so real boundaries keep their shape).
constexpr double kMaxEarAngleRad = 100.0 * 3.14159265358979323846 / 180.0;
constexpr double kBridgeMinCos = 0.5;    ///< steps F, G: triangle vs vertex normals, within 60°
/// Step G without the scale-space mode: within ~87° (a bridge still never joins two sheets that
/// face apart). The pieces a crease or a tip cut off meet the surface at a fold, where the
/// bridges' normals are 60–90° from some vertex normals: falconstatue 39 → 25 pieces,
/// happy_vrip_res3 38 → 35, dragon_vrip_res3 18 → 12, horse 5 → 2, demosthenes 4 → 2, the
/// LiDAR frame 2,960 → 2,304 (at 90° fandisk gained a piece). In the scale-space mode the
/// small pieces are flaps between layers, which step H drops; bridging them in there left
/// more loops (bunny_scans_aligned --smooth 2: 19 → 23).
constexpr double kBridgeMinCosClean = 0.05;
constexpr double kBridgeMinShape = 0.2;  ///< step G: 2·area / longest edge² (0.5 for a right isosceles)
/// Step H: components of at most this many faces are debris when another component has at
/// least kDebrisRatio times as many (overlapping scans leave flaps and tiny closed bubbles
/// between their layers; degenerate grids leave lone triangles). A real part of a surface
/// sampled densely enough to be reconstructed has far more than 16 triangles.
constexpr std::uint32_t kDebrisFaces = 16;
constexpr std::uint32_t kDebrisRatio = 64;
/// Step I: no sliver joins an island to the surface (2·area / longest edge², smallest angle
/// under ~6°; measured: a 1:6 sliver across a thin part of dragon_vrip_res3 raised its
/// Hausdorff distance by 40%).
constexpr double kJoinMinShape = 0.1;
/// Steps I and D's slits run when at most this share of the samples are on a boundary (clean
/// scans of closed objects: under 1%; fandisk 10%; bunny_scans_aligned 33%, mobius with noise
/// 52%): few_open().
constexpr double kJoinMaxOpen = 0.125;
/// Step F: b's faces plus the ear must turn 2π about b within this (curved surfaces have an
/// angle defect; an ear that overlaps b's faces is off by far more).
constexpr double kFanTurnToleranceRad = 30.0 * 3.14159265358979323846 / 180.0;
/// Step D's slits (is_slit()): loops up to this long are walked in the last D, and those
/// that are slits filled by fill_shortest() (O(k³): 400 edges take ~10 ms).
constexpr std::size_t kMaxSlitEdges = 400;
/// A slit: at least this share of its vertices has a candidate on the loop, at least
/// kSlitMinSteps places away along it, within kSlitAcross mean loop edges.
constexpr double kSlitMinThin = 0.6;
constexpr std::size_t kSlitMinSteps = 4;
constexpr double kSlitAcross = 1.5;

/// build_slots(): a candidate edge whose place in its row is not kept.
constexpr std::uint64_t kFarEdge = 255;
/// Step A in parallel: a slot claimed by two or more triangles (never a face id or kNone).
constexpr std::uint32_t kConflict = kNone - 1;
constexpr std::size_t kGrain = 4096;
/// build_slots(): candidates per block of the parallel marking.
constexpr std::size_t kMaskBlock = 1 << 13;

/// Set bits of x (without the popcnt instruction, which the baseline x86-64 target lacks).
inline std::uint64_t popcount64(std::uint64_t x) {
  x = x - ((x >> 1) & 0x5555555555555555ull);
  x = (x & 0x3333333333333333ull) + ((x >> 2) & 0x3333333333333333ull);
  x = (x + (x >> 4)) & 0x0f0f0f0f0f0f0f0full;
  return (x * 0x0101010101010101ull) >> 56;
}

/// Indices i < n with pred(i), ascending; pred is evaluated in parallel.
template <class Pred>
std::vector<std::uint32_t> collect_if(std::size_t n, Pred&& pred) {
  constexpr std::size_t kBlock = 1 << 14;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::vector<std::uint32_t>> parts(blocks);
  tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
    for (std::size_t i = b * kBlock, end = std::min(n, (b + 1) * kBlock); i < end; ++i) {
      if (pred(i)) parts[b].push_back(static_cast<std::uint32_t>(i));
    }
  });
  std::vector<std::uint32_t> all;
  for (const auto& part : parts) all.insert(all.end(), part.begin(), part.end());
  return all;
}

/// The link of a vertex x with faces (x, w_j, u_j) is the directed graph w_j → u_j. When every
/// directed edge at x has at most one face (condition (1)), each link vertex has at most one
/// out- and one in-edge, so the link is a set of disjoint paths and cycles: the faces at x form
/// one fan exactly when there is one component, and the edges at x used in one direction only
/// are the two ends of each path.
struct LinkShape {
  std::uint32_t faces = 0, paths = 0, cycles = 0;
  bool two_cycle = false;  ///< a triangle and its reverse (a "pillow")
  std::uint32_t components() const { return paths + cycles; }
};

/// Faces at a vertex and scratch for link_shape(), sized for the longest row.
struct LinkScratch {
  explicit LinkScratch(std::size_t max_faces) : w(max_faces + 4), u(max_faces), next(max_faces), mark(max_faces) {}
  std::vector<std::uint32_t> w, u, next;
  std::vector<std::uint8_t> mark;
  std::uint32_t k = 0;
};

/// Shape of the link held in `scr`.
LinkShape link_shape(LinkScratch& scr) {
  const std::uint32_t k = scr.k;
  const std::uint32_t* w = scr.w.data();
  std::uint32_t* next = scr.next.data();
  std::uint8_t* mark = scr.mark.data();  // bit 0: has a predecessor, bit 1: visited
  // w[k..k+3] hold kNone (see gather_link), so w is scanned four entries at a time.
  auto find = [&](std::uint32_t v) {
#if defined(__SSE2__)
    const __m128i key = _mm_set1_epi32(static_cast<int>(v));
    for (std::uint32_t i = 0; i < k; i += 4) {
      const __m128i row = _mm_loadu_si128(reinterpret_cast<const __m128i*>(w + i));
      const int hit = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(row, key)));
      if (hit != 0) return i + static_cast<std::uint32_t>(__builtin_ctz(static_cast<unsigned>(hit)));
    }
    return kNone;
#else
    const std::uint32_t* it = std::find(w, w + k, v);
    return it == w + k ? kNone : static_cast<std::uint32_t>(it - w);
#endif
  };
  // Fast path, an interior vertex: one cycle through all k faces.
  if (k >= 3) {
    std::uint32_t j = 0, steps = 0;
    do {
      j = find(scr.u[j]);
      ++steps;
    } while (j != kNone && j != 0 && steps < k);
    if (j == 0 && steps == k) return {.faces = k, .paths = 0, .cycles = 1, .two_cycle = false};
  }
  std::fill(mark, mark + k, std::uint8_t{0});
  for (std::uint32_t j = 0; j < k; ++j) {
    next[j] = find(scr.u[j]);
    if (next[j] != kNone) mark[next[j]] |= 1;
  }
  LinkShape shape;
  shape.faces = k;
  auto walk = [&](std::uint32_t j) {
    std::uint32_t length = 0;
    for (std::uint32_t guard = 0; guard < k && j != kNone && !(mark[j] & 2); ++guard) {
      mark[j] |= 2;
      ++length;
      j = next[j];
    }
    return length;
  };
  for (std::uint32_t j = 0; j < k; ++j) {
    if (!(mark[j] & 1)) ++shape.paths, walk(j);
  }
  for (std::uint32_t j = 0; j < k; ++j) {
    if (mark[j] & 2) continue;
    ++shape.cycles;
    if (walk(j) == 2) shape.two_cycle = true;
  }
  return shape;
}

class Repair {
 public:
  Repair(const CandidateGraph& graph, const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
         std::span<const std::uint8_t> open_cell, bool reference_steps = false, bool all_slots = false)
      : g_(graph), pos_(positions), nrm_(normals), open_cell_(open_cell), reference_(reference_steps), all_slots_(all_slots) {
    const std::size_t n = g_.size();
    vface_.assign(n, 0);
    vopen_.assign(n, 0);
    dirty_flag_.assign(n, 0);
    stamp_.assign(n, 0);
    for (std::size_t v = 0; v < n; ++v) max_row_ = std::max<std::size_t>(max_row_, g_.offsets[v + 1] - g_.offsets[v]);
  }

  /// At most kJoinMaxOpen of the samples are boundary vertices (`open` of them).
  bool few_open(std::size_t open) const { return static_cast<double>(open) <= kJoinMaxOpen * static_cast<double>(g_.size()); }

  /// RepairSettings::remove_debris: step G bridges within 60° of the vertex normals only.
  void set_scale_space_mode() { bridge_min_cos_ = kBridgeMinCos; }

  /// Where b is in a's row of the candidate graph, or kNoSlot.
  std::uint64_t graph_position(std::uint32_t a, std::uint32_t b) const {
    static_assert(CandidateGraph::kNotFound == kNoSlot);
    return g_.find(a, b);
  }

  /// Compact slot of graph position p (one with its bit set in mask_).
  std::uint64_t rank_of(std::uint64_t p) const {
    return rank_[p >> 6] + popcount64(mask_[p >> 6] & ((std::uint64_t{1} << (p & 63)) - 1));
  }

  /// The slot of directed edge a→b: a compact slot for an edge of a candidate triangle, an
  /// extra slot for an edge given one later (add_extra_edge, or a face on a spare edge),
  /// kSpare | position for another candidate edge, kNoSlot for no edge the repair may use.
  /// `order` (if given) gets the edge's place in the original numbering of the slots: graph
  /// position, then extra edges that are no candidate edges in creation order. Rows are
  /// visited, and hole half-edges tried, in that order, so the outcome does not depend on
  /// which candidate edges own a slot.
  std::uint64_t slot(std::uint32_t a, std::uint32_t b, std::uint64_t* order = nullptr) const {
    const std::uint64_t p = graph_position(a, b);
    if (p != kNoSlot) {
      if (order != nullptr) *order = p;
      if (mask_[p >> 6] >> (p & 63) & 1) return rank_of(p);
      if (given_.empty() || (given_[p >> 6] >> (p & 63) & 1) == 0) return kSpare | p;  // no map lookup
    }
    if (!extra_slot_.empty() && has_extra_[a]) {
      const auto e = extra_slot_.find(key(a, b));
      if (e != extra_slot_.end()) {
        if (order != nullptr) *order = extra_order_[e->second - base_];
        return e->second;
      }
    }
    return p == kNoSlot ? kNoSlot : kSpare | p;
  }

  /// The face on slot s (kNone on a spare edge's kSpare | position).
  std::uint32_t face_at(std::uint64_t s) const { return (s & kSpare) != 0 ? kNone : slot_face_[s]; }

  /// Calls fn(slot, position) for the compact slots of v's row, in row order.
  template <class F>
  void for_each_compact(std::uint32_t v, F&& fn) const {
    const std::uint64_t lo = g_.offsets[v], hi = g_.offsets[v + 1];
    if (lo == hi) return;
    std::uint64_t s = rank_of(lo);
    const std::uint64_t last = (hi - 1) >> 6;
    for (std::uint64_t w = lo >> 6; w <= last; ++w) {
      std::uint64_t bits = mask_[w];
      if (w == lo >> 6) bits &= ~std::uint64_t{0} << (lo & 63);
      if (w == last) bits &= ~std::uint64_t{0} >> (63 - ((hi - 1) & 63));
      for (; bits != 0; bits &= bits - 1) fn(s++, (w << 6) + static_cast<std::uint64_t>(__builtin_ctzll(bits)));
    }
  }

  static std::uint64_t key(std::uint32_t a, std::uint32_t b) { return (std::uint64_t{a} << 32) | b; }

  /// Hole filling may need a diagonal that is no candidate edge (uniform samples have tiny
  /// candidate sets): such edges get slots past the graph's.
  void add_extra_edge(std::uint32_t a, std::uint32_t b) {
    if (slot(a, b) != kNoSlot) return;
    touch(a), touch(b);  // slot(a, b) changes
    for (auto [x, y] : {std::pair{a, b}, std::pair{b, a}}) new_slot(x, y, g_.entries() + extra_edges_++);
  }

  /// A slot for x→y past the compact ones, `order` its place in the original numbering.
  std::uint64_t new_slot(std::uint32_t x, std::uint32_t y, std::uint64_t order) {
    if (has_extra_.empty()) has_extra_.assign(g_.size(), 0);
    has_extra_[x] = 1;
    if (order < g_.entries()) {
      if (given_.empty()) given_.assign(mask_.size(), 0);
      given_[order >> 6] |= std::uint64_t{1} << (order & 63);
    }
    const std::uint64_t s = slot_face_.size();
    extra_slot_.emplace(key(x, y), s);
    slot_face_.push_back(kNone);
    slot_target_.push_back(y);
    extra_order_.push_back(order);
    extra_out_[x].push_back(s);
    return s;
  }

  /// A face at v seen from v: it holds the slot v→w and its third vertex is u, so it also
  /// uses the directed edge u→v.
  struct Corner {
    std::uint64_t order;    ///< the slot's place in the original numbering (see slot())
    std::uint32_t w, u, f;  ///< f: the face
  };

  /// The faces at v in slot order (v's graph row, then its extra slots). Only v's own row is
  /// read: u→v is used exactly for the u of v's corners (condition (1)), so the boundary
  /// tests of steps D, E, F and G need no search in other vertices' rows.
  void gather_corners(std::uint32_t v, std::vector<Corner>& out) const {
    out.clear();
    const std::uint32_t* face = slot_face_.data();
    auto take = [&](std::uint64_t s, std::uint32_t w, std::uint64_t order) {
      assert(face[s] < faces_.size());
      const Triangle& t = faces_[face[s]];
      out.push_back({order, w, t[0] == v ? t[2] : (t[1] == v ? t[0] : t[1]), face[s]});
    };
    for_each_compact(v, [&](std::uint64_t s, std::uint64_t p) {
      if (face[s] != kNone) take(s, g_.at(v, p), p);
    });
    if (extra_out_.empty() || !has_extra_[v]) return;
    const auto it = extra_out_.find(v);
    if (it == extra_out_.end()) return;
    bool sorted = true;
    for (std::uint64_t t : it->second) {
      if (face[t] == kNone) continue;
      const std::uint64_t order = extra_order_[t - base_];
      sorted &= out.empty() || out.back().order < order;
      take(t, slot_target_[t - base_], order);
    }
    // Spare edges given a slot sit among the row's slots in the original numbering.
    if (!sorted) std::sort(out.begin(), out.end(), [](const Corner& x, const Corner& y) { return x.order < y.order; });
  }

  /// The hole half-edges leaving v (v→u unused, u→v used) from v's corners, as (order, u)
  /// in slot order (order: see slot()): the u of a corner that is no corner's w.
  void hole_out(std::uint32_t v, const std::vector<Corner>& corners, std::vector<std::pair<std::uint64_t, std::uint32_t>>& out) const {
    out.clear();
    for (const Corner& c : corners) {
      bool inner = false;
      for (const Corner& d : corners) inner |= d.w == c.u;
      if (!inner) {
        std::uint64_t order = kNoSlot;
        slot(v, c.u, &order);
        out.emplace_back(order, c.u);
      }
    }
    if (out.size() > 1) std::sort(out.begin(), out.end());
  }

  std::uint32_t face_on(std::uint32_t a, std::uint32_t b) const {
    const std::uint64_t s = slot(a, b);
    return s == kNoSlot ? kNone : face_at(s);
  }

  bool edge_has_face(std::uint32_t a, std::uint32_t b) const {
    return face_on(a, b) != kNone || face_on(b, a) != kNone;
  }

  /// strict: also require that the triangle attaches to the existing fan at each vertex.
  /// Its outcome depends only on the state at a, b and c (their counts, the slots between
  /// them), which steps B and D use to skip repeated tests (stamp_).
  bool try_add(std::uint32_t a, std::uint32_t b, std::uint32_t c, bool strict) {
    if (a == b || b == c || c == a) return false;
    const std::uint32_t v[3] = {a, b, c};
    std::uint64_t s[3], r[3];
    // The tests are a conjunction: the cheapest and most often failing come first (a vertex
    // whose fan is a closed disc already, a used directed edge).
    for (std::uint32_t x : v) {
      if (vface_[x] > 0 && vopen_[x] == 0) return false;
    }
    for (int i = 0; i < 3; ++i) {
      s[i] = slot(v[i], v[(i + 1) % 3]);
      if (s[i] == kNoSlot || face_at(s[i]) != kNone) return false;  // condition (1)
    }
    for (int i = 0; i < 3; ++i) {
      r[i] = slot(v[(i + 1) % 3], v[i]);
      if (r[i] == kNoSlot) return false;
    }
    // The same triangle with the other orientation (seen from flipped normals) would pass (1)
    // and form a two-face "pillow": refuse it.
    if (face_at(r[0]) != kNone && face_at(r[0]) == face_at(r[1]) && face_at(r[1]) == face_at(r[2])) return false;
    for (int i = 0; i < 3; ++i) {
      const std::uint32_t x = v[i];
      if (vface_[x] == 0) continue;
      if (strict) {
        // Edges at x: (x, next) is s[i]/r[i]; (prev, x) is s[(i+2)%3]/r[(i+2)%3].
        const int j = (i + 2) % 3;
        const bool shares = face_at(r[i]) != kNone || face_at(r[j]) != kNone;
        if (!shares) return false;  // would start a second fan at x
      }
    }
    if (zero_area(a, b, c)) return false;  // three samples on one scan line: no face
    const std::uint32_t f = static_cast<std::uint32_t>(faces_.size());
    faces_.push_back({a, b, c});
    alive_.push_back(1);
    for (int i = 0; i < 3; ++i) {
      const bool had = face_at(r[i]) != kNone;
      const std::uint32_t x = v[i], y = v[(i + 1) % 3];
      // A spare candidate edge gets its slot now (no change in the original numbering:
      // nothing to touch). r[] are other directed edges, so they stay valid.
      if ((s[i] & kSpare) != 0) s[i] = new_slot(x, y, s[i] & ~kSpare), ++spare_slots_;
      slot_face_[s[i]] = f;
      if (had) {
        --vopen_[x];
        --vopen_[y];
      } else {
        ++vopen_[x];
        ++vopen_[y];
      }
      ++vface_[x];
      // A strict triangle extends the one fan at x (x's link is one path; the triangle's link
      // edge starts at its end or ends at its start) or is x's first face: x keeps one fan,
      // so step E need not visit it (every vertex has one fan when step E ends).
      if (!strict || reference_) mark_dirty(x);
      touch(x);
    }
    return true;
  }

  /// Takes the candidate list (candidate i is faces_[i] until add_consistent() decides).
  void adopt(CandidateTriangles&& cand) {
    faces_ = std::move(cand.faces);
    seen_ = std::move(cand.seen);
    unique_edges_ = cand.unique_directed_edges;
    build_slots();
  }

  /// Compact slots: one per directed edge of a candidate triangle (seen by at least one
  /// vertex) that is a candidate edge, numbered in graph order (mask_ marks their graph
  /// positions, rank_ counts the marks before each word). Every face the candidates give
  /// uses these only; hole filling, bridges and notches may use other candidate edges,
  /// which get a slot when they do (new_slot). At 1M points the candidates' edges are about
  /// a quarter of the graph's (6M of 23M directed edges): a slot per graph entry was the
  /// repair's largest array.
  void build_slots() {
    const std::size_t words = (g_.entries() + 63) / 64;
    mask_.assign(words, all_slots_ ? ~std::uint64_t{0} : 0);
    if (all_slots_ && g_.entries() % 64 != 0) mask_.back() = (std::uint64_t{1} << (g_.entries() % 64)) - 1;
    const std::size_t count = faces_.size();
    // The searches in parallel, each edge's place in its row kept for step A (one byte:
    // kFarEdge when there is none or it is too far down a long row), and the marks with them.
    // Locked writes from two threads cost more than a serial loop, so the candidates are cut
    // into blocks that each own a range of mask words, with plain writes: block b's first
    // candidate's lowest vertex (made non-decreasing over the blocks) starts b's range.
    // Candidates come ordered by their lowest seeing vertex, so most of a block's edges are
    // in rows it owns; the others are flagged and marked serially after. The marks are an OR,
    // so the mask does not depend on how the work was split.
    edge_at_.resize(3 * count);
    const std::size_t blocks = (count + kMaskBlock - 1) / kMaskBlock;
    std::vector<std::uint64_t> first_word(blocks + 1, words);
    std::uint32_t lowest = 0;
    for (std::size_t b = 0; b < blocks; ++b) {
      const Triangle& t = faces_[b * kMaskBlock];
      lowest = std::max(lowest, std::min({t[0], t[1], t[2]}));
      first_word[b] = b == 0 ? 0 : (g_.offsets[std::min<std::size_t>(lowest, g_.size())] + 63) / 64;
    }
    // Edges outside their block's range, one bit per candidate edge: a block's bits are whole
    // words of its own (kMaskBlock is a multiple of 64), so no two blocks write one word. (A
    // list per block instead left small allocations among the freed ones that raised the
    // peak RSS by 19 MB on one thread.)
    static_assert(kMaskBlock % 64 == 0);
    std::vector<std::uint64_t> outside((3 * count + 63) / 64, 0);
    // The rows of a triangle's vertices are mostly cache misses: they are prefetched a few
    // triangles ahead (their offsets twice as far), which took a third off this loop.
    constexpr std::size_t kAhead = 12;
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      const std::size_t begin = b * kMaskBlock, end = std::min(count, begin + kMaskBlock);
      const std::uint64_t own_lo = first_word[b], own_hi = first_word[b + 1];
      for (std::size_t i = begin; i != end; ++i) {
        if (i + 2 * kAhead < end) {
          for (std::uint32_t x : faces_[i + 2 * kAhead]) __builtin_prefetch(g_.offsets.data() + x);
        }
        if (i + kAhead < end) {
          for (std::uint32_t x : faces_[i + kAhead]) {
            const std::int16_t* row = g_.deltas.data() + g_.offsets[x];
            __builtin_prefetch(row);
            __builtin_prefetch(row + 32);
          }
        }
        const Triangle& t = faces_[i];
        for (std::size_t k = 0; k < 3; ++k) {
          const std::uint64_t p = seen_[i] == 0 ? kNoSlot : graph_position(t[k], t[(k + 1) % 3]);
          const std::uint64_t at = p == kNoSlot ? kFarEdge : p - g_.offsets[t[k]];
          edge_at_[3 * i + k] = static_cast<std::uint8_t>(std::min<std::uint64_t>(at, kFarEdge));
          if (p == kNoSlot) continue;
          const std::uint64_t w = p >> 6;
          if (w >= own_lo && w < own_hi) {
            mask_[w] |= std::uint64_t{1} << (p & 63);
          } else {
            outside[(3 * i + k) >> 6] |= std::uint64_t{1} << ((3 * i + k) & 63);
          }
        }
      }
    });
    for (std::size_t w = 0; w < outside.size(); ++w) {
      for (std::uint64_t bits = outside[w]; bits != 0; bits &= bits - 1) {
        const std::size_t e = (w << 6) + static_cast<std::size_t>(__builtin_ctzll(bits)), i = e / 3, k = e % 3;
        const std::uint32_t a = faces_[i][k], b = faces_[i][(k + 1) % 3];
        const std::uint64_t p = edge_at_[e] == kFarEdge ? graph_position(a, b) : g_.offsets[a] + edge_at_[e];
        mask_[p >> 6] |= std::uint64_t{1} << (p & 63);
      }
    }
    rank_.resize(words + 1);
    std::uint64_t total = 0;
    for (std::size_t w = 0; w < words; ++w) {
      rank_[w] = total;
      total += popcount64(mask_[w]);
    }
    rank_[words] = total;
    base_ = total;
    // Extra slots are appended (new_slot): reserve room for them up front. Untouched capacity
    // costs address space, not memory, whereas a push_back past an exact-size vector would
    // double it and briefly hold both copies (measured with heaptrack).
    slot_face_.reserve(total + total / 8 + 1024);
    slot_face_.resize(total);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, slot_face_.size(), 1 << 16), [&](const auto& r) {
      std::fill(slot_face_.begin() + static_cast<std::ptrdiff_t>(r.begin()),
                slot_face_.begin() + static_cast<std::ptrdiff_t>(r.end()), kNone);
    });
  }

  /// The candidate triangle i (step A leaves faces_[i] = candidate i for every i < count).
  Triangle candidate(std::uint32_t i) const { return serial_candidates_.empty() ? faces_[i] : serial_candidates_[i]; }

  /// Step A, the reference: try_add(strict = false) of every triangle seen by all three
  /// vertices, one by one in candidate order. add_consistent() must give the same mesh.
  void add_consistent_serial() {
    // Faces are numbered as they are added here, so the candidates move to a list of their own.
    decltype(edge_at_)().swap(edge_at_);
    serial_candidates_ = std::move(faces_);
    faces_ = {};
    faces_.reserve(candidate_capacity(serial_candidates_.size()));
    for (std::uint32_t i = 0; i < serial_candidates_.size(); ++i) {
      const Triangle t = serial_candidates_[i];
      if (seen_[i] == 3) try_add(t[0], t[1], t[2], false);
      else if (seen_[i] > 0) add_back_[seen_[i] - 1].push_back(i);
    }
    std::vector<std::uint8_t>().swap(seen_);
  }

  /// Candidates seen by one (index 0) and by two vertices, in candidate order (steps B/C).
  std::span<const std::uint32_t> add_back(int seen) const { return add_back_[seen - 1]; }

  /// Step A in parallel (header comment, "Step A in parallel"); the result equals
  /// add_consistent_serial(). Face ids are candidate indices (a rejected candidate is a dead
  /// face), so they order the faces as the serial pass numbers them. Leaves in dirty_ the
  /// vertices whose faces do not form one fan, the only ones the first step E must visit.
  void add_consistent() {
    constexpr std::uint8_t kAddBack = 2;  // `valid` of a triangle seen by fewer than three
    const std::size_t n = g_.size();
    const std::size_t count = faces_.size();
    assert(seen_.size() == count && count < (std::size_t{1} << 31));
    // Room for the faces the later steps add, so that they do not copy the array (the
    // reserved tail is not touched until used; the producer reserved it already).
    if (faces_.capacity() < candidate_capacity(count)) faces_.reserve(candidate_capacity(count));
    alive_.reserve(faces_.capacity());
    alive_.assign(count, 0);
    std::vector<std::uint8_t> valid(count, 0), bad(n, 0), good(n, 0);
    constexpr std::size_t kAhead = 12;  // prefetch distance (triangles), as in build_slots()
    // A1: the tests of try_add that do not depend on the order, and a claim of each directed
    // edge; an edge claimed twice, and its two vertices, are marked.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, kGrain), [&](const auto& range) {
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        if (i + kAhead < range.end()) {
          for (std::uint32_t x : faces_[i + kAhead]) {
            __builtin_prefetch(g_.offsets.data() + x);
            __builtin_prefetch(pos_.col(x).data());
          }
        }
        const Triangle& t = faces_[i];
        if (seen_[i] != 3) {
          valid[i] = kAddBack;
          continue;
        }
        if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0] || zero_area(t[0], t[1], t[2])) continue;
        const std::uint32_t v[3] = {t[0], t[1], t[2]};
        std::uint64_t s[3];
        bool slots = true;
        for (int k = 0; k < 3 && slots; ++k) {
          const std::uint64_t at = edge_at_[3 * i + static_cast<std::size_t>(k)];
          s[k] = at == kFarEdge ? slot(v[k], v[(k + 1) % 3]) : rank_of(g_.offsets[v[k]] + at);
          slots = s[k] != kNoSlot;
          assert(!slots || (s[k] & kSpare) == 0);  // a candidate's own edge: a compact slot
          // try_add also needs the reverse slot: the graph is symmetric (CandidateGraph).
          assert(!slots || slot(v[(k + 1) % 3], v[k]) != kNoSlot);
        }
        if (!slots) continue;
        valid[i] = 1;
        if (unique_edges_) {
          // No other candidate seen by three claims these slots: plain stores, the outcome of
          // the claims below (lock cmpxchg was three quarters of this loop's time).
          for (int k = 0; k < 3; ++k) {
            assert((s[k] & kSpare) == 0 && slot_face_[s[k]] == kNone);
            std::atomic_ref<std::uint32_t>(slot_face_[s[k]]).store(static_cast<std::uint32_t>(i), std::memory_order_relaxed);
          }
          continue;
        }
        for (int k = 0; k < 3; ++k) {
          std::atomic_ref<std::uint32_t> claim(slot_face_[s[k]]);
          std::uint32_t expected = kNone;
          if (claim.compare_exchange_strong(expected, static_cast<std::uint32_t>(i), std::memory_order_relaxed)) continue;
          claim.store(kConflict, std::memory_order_relaxed);
          std::atomic_ref<std::uint8_t>(bad[v[k]]).store(1, std::memory_order_relaxed);
          std::atomic_ref<std::uint8_t>(bad[v[(k + 1) % 3]]).store(1, std::memory_order_relaxed);
        }
      }
    });
    decltype(edge_at_)().swap(edge_at_);
    // A2: a vertex is good when its claimed faces' link is paths only, or one cycle (not a
    // pillow): then no proper subset of them closes its fan, so the fan test never refuses.
    // Its counts are final unless one of its triangles is replayed (A5 then redoes them).
    std::vector<std::uint8_t> split(n, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const auto& range) {
      LinkScratch scr(max_row_);
      for (std::size_t x = range.begin(); x != range.end(); ++x) {
        if (bad[x] || !gather_link(static_cast<std::uint32_t>(x), scr)) continue;
        const LinkShape shape = link_shape(scr);
        good[x] = shape.cycles == 0 || (shape.cycles == 1 && shape.paths == 0 && !shape.two_cycle);
        if (good[x]) set_counts(x, shape, split);
      }
    });
    // A3: a triangle whose three vertices are good is added whatever the order; the others
    // give their claims back for the replay.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, kGrain), [&](const auto& range) {
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        if (valid[i] != 1) continue;
        const Triangle& t = faces_[i];
        if (good[t[0]] && good[t[1]] && good[t[2]]) {
          alive_[i] = 1;
          continue;
        }
        for (int k = 0; k < 3; ++k) {
          std::atomic_ref<std::uint32_t> claim(slot_face_[slot(t[k], t[(k + 1) % 3])]);
          const std::uint32_t c = claim.load(std::memory_order_relaxed);
          if (c == i || c == kConflict) claim.store(kNone, std::memory_order_relaxed);
        }
      }
    });
    // A4: the rest (none on the 1M-point torus), serially, in candidate order.
    std::vector<std::uint32_t> rest;
    for (std::uint32_t i : collect_if(count, [&](std::size_t i) { return valid[i] != 0 && !alive_[i]; })) {
      if (valid[i] == kAddBack) {
        if (seen_[i] > 0) add_back_[seen_[i] - 1].push_back(i);
      } else {
        rest.push_back(i);
      }
    }
    std::vector<std::uint8_t>().swap(seen_);
    for (std::uint32_t f : rest) replay_add(f, good);
    // A5: counts at the vertices of replayed triangles, from the final faces.
    std::vector<std::uint32_t> redo;
    redo.reserve(3 * rest.size());
    for (std::uint32_t f : rest) redo.insert(redo.end(), faces_[f].begin(), faces_[f].end());
    std::sort(redo.begin(), redo.end());
    redo.erase(std::unique(redo.begin(), redo.end()), redo.end());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, redo.size(), 256), [&](const auto& range) {
      LinkScratch scr(max_row_);
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        gather_link(redo[i], scr);
        set_counts(redo[i], link_shape(scr), split);
      }
    });
    dirty_ = collect_if(n, [&](std::size_t x) { return split[x] != 0; });
    for (std::uint32_t x : dirty_) dirty_flag_[x] = 1;
  }

  /// Faces at x from its slots in the candidate graph: face (x, w[j], u[j]) holds slot
  /// x→w[j]. False when a slot is claimed twice.
  bool gather_link(std::uint32_t x, LinkScratch& scr) const {
    scr.k = 0;
    if (faces_.empty()) {
      std::fill(scr.w.begin(), scr.w.begin() + 4, kNone);
      return true;
    }
    // Only the compact slots can hold a face in step A (no extra slot exists yet).
    assert(extra_slot_.empty());
    const std::uint32_t* face = slot_face_.data();
    std::uint32_t k = 0;
    bool conflict = false;
    for_each_compact(x, [&](std::uint64_t s, std::uint64_t p) {
      const std::uint32_t f = face[s];
      if (f >= kConflict) {
        conflict |= f == kConflict;
        return;
      }
      const Triangle& t = faces_[f];
      scr.w[k] = g_.at(x, p);
      scr.u[k] = t[0] == x ? t[2] : (t[1] == x ? t[0] : t[1]);
      ++k;
    });
    scr.k = k;
    std::fill(scr.w.begin() + k, scr.w.begin() + k + 4, kNone);  // padding for link_shape's scan
    return !conflict;
  }

  /// vface_, vopen_ (the two ends of every path of the link) and whether x has more than one fan.
  void set_counts(std::size_t x, const LinkShape& shape, std::vector<std::uint8_t>& split) {
    vface_[x] = shape.faces;
    vopen_[x] = 2 * shape.paths;
    split[x] = shape.components() > 1 ? 1 : 0;
  }

  /// try_add(f's vertices, strict = false) as face f, for step A's replay. Only the counts
  /// at vertices that are not good are kept: only there can the fan test refuse, and every
  /// face there is replayed (a face with a good vertex among bad ones is too, so the counts
  /// at the bad ones are exact). A5 then recounts every vertex.
  void replay_add(std::uint32_t f, const std::vector<std::uint8_t>& good) {
    const Triangle t = faces_[f];
    std::uint64_t s[3], r[3];
    for (int i = 0; i < 3; ++i) {
      s[i] = slot(t[i], t[(i + 1) % 3]);
      r[i] = slot(t[(i + 1) % 3], t[i]);
      if (r[i] == kNoSlot || slot_face_[s[i]] != kNone) return;  // as try_add; (1)
    }
    if (face_at(r[0]) != kNone && face_at(r[0]) == face_at(r[1]) && face_at(r[1]) == face_at(r[2])) return;
    for (std::uint32_t x : t) {
      if (!good[x] && vface_[x] > 0 && vopen_[x] == 0) return;
    }
    alive_[f] = 1;
    for (int i = 0; i < 3; ++i) {
      const bool had = face_at(r[i]) != kNone;
      slot_face_[s[i]] = f;
      for (std::uint32_t x : {t[i], t[(i + 1) % 3]}) {
        if (!good[x]) vopen_[x] = had ? vopen_[x] - 1 : vopen_[x] + 1;
      }
      if (!good[t[i]]) ++vface_[t[i]];
    }
  }

  void remove(std::uint32_t f) {
    if (!alive_[f]) return;
    alive_[f] = 0;
    const Triangle& t = faces_[f];
    for (int i = 0; i < 3; ++i) {
      const std::uint32_t x = t[static_cast<std::size_t>(i)], y = t[static_cast<std::size_t>((i + 1) % 3)];
      slot_face_[slot(x, y)] = kNone;
      const bool other = face_on(y, x) != kNone;
      if (other) {
        ++vopen_[x];
        ++vopen_[y];
      } else {
        --vopen_[x];
        --vopen_[y];
      }
      --vface_[x];
      mark_dirty(x);
      touch(x);
    }
  }

  /// Condition (2) at vertex v: keep the largest fan. Returns the faces removed.
  std::size_t fix_vertex(std::uint32_t v, std::vector<std::uint32_t>& touched) {
    if (vface_[v] == 0) return 0;
    // Faces at v, from v's row (gather_corners), visited by face id.
    gather_corners(v, fan_corners_);
    const std::vector<Corner>& c = fan_corners_;
    const std::size_t k = c.size();
    if (k <= 1) return 0;
    fan_order_.resize(k);
    for (std::uint32_t i = 0; i < k; ++i) fan_order_[i] = i;
    std::sort(fan_order_.begin(), fan_order_.end(), [&](std::uint32_t i, std::uint32_t j) { return c[i].f < c[j].f; });
    // The link at v: corner j = (v, w_j, u_j) is followed by the face on v→u_j (the corner
    // whose w is u_j) and preceded by the face on w_j→v (the corner whose u is w_j).
    auto next = [&](std::uint32_t j) {
      for (std::uint32_t m = 0; m < k; ++m) {
        if (c[m].w == c[j].u) return m;
      }
      return kNone;
    };
    auto prev = [&](std::uint32_t j) {
      for (std::uint32_t m = 0; m < k; ++m) {
        if (c[m].u == c[j].w) return m;
      }
      return kNone;
    };
    fan_id_.assign(k, kNone);
    fan_size_.clear();
    std::uint32_t fans = 0;
    // Fans numbered by their lowest face id; each is one path or cycle of the link.
    for (std::uint32_t j : fan_order_) {
      if (fan_id_[j] != kNone) continue;
      std::uint32_t size = 0;
      for (std::uint32_t m = j; m != kNone && fan_id_[m] == kNone; m = next(m)) fan_id_[m] = fans, ++size;
      for (std::uint32_t m = prev(j); m != kNone && fan_id_[m] == kNone; m = prev(m)) fan_id_[m] = fans, ++size;
      fan_size_.push_back(size);
      ++fans;
    }
    if (fans <= 1) return 0;
    // Largest fan; ties: the fan whose lowest face id is smallest (first numbered).
    std::uint32_t keep = 0;
    for (std::uint32_t f = 1; f < fans; ++f) {
      if (fan_size_[f] > fan_size_[keep]) keep = f;
    }
    std::size_t removed = 0;
    for (std::uint32_t j : fan_order_) {
      if (fan_id_[j] == keep) continue;
      const std::uint32_t f = c[j].f;
      for (std::uint32_t x : faces_[f]) touched.push_back(x);
      remove(f);
      ++removed;
    }
    return removed;
  }

  /// Records a change at v (its counts, its slots or the faces in them) at the current time.
  void touch(std::uint32_t v) {
    if (clock_ == kNone) return;  // stamps saturated: every test below then runs
    stamp_[v] = ++clock_;
  }

  /// true when v has not changed since time t (a test at time t still holds); always false
  /// once the clock has saturated.
  bool unchanged_since(std::uint32_t v, std::uint32_t t) const { return !reference_ && clock_ != kNone && stamp_[v] <= t; }

  /// Steps B/C, one round: try_add(strict) of the triangles seen by two, then by one
  /// vertex, in candidate order. A triangle whose three vertices have not changed since it
  /// was last tried gets the same answer (try_add reads only their state; a triangle added
  /// then would repeat its own edges): it is skipped.
  std::size_t add_back_round() {
    constexpr std::size_t kAhead = 8;
    std::size_t added = 0;
    for (int want : {2, 1}) {
      const std::vector<std::uint32_t>& list = add_back_[want - 1];
      std::vector<std::uint32_t>& tried = tried_[want - 1];
      tried.resize(list.size(), 0);  // 0: never tried
      for (std::size_t k = 0; k < list.size(); ++k) {
        // What try_add reads (the vertices' counts, rows and slot masks) is mostly cache
        // misses, each waited for in turn: it is prefetched a few candidates ahead (the
        // offsets and counts twice as far, the rows then found from them).
        if (k + 2 * kAhead < list.size()) {
          for (std::uint32_t x : candidate(list[k + 2 * kAhead])) {
            __builtin_prefetch(g_.offsets.data() + x);
            __builtin_prefetch(vface_.data() + x);
            __builtin_prefetch(vopen_.data() + x);
            __builtin_prefetch(stamp_.data() + x);
          }
        }
        if (k + kAhead < list.size()) {
          for (std::uint32_t x : candidate(list[k + kAhead])) {
            const std::uint64_t lo = g_.offsets[x];
            __builtin_prefetch(g_.deltas.data() + lo);
            __builtin_prefetch(g_.deltas.data() + lo + 32);
            __builtin_prefetch(mask_.data() + (lo >> 6));
            __builtin_prefetch(rank_.data() + (lo >> 6));
          }
        }
        const Triangle t = candidate(list[k]);  // by value: try_add may move the face list
        const std::uint32_t at = tried[k];
        if (at != 0 && unchanged_since(t[0], at) && unchanged_since(t[1], at) && unchanged_since(t[2], at)) continue;
        if (try_add(t[0], t[1], t[2], true)) ++added;
        tried[k] = clock_;
      }
    }
    return added;
  }

  void mark_dirty(std::uint32_t v) {
    if (!dirty_flag_[v]) {
      dirty_flag_[v] = 1;
      dirty_.push_back(v);
    }
  }

  /// Fast path of condition (2): one walk around v covers all its faces (from v's row).
  bool single_fan(std::uint32_t v, std::vector<Corner>& c) const {
    if (vface_[v] <= 1) return true;
    gather_corners(v, c);
    const std::uint32_t k = static_cast<std::uint32_t>(c.size());
    // Start where a path of the link starts (no face on w→v), else anywhere on a cycle.
    std::uint32_t start = 0;
    for (std::uint32_t j = 0; j < k; ++j) {
      bool has_prev = false;
      for (std::uint32_t m = 0; m < k && !has_prev; ++m) has_prev = c[m].u == c[j].w;
      if (!has_prev) {
        start = j;
        break;
      }
    }
    std::uint32_t count = 1;
    for (std::uint32_t j = start; count <= k; ++count) {
      std::uint32_t next = kNone;
      for (std::uint32_t m = 0; m < k && next == kNone; ++m) {
        if (c[m].w == c[j].u) next = m;
      }
      if (next == kNone || next == start) break;
      j = next;
    }
    return count == k;
  }

  /// Condition (2) on every vertex whose faces changed since the last call.
  std::size_t fix_dirty_vertices() {
    std::size_t removed = 0;
    std::vector<std::uint32_t> work, touched;
    while (!dirty_.empty()) {
      work.swap(dirty_);
      dirty_.clear();
      std::sort(work.begin(), work.end());
      for (std::uint32_t v : work) dirty_flag_[v] = 0;
      // The check is read-only, so it runs in parallel; the fixes run serially in index order.
      std::vector<std::uint8_t> ok(work.size());
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, work.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
        std::vector<Corner> corners;
        for (std::size_t i = r.begin(); i < r.end(); ++i) ok[i] = single_fan(work[i], corners) ? 1 : 0;
      });
      for (std::size_t i = 0; i < work.size(); ++i) {
        const std::uint32_t v = work[i];
        if (ok[i]) continue;
        // An earlier fix in this sweep may have changed v: it is then dirty again and
        // re-checked in the next sweep, so checking the stale answer here is harmless.
        touched.clear();
        removed += fix_vertex(v, touched);  // marks the vertices of removed faces dirty
      }
    }
    return removed;
  }

  /// Step D over all boundary loops; `in_3d`: loops that ear clipping cannot triangulate get
  /// fill_shortest() (only in the last D: in the rounds, measured, the filled loops changed
  /// the later steps and raised the component count on noisy clouds).
  void fill_holes(std::size_t max_edges, RepairOutcome& out, bool in_3d = false) {
    // Only boundary vertices start a loop, and no vertex becomes one during this pass (faces
    // are added at loop vertices only, which are on the boundary already).
    const std::vector<std::uint32_t> open = collect_if(g_.size(), [&](std::size_t v) { return vface_[v] > 0 && vopen_[v] > 0; });
    if (open.empty()) return;  // closed (a clean sample): no scratch to set up
    // The last D also walks longer loops, for is_slit(), where at most kJoinMaxOpen of the
    // samples are on a boundary (as step I): on noisy overlapping scans a third are, and
    // their ~300 thin gaps took 0.1 s of fill_shortest() on bunny_scans_aligned (1,930 →
    // 1,695 loops; its --smooth mode is the one for such scans).
    const bool slits = in_3d && few_open(open.size());
    const std::size_t walk_limit = slits ? std::max(max_edges, kMaxSlitEdges) : max_edges;
    // Hole half-edges walked, one bit per slot in the original numbering (slot()); extra
    // edges created during the pass count as walked. The scratch of this step (and of step
    // G) lives for the call only: kept between calls, it was alive at the repair's peak, which
    // is here (bunny_scans_aligned: 9 MB, with the list of walked slots that reset the bits).
    const std::uint64_t slots_at_start = g_.entries() + extra_edges_;
    std::vector<std::uint64_t> walked((slots_at_start + 63) / 64, 0);
    auto visited = [&](std::uint64_t s) { return s >= slots_at_start || (walked[s / 64] >> (s % 64) & 1) != 0; };
    auto walk = [&](std::uint64_t s) { walked[s / 64] |= std::uint64_t{1} << (s % 64); };
    // The hole half-edges of every open vertex, read-only, in parallel: its only one (the
    // common case), or none when it has several. A vertex changed since (stamp_) is read
    // again when the walk reaches it. open_at maps a vertex to its place in `open`.
    const std::uint32_t pass_start = clock_;
    // (As two arrays: a pair is padded to 16 bytes, and this is alive at the repair's peak.)
    std::vector<std::uint64_t> single_slot(open.size());
    std::vector<std::uint32_t> single_to(open.size());
    std::vector<std::uint32_t> open_at(g_.size(), kNone);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, open.size(), 1024), [&](const auto& range) {
      std::vector<Corner> corners;
      std::vector<std::pair<std::uint64_t, std::uint32_t>> outs;
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        gather_corners(open[i], corners);
        hole_out(open[i], corners, outs);
        single_slot[i] = outs.size() == 1 ? outs[0].first : kNoSlot;
        single_to[i] = outs.size() == 1 ? outs[0].second : kNone;
        open_at[open[i]] = static_cast<std::uint32_t>(i);
      }
    });
    std::vector<Corner> corners;
    // The hole half-edges at v now: those of the parallel pass when v is unchanged.
    auto current = [&](std::uint32_t v, std::vector<std::pair<std::uint64_t, std::uint32_t>>& outs) {
      const std::uint32_t i = open_at[v];
      if (i != kNone && single_to[i] != kNone && unchanged_since(v, pass_start)) {
        outs.assign(1, {single_slot[i], single_to[i]});
        return;
      }
      gather_corners(v, corners);
      hole_out(v, corners, outs);
    };
    std::vector<std::uint32_t> loop;
    std::vector<std::pair<std::uint64_t, std::uint32_t>> starts, outs;
    for (std::uint32_t a : open) {
      if (vface_[a] == 0 || vopen_[a] == 0) continue;
      // The hole half-edges at a; filling a loop never makes a new one (its diagonals get
      // faces on both sides, and a failed fill is rolled back), so each is re-checked only.
      current(a, starts);
      for (auto [s, b] : starts) {
        // Hole half-edge a→b: unused, while b→a has a face.
        if (visited(s) || face_on(a, b) != kNone) continue;
        if (face_on(b, a) == kNone) continue;
        walk(s);
        loop.assign({a});
        std::uint32_t cur = b;
        bool ok = true;
        while (cur != a) {
          loop.push_back(cur);
          if (loop.size() > walk_limit) {
            ok = false;  // too long to be a small hole; later starts stop at visited slots
            break;
          }
          current(cur, outs);
          if (outs.size() != 1 || visited(outs[0].first)) {
            ok = false;  // pinched vertex or a walk into another loop: leave it
            break;
          }
          walk(outs[0].first);
          cur = outs[0].second;
        }
        if (!ok || loop.size() < 3) continue;
        {
          std::vector<std::uint32_t> sorted = loop;
          std::sort(sorted.begin(), sorted.end());
          if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) continue;
        }
        if (loop.size() == 3) {
          if (try_add(loop[0], loop[1], loop[2], false)) ++out.three_edge_holes;
          continue;
        }
        std::size_t open = 0;
        for (std::uint32_t v : loop) open += open_cell_[v] ? 1 : 0;
        if (2 * open >= loop.size()) continue;  // a sampled boundary: keep it open
        if (loop.size() > max_edges) {  // only with `slits` (walk_limit)
          const std::size_t added = is_slit(loop) ? fill_shortest(loop) : 0;
          if (added > 0) {
            ++out.holes_filled;
            ++out.holes_filled_3d;
            ++out.slits_filled;
            out.hole_triangles += added;
          }
          continue;
        }
        std::size_t added = clip_ears(loop);
        if (added == 0 && in_3d) {
          added = fill_shortest(loop);
          out.holes_filled_3d += added > 0 ? 1 : 0;
        }
        if (added > 0) {
          ++out.holes_filled;
          out.hole_triangles += added;
        }
      }
    }
  }

  /// Step F (see the header comment): close sharp concave boundary corners ("notches").
  /// Returns the triangles added.
  std::size_t fill_notches() {
    std::vector<std::uint32_t> next;
    std::vector<std::uint32_t> work = collect_if(g_.size(), [&](std::size_t v) { return vface_[v] > 0 && vopen_[v] == 2; });
    std::vector<std::pair<std::uint32_t, std::uint32_t>> ear;
    std::vector<Corner> corners;
    std::size_t added = 0;
    // Each pass only revisits the two neighbours of a filled corner; a deep notch or a slit
    // closes in a few passes. The bound keeps a pathological input linear.
    for (int pass = 0; pass < 64 && !work.empty(); ++pass) {
      // The tests before try_add read b's faces only: they run first, read-only and in
      // parallel, and again at a vertex b that changed since.
      const std::uint32_t pass_start = clock_;
      ear.resize(work.size());
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, work.size(), 1024), [&](const auto& range) {
        std::vector<Corner> scratch;
        for (std::size_t i = range.begin(); i != range.end(); ++i) ear[i] = notch_ear(work[i], scratch);
      });
      next.clear();
      for (std::size_t i = 0; i < work.size(); ++i) {
        const std::uint32_t b = work[i];
        if (vopen_[b] != 2) continue;
        const auto [a, c] = unchanged_since(b, pass_start) ? ear[i] : notch_ear(b, corners);
        if (a == kNone) continue;
        if (slot(c, a) == kNoSlot) {
          // No candidate edge: allowed when no longer than the ear's longest side (the angle
          // bound already keeps it under 2·sin(50°) ≈ 1.53 times that).
          add_extra_edge(c, a);
        }
        if (try_add(a, b, c, true)) {
          ++added;
          next.push_back(a);
          next.push_back(c);
        }
      }
      std::sort(next.begin(), next.end());
      next.erase(std::unique(next.begin(), next.end()), next.end());
      work.swap(next);
    }
    return added;
  }

  /// Step F's tests at b before try_add: the ear (a, c) that would close b, or kNone.
  std::pair<std::uint32_t, std::uint32_t> notch_ear(std::uint32_t b, std::vector<Corner>& corners) const {
    constexpr double kPi = 3.14159265358979323846;
    constexpr std::pair kNoEar{kNone, kNone};
    if (vopen_[b] != 2) return kNoEar;
    const double cos_max_ear = std::cos(kMaxEarAngleRad);
    // The loop through b: hole half-edges a→b and b→c (unused, opposite one used), from
    // b's corners: b→w used with w→b unused makes a = w, the reverse makes c.
    gather_corners(b, corners);
    std::uint32_t a = kNone, c = kNone;
    int ins = 0, outs = 0;
    for (const Corner& k : corners) {
      bool has_in = false, has_out = false;
      for (const Corner& m : corners) has_in |= m.u == k.w, has_out |= m.w == k.u;
      if (!has_in) a = k.w, ++ins;
      if (!has_out) c = k.u, ++outs;
    }
    if (ins != 1 || outs != 1 || a == c) return kNoEar;
    const Eigen::Vector3d pb = pos_.col(b);
    const Eigen::Vector3d pa = pos_.col(a), pc = pos_.col(c);
    const Eigen::Vector3d ba = pa - pb, bc = pc - pb;
    const double lab_sq = ba.squaredNorm(), lbc_sq = bc.squaredNorm();
    if (lab_sq == 0.0 || lbc_sq == 0.0) return kNoEar;
    const double cos_ear = ba.dot(bc) / std::sqrt(lab_sq * lbc_sq);
    if (cos_ear < cos_max_ear) return kNoEar;  // a mild bend of the boundary: keep it
    const double ear = std::acos(std::clamp(cos_ear, -1.0, 1.0));
    // Angles at b of its faces (b, w, u), summed in slot order.
    double mesh_angle = 0.0;
    for (const Corner& k : corners) {
      const Eigen::Vector3d e1 = pos_.col(k.w) - pb, e2 = pos_.col(k.u) - pb;
      mesh_angle += std::atan2(e1.cross(e2).norm(), e1.dot(e2));
    }
    // The ear must fill the gap around b and not overlap b's faces: b's faces plus the
    // ear make (about) a full turn.
    if (std::abs(mesh_angle + ear - 2.0 * kPi) > kFanTurnToleranceRad) return kNoEar;
    if (!agrees_with_normals(a, b, c)) return kNoEar;  // also refuses slivers
    return {a, c};
  }

  /// The hole half-edge leaving v (v→u unused, u→v used), when v has exactly one.
  std::uint32_t hole_next(std::uint32_t v, std::vector<Corner>& corners) const {
    gather_corners(v, corners);
    std::uint32_t next = kNone;
    int count = 0;
    for (const Corner& c : corners) {
      bool inner = false;
      for (const Corner& d : corners) inner |= d.w == c.u;
      if (!inner) next = c.u, ++count;
    }
    return count == 1 ? next : kNone;
  }

  /// true when triangle (a, b, c) faces the way of all three vertex normals within 60°.
  /// Twice the area at most 1e-12 of the longest squared edge: collinear in floating point
  /// (mesh_stats counts such faces as degenerate; range scans have exactly collinear rows).
  bool zero_area(std::uint32_t a, std::uint32_t b, std::uint32_t c) const {
    const Eigen::Vector3d ab = pos_.col(b) - pos_.col(a), ac = pos_.col(c) - pos_.col(a);
    const double longest_sq = std::max({ab.squaredNorm(), ac.squaredNorm(), (ac - ab).squaredNorm()});
    return !(ab.cross(ac).norm() > 1e-12 * longest_sq);
  }

  /// true when 2·area / longest edge² of (a, b, c) is at most `min_shape`.
  bool sliver(std::uint32_t a, std::uint32_t b, std::uint32_t c, double min_shape) const {
    const Eigen::Vector3d ab = pos_.col(b) - pos_.col(a), ac = pos_.col(c) - pos_.col(a);
    const double longest_sq = std::max({ab.squaredNorm(), ac.squaredNorm(), (ac - ab).squaredNorm()});
    return !(ab.cross(ac).norm() > min_shape * longest_sq);
  }

  bool agrees_with_normals(std::uint32_t a, std::uint32_t b, std::uint32_t c, double min_cos = kBridgeMinCos) const {
    const Eigen::Vector3d t = (pos_.col(b) - pos_.col(a)).cross(pos_.col(c) - pos_.col(a));
    const double len = t.norm();
    const double longest_sq = std::max({(pos_.col(b) - pos_.col(a)).squaredNorm(), (pos_.col(c) - pos_.col(b)).squaredNorm(),
                                        (pos_.col(a) - pos_.col(c)).squaredNorm()});
    // Slivers (smallest angle under ~10°) would hide a fold: refuse them.
    if (!(len > kBridgeMinShape * longest_sq)) return false;
    for (std::uint32_t v : {a, b, c}) {
      if (t.dot(nrm_.col(v)) < min_cos * len) return false;
    }
    return true;
  }

  /// Step G (see the header comment): bridge a strip-shaped gap with a quad of two
  /// triangles (a, b, x), (a, x, y) across hole half-edges a→b and x→y that face each other.
  /// One triangle alone would pinch x (or b); the pair attaches to both sides. Returns the
  /// quads added.
  std::size_t bridge_strips() {
    const std::size_t n = g_.size();
    // Loop labels and components: a quad joins the loops of two different components (the
    // pieces a crack cut apart). Labels go stale after a bridge: the loops it touched are
    // skipped for the rest of this pass (the next round relabels).
    // loop_id and succ (hole_next, valid while the loop is not stale) are kNone except at
    // the starts (every walk below visits starts only). For this call only (see fill_holes).
    // Walks start at boundary vertices with one hole (the mesh does not change here).
    const std::vector<std::uint32_t> starts = collect_if(n, [&](std::size_t v) { return vface_[v] > 0 && vopen_[v] == 2; });
    if (starts.empty()) return 0;
    std::vector<std::uint32_t> loop_id(n, kNone), succ(n, kNone);
    std::vector<std::uint32_t> loop_component;
    std::vector<std::uint8_t> loop_stale;
    std::vector<std::uint32_t> walk;
    // Every walk below visits starts only (a vertex reached with vopen_ ≠ 2 ends it), so
    // each start's hole_next is found first, read-only and in parallel.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, starts.size(), 1024), [&](const auto& range) {
      std::vector<Corner> corners;
      for (std::size_t i = range.begin(); i != range.end(); ++i) succ[starts[i]] = hole_next(starts[i], corners);
    });
    for (std::uint32_t v : starts) {
      if (loop_id[v] != kNone) continue;
      walk.clear();
      std::uint32_t cur = v;
      bool closed = false;
      while (walk.size() <= n) {
        walk.push_back(cur);
        loop_id[cur] = kNone - 1;  // visiting
        cur = succ[cur];
        if (cur == kNone || vopen_[cur] != 2) break;
        if (cur == v) {
          closed = true;
          break;
        }
        if (loop_id[cur] != kNone) break;  // ran into another walk: not a simple loop
      }
      const std::uint32_t id = static_cast<std::uint32_t>(loop_stale.size());
      loop_stale.push_back(closed ? 0 : 1);
      loop_component.push_back(v);
      for (std::uint32_t w : walk) loop_id[w] = id;
    }
    // Components only matter with two loops or more (the common clean case has none), and
    // are computed on the first pair of loops that could be bridged (a union-find over all
    // faces is the costly part of this pass at 1M points).
    if (loop_stale.size() < 2) return 0;
    bool labelled = false;
    auto components = [&] {
      if (labelled) return;
      labelled = true;
      const std::vector<std::uint32_t> comp = vertex_components();
      for (std::uint32_t& c : loop_component) c = comp[c];
    };
    std::size_t added = 0;
    // Only labelled vertices pass the first test below: visit them in index order. Every
    // start is labelled, and only starts are (see above), so that is `starts` (a sorted copy
    // of the walked vertices took 5 ms on bunny_scans_aligned).
    const std::vector<std::uint32_t>& order = starts;
    // The loop tests of the candidates x (of b = succ[a]) read labels fixed for this pass,
    // and loops only go stale: they run first, read-only and in parallel, and the x that
    // pass are kept per a, in row order, for the serial pass (their y is succ[x], fixed for
    // the pass). A window of starts at a time: all of them at once held ~6 pairs per start,
    // 5.7 MB at the repair's peak on bunny_scans_aligned. The serial pass tests staleness
    // again, so what a later window's tests drop because of an earlier window's bridges it
    // would have skipped anyway: the outcome does not depend on the window.
    constexpr std::size_t kBlock = 1024, kWindowBlocks = 16;
    std::vector<std::vector<std::uint32_t>> pairs(kWindowBlocks);
    std::vector<std::uint32_t> pair_count(kBlock * kWindowBlocks, 0);
    for (std::size_t window = 0; window < order.size(); window += kBlock * kWindowBlocks) {
      const std::size_t window_end = std::min(order.size(), window + kBlock * kWindowBlocks);
      const std::size_t blocks = (window_end - window + kBlock - 1) / kBlock;
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
        std::vector<std::uint32_t>& out = pairs[blk];
        out.clear();
        for (std::size_t i = window + blk * kBlock, end = std::min(window_end, window + (blk + 1) * kBlock); i < end; ++i) {
          std::uint32_t& count = pair_count[i - window];
          count = 0;
          const std::uint32_t a = order[i];
          if (loop_id[a] >= loop_stale.size() || loop_stale[loop_id[a]]) continue;
          const std::uint32_t la = loop_id[a];
          const std::uint32_t b = succ[a];
          if (b == kNone || loop_id[b] != la) continue;
          const std::size_t before = out.size();
          for (std::uint64_t s = g_.offsets[b]; s < g_.offsets[b + 1]; ++s) {
            const std::uint32_t x = g_.at(b, s);
            const std::uint32_t lx = loop_id[x];  // kNone unless x is on a labelled loop
            if (x == a || lx >= loop_stale.size() || loop_stale[lx] || lx == la) continue;
            const std::uint32_t y = succ[x];
            if (y == kNone || y == a || y == b || loop_id[y] != lx) continue;
            out.push_back(x);
          }
          count = static_cast<std::uint32_t>(out.size() - before);
        }
      });
      for (std::size_t i = window, at = 0; i < window_end; at += pair_count[i - window], ++i) {
        if ((i - window) % kBlock == 0) at = 0;
        if (pair_count[i - window] == 0) continue;
        const std::uint32_t a = order[i];
        if (vface_[a] == 0 || vopen_[a] != 2 || loop_stale[loop_id[a]]) continue;
        const std::uint32_t la = loop_id[a];
        const std::uint32_t b = succ[a];
        const Eigen::Vector3d pa = pos_.col(a), pb = pos_.col(b);
        // Candidates x of b on a boundary, with their hole half-edge x→y, y a candidate of a.
        std::uint32_t best_x = kNone, best_y = kNone;
        double best_len = std::numeric_limits<double>::infinity();
        const std::uint32_t* list = pairs[(i - window) / kBlock].data() + at;
        for (std::uint32_t j = 0; j < pair_count[i - window]; ++j) {
          const std::uint32_t x = list[j], y = succ[x];
          const std::uint32_t lx = loop_id[x];
          if (loop_stale[lx]) continue;
          // Across loops of one component a quad would add a handle; across one loop it only
          // splits the hole (measured: no gain, and more loops left open on a 1M-point torus).
          // The labels are those of the mesh before the first bridge: once known, this cheap
          // test goes first (the tests are a conjunction).
          if (labelled && loop_component[lx] == loop_component[la]) continue;
          if (edge_has_face(b, x) || edge_has_face(a, x)) continue;
          if (slot(a, y) == kNoSlot || slot(a, x) == kNoSlot || edge_has_face(a, y)) continue;
          if (!agrees_with_normals(a, b, x, bridge_min_cos_) || !agrees_with_normals(a, x, y, bridge_min_cos_)) continue;
          components();
          if (loop_component[lx] == loop_component[la]) continue;
          // Shortest diagonals: the pair closest to a Delaunay split of the quad.
          const double len = (pos_.col(x) - pa).squaredNorm() + (pos_.col(y) - pb).squaredNorm();
          if (len < best_len) best_len = len, best_x = x, best_y = y;
        }
        if (best_x == kNone) continue;
        const std::uint32_t first = static_cast<std::uint32_t>(faces_.size());
        if (!try_add(a, b, best_x, false)) continue;
        if (!try_add(a, best_x, best_y, true)) {
          remove(first);
          continue;
        }
        loop_stale[la] = 1;
        loop_stale[loop_id[best_x]] = 1;
        ++added;
      }
    }
    return added;
  }

  /// Component label per vertex over the live faces: the smallest vertex id of its component
  /// (a union–find that keeps the smaller root, so labels do not depend on the union order:
  /// the faces are united in parallel; serially this was ~17 ms per call on
  /// bunny_scans_aligned and ~35 ms at 1M points).
  std::vector<std::uint32_t> vertex_components() const {
    ConcurrentSets sets(g_.size(), -1);  // -1: in the repair's task arena
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces_.size(), 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t f = r.begin(); f != r.end(); ++f) {
        if (!alive_[f]) continue;
        const Triangle& t = faces_[f];
        sets.unite(t[0], t[1]);
        sets.unite(t[0], t[2]);
      }
    });
    return std::move(sets).roots(-1);
  }

  /// Step I (see the header comment), first half: remove the faces of the islands (as step H
  /// finds debris) and run steps B/C once more, so that their samples may join the surface
  /// around them. Returns the faces removed; settle_islands() decides which islands return.
  std::size_t release_islands() {
    const std::size_t n = g_.size();
    // An island has a boundary: a closed mesh (a clean closed sample) has none to join. On
    // noisy or overlapping scans a third of the samples are on a boundary, and this step
    // (a pass over all faces for the components, one over the add-back lists) was 8% of the
    // repair on bunny_scans_aligned: it runs where at most kJoinMaxOpen of them are.
    const std::size_t open = static_cast<std::size_t>(std::count_if(vopen_.begin(), vopen_.end(), [](std::uint32_t o) { return o > 0; }));
    if (open == 0 || !few_open(open)) return 0;
    const Debris debris = find_debris();
    if (debris.faces.empty()) return 0;
    // Islands numbered by their lowest face id, each with its faces in id order.
    std::unordered_map<std::uint32_t, std::uint32_t> island_of;
    std::vector<std::vector<Triangle>> islands;
    for (std::size_t i = 0; i < debris.faces.size(); ++i) {
      const std::uint32_t f = debris.faces[i];
      const auto [it, fresh] = island_of.emplace(debris.component[i], static_cast<std::uint32_t>(islands.size()));
      if (fresh) islands.emplace_back();
      islands[it->second].push_back(faces_[f]);
      remove(f);
    }
    std::size_t released = 0;
    std::vector<std::uint8_t> freed(n, 0);
    for (const auto& faces : islands) {
      released += faces.size();
      for (const Triangle& t : faces) freed[t[0]] = freed[t[1]] = freed[t[2]] = 1;
    }
    islands_ = std::move(islands);
    island_start_ = faces_.size();
    fix_dirty_vertices();  // no faces are left at the islands' vertices: nothing to drop
    // Steps B/C on the triangles at the islands' samples only, so that settle_islands() can
    // take back exactly what they added.
    for (int want : {2, 1}) {
      for (std::uint32_t c : add_back_[want - 1]) {
        const Triangle t = candidate(c);  // by value: try_add may move the face list
        if ((freed[t[0]] || freed[t[1]] || freed[t[2]]) && !sliver(t[0], t[1], t[2], kJoinMinShape)) try_add(t[0], t[1], t[2], true);
      }
    }
    return released;
  }

  /// Step I, second half: an island whose samples did not all get faces loses the faces added
  /// at them since release_islands() and gets its own faces back (its samples stay used).
  /// Faces added between two islands join both: taking them back may undo another island's
  /// join, so this repeats until every island has joined or is back. Returns the islands
  /// that joined the surface.
  std::size_t settle_islands() {
    const std::size_t count = islands_.size();
    std::vector<std::vector<std::uint32_t>> verts(count);
    for (std::size_t i = 0; i < count; ++i) {
      for (const Triangle& t : islands_[i]) verts[i].insert(verts[i].end(), t.begin(), t.end());
      std::sort(verts[i].begin(), verts[i].end());
      verts[i].erase(std::unique(verts[i].begin(), verts[i].end()), verts[i].end());
    }
    std::vector<std::uint8_t> back(count, 0), at_failing(g_.size(), 0);
    std::vector<std::uint32_t> failing;
    for (;;) {
      failing.clear();
      for (std::uint32_t i = 0; i < count; ++i) {
        if (!back[i] && std::any_of(verts[i].begin(), verts[i].end(), [&](std::uint32_t v) { return vface_[v] == 0; })) failing.push_back(i);
      }
      if (failing.empty()) break;
      for (std::uint32_t i : failing) {
        for (std::uint32_t v : verts[i]) at_failing[v] = 1;
      }
      for (std::size_t f = island_start_; f < faces_.size(); ++f) {
        const Triangle& t = faces_[f];
        if (alive_[f] && (at_failing[t[0]] || at_failing[t[1]] || at_failing[t[2]])) remove(static_cast<std::uint32_t>(f));
      }
      fix_dirty_vertices();
      // Its vertices have no faces now, and its edges join only them: every face goes back.
      for (std::uint32_t i : failing) {
        for (const Triangle& t : islands_[i]) try_add(t[0], t[1], t[2], false);
        for (std::uint32_t v : verts[i]) at_failing[v] = 0;
        back[i] = 1;
      }
      fix_dirty_vertices();
    }
    islands_.clear();
    return static_cast<std::size_t>(std::count(back.begin(), back.end(), std::uint8_t{0}));
  }

  /// Step H (see the header comment): remove components of at most kDebrisFaces faces when
  /// another component is at least kDebrisRatio times larger. Returns the faces removed.
  std::size_t remove_debris() {
    const Debris debris = find_debris();
    for (const std::uint32_t f : debris.faces) remove(f);
    return debris.faces.size();
  }

  /// The live faces of components of at most kDebrisFaces faces, when another component has
  /// at least kDebrisRatio × kDebrisFaces (none otherwise), in id order, with each face's
  /// component label (vertex_components()). Steps H and I read debris alike.
  struct Debris {
    std::vector<std::uint32_t> faces, component;
  };
  Debris find_debris() const {
    const std::vector<std::uint32_t> comp = vertex_components();
    std::vector<std::uint32_t> size(g_.size(), 0);
    std::uint32_t largest = 0;
    for (std::size_t f = 0; f < faces_.size(); ++f) {
      if (alive_[f]) largest = std::max(largest, ++size[comp[faces_[f][0]]]);
    }
    Debris out;
    if (largest < kDebrisRatio * kDebrisFaces) return out;
    for (std::size_t f = 0; f < faces_.size(); ++f) {
      const std::uint32_t c = comp[faces_[f][0]];
      if (alive_[f] && size[c] <= kDebrisFaces) {
        out.faces.push_back(static_cast<std::uint32_t>(f));
        out.component.push_back(c);
      }
    }
    return out;
  }

  /// Ear clipping of a loop whose half-edges v_i→v_{i+1} are unused (the hole runs
  /// counter-clockwise about the mean normal). All-or-nothing.
  std::size_t clip_ears(std::vector<std::uint32_t> loop) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (std::uint32_t v : loop) {
      mean += nrm_.col(v);
      centre += pos_.col(v);
    }
    if (mean.norm() < 1e-12) return 0;
    mean.normalize();
    centre /= static_cast<double>(loop.size());
    const Eigen::Vector3d u = mean.unitOrthogonal();
    const Eigen::Vector3d w = mean.cross(u);
    auto p2 = [&](std::uint32_t v) {
      const Eigen::Vector3d d = pos_.col(v) - centre;
      return Eigen::Vector2d(d.dot(u), d.dot(w));
    };
    auto cross2 = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); };
    // A diagonal that is no candidate edge may be at most twice the longest loop edge.
    double max_diagonal_sq = 0.0;
    for (std::size_t i = 0; i < loop.size(); ++i) {
      max_diagonal_sq = std::max(max_diagonal_sq, (pos_.col(loop[i]) - pos_.col(loop[(i + 1) % loop.size()])).squaredNorm());
    }
    max_diagonal_sq *= 4.0;
    // Projected points, and whether the mesh allows the diagonal of the ear at i (the mesh
    // does not change while the ears are planned), kept aligned with `loop`: only the two
    // neighbours of a clipped ear get a new diagonal.
    std::vector<Eigen::Vector2d> pt(loop.size());
    for (std::size_t i = 0; i < loop.size(); ++i) pt[i] = p2(loop[i]);
    auto diagonal_allowed = [&](std::uint32_t a, std::uint32_t c) {
      if (edge_has_face(a, c)) return false;  // the diagonal exists already
      return slot(c, a) != kNoSlot || !((pos_.col(a) - pos_.col(c)).squaredNorm() > max_diagonal_sq);
    };
    std::vector<std::uint8_t> allowed(loop.size());
    for (std::size_t i = 0, k = loop.size(); i < k; ++i) allowed[i] = diagonal_allowed(loop[(i + k - 1) % k], loop[(i + 1) % k]) ? 1 : 0;
    // Per ear, while its three vertices stay: convex or not, and a loop point inside it (its
    // "blocker", by place in the original loop) or its score. An empty ear stays empty as
    // points are clipped; a blocked one is tested again only once its blocker is clipped.
    struct Ear {
      bool known = false, convex = false;
      std::uint32_t blocker = 0;  // 0: not tested; kNone: empty; else 1 + its place
      double score = 0.0;
    };
    std::vector<Ear> ear(loop.size());
    std::vector<std::uint32_t> place(loop.size());  // original place of each loop point
    for (std::size_t i = 0; i < loop.size(); ++i) place[i] = static_cast<std::uint32_t>(i);
    std::vector<std::uint8_t> clipped(loop.size(), 0);
    std::vector<std::array<std::uint32_t, 3>> planned;
    // Diagonals planned but not yet in the mesh, to refuse using one twice.
    std::vector<std::pair<std::uint32_t, std::uint32_t>> diagonals;
    while (loop.size() > 3) {
      const std::size_t k = loop.size();
      std::size_t best = k;
      double best_score = -1.0;
      for (std::size_t i = 0; i < k; ++i) {
        const std::size_t ia = i == 0 ? k - 1 : i - 1, ic = i + 1 == k ? 0 : i + 1;  // no division
        const std::uint32_t a = loop[ia], b = loop[i], c = loop[ic];
        const Eigen::Vector2d& pa = pt[ia];
        const Eigen::Vector2d& pb = pt[i];
        const Eigen::Vector2d& pc = pt[ic];
        Ear& e = ear[i];
        if (!e.known) {
          e.known = true;
          e.convex = !(cross2(pb - pa, pc - pb) <= 0.0);  // else a reflex vertex
          e.blocker = 0;                                  // not tested yet
        }
        if (!e.convex) continue;
        if (!allowed[i]) continue;
        const auto key = std::minmax(a, c);
        if (std::find(diagonals.begin(), diagonals.end(), std::pair{key.first, key.second}) != diagonals.end()) continue;
        if (e.blocker != kNone && (e.blocker == 0 || clipped[e.blocker - 1])) {
          e.blocker = kNone;
          for (std::size_t j = 0; j < k; ++j) {
            const std::uint32_t x = loop[j];
            if (x == a || x == b || x == c) continue;
            const Eigen::Vector2d& px = pt[j];
            if (cross2(pb - pa, px - pa) >= 0.0 && cross2(pc - pb, px - pb) >= 0.0 && cross2(pa - pc, px - pc) >= 0.0) {
              e.blocker = place[j] + 1;
              break;
            }
          }
          // Prefer the best-shaped ear: the largest smallest angle (via normalised area).
          const double area = cross2(pb - pa, pc - pa);
          const double perim_sq = (pb - pa).squaredNorm() + (pc - pb).squaredNorm() + (pa - pc).squaredNorm();
          e.score = area / perim_sq;
        }
        if (e.blocker != kNone) continue;
        if (e.score > best_score) {
          best_score = e.score;
          best = i;
        }
      }
      if (best == k) return 0;
      const std::uint32_t a = loop[(best + k - 1) % k], b = loop[best], c = loop[(best + 1) % k];
      planned.push_back({a, b, c});
      const auto key = std::minmax(a, c);
      diagonals.emplace_back(key.first, key.second);
      clipped[place[best]] = 1;
      const auto at = static_cast<std::ptrdiff_t>(best);
      loop.erase(loop.begin() + at);
      pt.erase(pt.begin() + at);
      allowed.erase(allowed.begin() + at);
      ear.erase(ear.begin() + at);
      place.erase(place.begin() + at);
      const std::size_t m = loop.size();
      for (std::size_t i : {(best + m - 1) % m, best % m}) {
        allowed[i] = diagonal_allowed(loop[(i + m - 1) % m], loop[(i + 1) % m]) ? 1 : 0;
        ear[i] = Ear{};
      }
    }
    planned.push_back({loop[0], loop[1], loop[2]});
    return add_planned(planned);
  }

  /// Step D, last round: whether a loop longer than max_hole_edges is a slit, a gap whose
  /// two sides run within about a sample spacing of each other (kSlitMinThin of its vertices
  /// have a candidate on the loop across it, kSlitMinSteps places away along it or more).
  /// These are the cracks along sharp creases (CAD parts): there the fans of the samples on
  /// the two faces project the crease differently and disagree, and the gap left is one long
  /// loop (fandisk: loops of 348, 112 and 72 edges whose sides are 0.9 mean edges apart; the
  /// rows along its creases are much closer than its samples along them, so the gaps' sides
  /// are not ears that step F could close). fill_shortest() closes a slit in 3D with its
  /// short diagonals across. A round hole or a scan's rim is not thin and stays open.
  bool is_slit(const std::vector<std::uint32_t>& loop) const {
    const std::size_t k = loop.size();
    double mean = 0.0;
    for (std::size_t i = 0; i < k; ++i) mean += (pos_.col(loop[i]) - pos_.col(loop[(i + 1) % k])).norm();
    mean /= static_cast<double>(k);
    if (!(mean > 0.0)) return false;
    std::unordered_map<std::uint32_t, std::uint32_t> place;
    place.reserve(2 * k);
    for (std::size_t i = 0; i < k; ++i) place.emplace(loop[i], static_cast<std::uint32_t>(i));
    const double across_sq = (kSlitAcross * mean) * (kSlitAcross * mean);
    std::size_t thin = 0;
    for (std::size_t i = 0; i < k; ++i) {
      const std::uint32_t v = loop[i];
      for (std::uint64_t e = g_.offsets[v]; e < g_.offsets[v + 1]; ++e) {
        const auto it = place.find(g_.at(v, e));
        if (it == place.end()) continue;
        const std::size_t j = it->second, d = i > j ? i - j : j - i;
        if (std::min(d, k - d) >= kSlitMinSteps && (pos_.col(v) - pos_.col(it->first)).squaredNorm() <= across_sq) {
          ++thin;
          break;
        }
      }
    }
    return static_cast<double>(thin) >= kSlitMinThin * static_cast<double>(k);
  }

  /// Adds a hole's planned triangles (each closing v_a→v_b→v_c with the diagonal v_c–v_a),
  /// all or nothing: when one conflicts after all, the ones added are rolled back. Returns
  /// the triangles added.
  std::size_t add_planned(const std::vector<std::array<std::uint32_t, 3>>& planned) {
    const std::size_t first = faces_.size();
    for (const auto& t : planned) add_extra_edge(t[2], t[0]);
    for (const auto& t : planned) {
      if (!try_add(t[0], t[1], t[2], false)) {
        for (std::size_t f = first; f < faces_.size(); ++f) remove(static_cast<std::uint32_t>(f));
        return 0;
      }
    }
    return planned.size();
  }

  /// Step D's fallback when ear clipping finds no triangulation (the loop does not project to
  /// a simple polygon): the triangulation of the loop in 3D whose diagonals are shortest in
  /// total, by dynamic programming over its sub-chains (O(k³), k ≤ max_hole_edges, or
  /// kMaxSlitEdges for a slit). Diagonals
  /// as in clip_ears(). Only a loop that faces the way of the faces along it: the loop of an
  /// island runs the other way round (its faces are inside it), and filling it would add the
  /// island's faces reversed. All-or-nothing; returns the triangles added.
  std::size_t fill_shortest(const std::vector<std::uint32_t>& loop) {
    const std::size_t k = loop.size();
    auto normal_of = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
      return Eigen::Vector3d((pos_.col(b) - pos_.col(a)).cross(pos_.col(c) - pos_.col(a)).normalized());
    };
    // The loop's vector area (the way a patch spanning it faces) against the unit normals of
    // the faces across its edges.
    Eigen::Vector3d area = Eigen::Vector3d::Zero(), around = Eigen::Vector3d::Zero();
    double max_diagonal_sq = 0.0;
    for (std::size_t i = 0; i < k; ++i) {
      const std::uint32_t a = loop[i], b = loop[(i + 1) % k];
      area += pos_.col(a).cross(pos_.col(b));
      const std::uint32_t f = face_on(b, a);
      if (f != kNone) around += normal_of(faces_[f][0], faces_[f][1], faces_[f][2]);
      max_diagonal_sq = std::max(max_diagonal_sq, (pos_.col(a) - pos_.col(b)).squaredNorm());
    }
    if (!(around.dot(area) > 0.0)) return 0;
    max_diagonal_sq *= 4.0;  // as in clip_ears()
    constexpr double kInf = std::numeric_limits<double>::infinity();
    // Each loop vertex's farthest candidate: a pair farther apart is no candidate edge (the
    // graph is symmetric), so most long pairs need no search (slits of hundreds of edges).
    std::vector<double> reach_sq(k, 0.0);
    for (std::size_t i = 0; i < k; ++i) {
      const std::uint32_t v = loop[i];
      for (std::uint64_t e = g_.offsets[v]; e < g_.offsets[v + 1]; ++e) {
        reach_sq[i] = std::max(reach_sq[i], (pos_.col(g_.at(v, e)) - pos_.col(v)).squaredNorm());
      }
    }
    // length[i·k + j] (i < j): the length of diagonal v_i–v_j, kInf where it may not be one.
    std::vector<double> length(k * k, kInf);
    for (std::size_t i = 0; i < k; ++i) {
      for (std::size_t j = i + 2; j < k; ++j) {
        if (i == 0 && j == k - 1) continue;  // the loop edge v_{k-1}→v_0
        const std::uint32_t a = loop[i], c = loop[j];
        const double d_sq = (pos_.col(a) - pos_.col(c)).squaredNorm();
        if (d_sq > max_diagonal_sq) {  // then only a candidate edge, or one with an extra slot
          const bool may_be_edge = d_sq <= reach_sq[j] || (!has_extra_.empty() && has_extra_[c] != 0);
          if (!may_be_edge || slot(c, a) == kNoSlot) continue;
        }
        if (edge_has_face(a, c)) continue;
        length[i * k + j] = std::sqrt(d_sq);
      }
    }
    // cost[i·k + j]: the shortest total of diagonals triangulating the chain v_i..v_j closed
    // by v_j–v_i; apex[i·k + j]: the third vertex of its triangle on v_j–v_i.
    std::vector<double> cost(k * k, kInf);
    std::vector<std::uint32_t> apex(k * k, 0);
    for (std::size_t i = 0; i + 1 < k; ++i) cost[i * k + i + 1] = 0.0;
    for (std::size_t span = 2; span < k; ++span) {
      for (std::size_t i = 0; i + span < k; ++i) {
        const std::size_t j = i + span;
        const double own = span == k - 1 ? 0.0 : length[i * k + j];
        if (own == kInf) continue;
        double best = kInf;
        for (std::size_t m = i + 1; m < j; ++m) {
          const double c = cost[i * k + m] + cost[m * k + j];
          // Strictly less: ties keep the lowest m (deterministic).
          if (c < best && !zero_area(loop[i], loop[m], loop[j])) best = c, apex[i * k + j] = static_cast<std::uint32_t>(m);
        }
        if (best < kInf) cost[i * k + j] = best + own;
      }
    }
    if (cost[k - 1] == kInf) return 0;
    std::vector<std::array<std::uint32_t, 3>> planned;
    std::vector<std::pair<std::size_t, std::size_t>> chains{{0, k - 1}};
    while (!chains.empty()) {
      const auto [i, j] = chains.back();
      chains.pop_back();
      if (j - i < 2) continue;
      const std::size_t m = apex[i * k + j];
      planned.push_back({loop[i], loop[m], loop[j]});  // in loop order: uses v_i→v_m, v_m→v_j
      chains.emplace_back(i, m);
      chains.emplace_back(m, j);
    }
    return add_planned(planned);
  }

  RepairOutcome finish(RepairOutcome out) {
    // Live faces in id order, compacted in place (a separate output list was a second copy of
    // the mesh at the repair's peak): each block packs its own live faces at its start in
    // parallel, then the packed runs move down in block order (each run's target lies below
    // its source, and below the later runs' sources too only after they moved: in order).
    constexpr std::size_t kBlock = 1 << 16;
    const std::size_t blocks = (faces_.size() + kBlock - 1) / kBlock;
    std::vector<std::size_t> live(blocks, 0);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t at = b * kBlock;
      for (std::size_t f = b * kBlock, end = std::min(faces_.size(), (b + 1) * kBlock); f < end; ++f) {
        if (alive_[f]) faces_[at++] = faces_[f];
      }
      live[b] = at - b * kBlock;
    });
    std::size_t at = 0;
    for (std::size_t b = 0; b < blocks; ++b) {
      if (at != b * kBlock) {
        std::memmove(faces_.data() + at, faces_.data() + b * kBlock, live[b] * sizeof(Triangle));
      }
      at += live[b];
    }
    faces_.resize(at);
    out.triangles = std::move(faces_);
    out.vertex_faces = std::move(vface_);
    out.vertex_open = std::move(vopen_);
    out.spare_slots = spare_slots_;
    return out;
  }

 private:
  const CandidateGraph& g_;
  const Eigen::Matrix3Xd& pos_;
  const Eigen::Matrix3Xd& nrm_;
  std::span<const std::uint8_t> open_cell_;
  std::vector<std::uint32_t, UninitializedAllocator<std::uint32_t>> slot_face_;
  std::vector<Triangle> faces_;
  std::vector<std::uint8_t> seen_;               ///< per candidate, until step A is done
  bool unique_edges_ = false;                    ///< CandidateTriangles::unique_directed_edges
  std::vector<Triangle> serial_candidates_;      ///< the candidates, with serial_step_a only
  std::vector<std::uint8_t> alive_;
  std::vector<std::uint32_t> vface_, vopen_;
  std::vector<std::uint32_t> fan_order_, fan_id_, fan_size_;  ///< fix_vertex scratch
  std::vector<std::uint8_t> dirty_flag_;
  std::vector<std::vector<Triangle>> islands_;  ///< step I: the released islands' faces
  std::size_t island_start_ = 0;                ///< step I: first face added after the release
  std::vector<Corner> fan_corners_;                 ///< fix_vertex scratch
  std::size_t max_row_ = 0;                    ///< longest row of the candidate graph
  std::vector<std::uint32_t> add_back_[2];     ///< see add_back()
  std::vector<std::uint32_t> dirty_;
  /// Time of the last change at each vertex (touch()); clock_ counts changes from 1 and
  /// saturates at kNone. tried_ is when each add_back() triangle was last tried (0: never).
  std::vector<std::uint32_t> stamp_;
  std::uint32_t clock_ = 1;
  bool reference_ = false;  ///< RepairSettings::reference_steps
  bool all_slots_ = false;  ///< RepairSettings::all_slots
  double bridge_min_cos_ = kBridgeMinCosClean;  ///< step G (set_scale_space_mode())
  std::vector<std::uint32_t> tried_[2];
  std::vector<std::uint64_t> mask_, rank_;  ///< graph positions with a compact slot (build_slots())
  std::vector<std::uint64_t> given_;        ///< graph positions given a slot later (new_slot())
  /// Per candidate edge, until step A: its place in its row (kFarEdge: search it).
  std::vector<std::uint8_t, UninitializedAllocator<std::uint8_t>> edge_at_;
  std::uint64_t base_ = 0;                  ///< compact slots; extra slots follow
  std::uint64_t extra_edges_ = 0;           ///< add_extra_edge's edges (not candidate edges)
  std::size_t spare_slots_ = 0;             ///< RepairOutcome::spare_slots
  std::unordered_map<std::uint64_t, std::uint64_t> extra_slot_;       ///< key(a, b) → slot
  std::vector<std::uint8_t> has_extra_;  ///< per vertex: has extra slots (sized with the first one)
  std::vector<std::uint32_t> slot_target_;                             ///< target of extra slots
  std::vector<std::uint64_t> extra_order_;  ///< place of extra slots in the original numbering
  std::unordered_map<std::uint32_t, std::vector<std::uint64_t>> extra_out_;  ///< vertex → extra slots
};

}  // namespace

RepairOutcome repair_mesh(const CandidateGraph& graph, std::span<const FanTriangle> candidates,
                          const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
                          std::span<const std::uint8_t> open_cell, const RepairSettings& settings) {
  CandidateTriangles list;
  list.faces.reserve(candidate_capacity(candidates.size()));
  list.seen.reserve(candidates.size());
  for (const FanTriangle& t : candidates) {
    list.faces.push_back({t.a, t.b, t.c});
    list.seen.push_back(t.seen);
  }
  return repair_mesh(graph, std::move(list), positions, normals, open_cell, settings);
}

RepairOutcome repair_mesh(const CandidateGraph& graph, CandidateTriangles&& candidates,
                          const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals,
                          std::span<const std::uint8_t> open_cell, const RepairSettings& settings) {
  Repair r(graph, positions, normals, open_cell, settings.reference_steps, settings.all_slots);
  if (settings.remove_debris) r.set_scale_space_mode();
  RepairOutcome out;
  const std::size_t count = candidates.faces.size();
  r.adopt(std::move(candidates));
  // Face ids are candidate indices; gather_link reads them as non-negative 32-bit integers.
  if (settings.serial_step_a || count >= (std::size_t{1} << 31)) {
    r.add_consistent_serial();
  } else {
    r.add_consistent();
  }
  // Step A's per-candidate arrays (and the slots' place table) are free now: their pages go
  // back, rather than staying resident under the growth of the steps after.
  if (settings.release_free_bytes > 0) release_free_memory(settings.release_free_bytes);
  out.removed_nonmanifold += r.fix_dirty_vertices();
  if (settings.add_back) {
    for (int round = 0; round < 3; ++round) {
      out.added_back += r.add_back_round();
      out.bridges += r.bridge_strips();
      if (settings.release_free_bytes > 0) release_free_memory(settings.release_free_bytes);  // step G's labels
      r.fill_holes(std::max<std::size_t>(settings.max_hole_edges, 3), out);
      const std::size_t removed = r.fix_dirty_vertices();
      out.removed_nonmanifold += removed;
      if (removed == 0 && round > 0) break;
    }
    // Step F last: before step D it would nibble at small holes that D fills as one polygon
    // and leave some of them unfillable (measured: 15 loops instead of 1 on a 1M torus).
    const std::size_t notches = r.fill_notches();
    out.notch_triangles += notches;
    out.hole_triangles += notches;
    if (r.release_islands() > 0) out.islands_joined = r.settle_islands();
    // The last D also runs without notches, for its 3D fallback.
    r.fill_holes(std::max<std::size_t>(settings.max_hole_edges, 3), out, true);
    out.removed_nonmanifold += r.fix_dirty_vertices();
  }
  if (settings.add_back && settings.remove_debris) out.removed_debris = r.remove_debris();
  return r.finish(std::move(out));
}

void release_free_memory(std::size_t min_free) {
#if defined(__GLIBC__) && __GLIBC_PREREQ(2, 33)
  // A trim hands back every free page, and the next stage faults them in again; on virtual
  // machines a page fault costs microseconds (the 36k-point bunny spent a third of its run
  // re-faulting what three trims gave back). Only worth it when much is free: ~40-64 MB at
  // 1M points, a few MB on the bunny.
  if (mallinfo2().fordblks >= min_free) malloc_trim(0);
#elif defined(__GLIBC__)
  (void)min_free;
  malloc_trim(0);
#else
  (void)min_free;
#endif
}

}  // namespace tessera::detail
