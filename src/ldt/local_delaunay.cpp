// The per-point Delaunay-neighbour pass of LDT (dissertation §4.4–4.5).
//
// It runs once or twice for every sample, on a dozen or two points, so it is written for
// short inputs: the points are copied once into flat arrays in angular order (the scan then
// reads them without indirection), and the origin is one more slot of those arrays (dual
// (0, 0)) instead of a special case.

#include "ldt/local_delaunay.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace tessera::detail {

namespace {
constexpr double kCocircularTolerance = 1e-4;
/// Added points up to which they are rank-sorted (quadratic, but without branches).
constexpr std::size_t kRankSortMaxPoints = 32;
inline double cross(double ax, double ay, double bx, double by) { return ax * by - ay * bx; }
}  // namespace

namespace {

/// The pass on points[0, n), with points[0, from) keyed and sorted by the previous call.
void solve(std::span<const Eigen::Vector2d> points, std::span<const std::uint32_t> rank,
           std::span<const std::uint32_t> ids, std::uint32_t self, std::size_t from, LocalFanScratch& scratch,
           LocalFan& out) {
  out.neighbors.clear();
  out.closes.clear();
  out.open = false;
  const std::size_t n = points.size();
  if (n == 0) return;

  // Step 4: angular order; ties (same direction) keep the nearest, ties of that by rank.
  auto& key = scratch.key;
  auto& len = scratch.len_sq;
  key.resize(n + 1);  // one past the last: the rank sort's padding
  len.resize(n);
  scratch.dual_x.resize(n);
  scratch.dual_y.resize(n);
  std::size_t at = from;
#if defined(__SSE2__)
  // Two points at a time (packed divisions; each lane rounds as the scalar loop below).
  for (; at + 2 <= n; at += 2) {
    const __m128d a = _mm_loadu_pd(points[at].data()), b = _mm_loadu_pd(points[at + 1].data());
    const __m128d vx = _mm_unpacklo_pd(a, b), vy = _mm_unpackhi_pd(a, b);
    const __m128d l = _mm_add_pd(_mm_mul_pd(vx, vx), _mm_mul_pd(vy, vy));
    _mm_storeu_pd(key.data() + at, pseudo_angle2(vx, vy));
    _mm_storeu_pd(len.data() + at, l);
    _mm_storeu_pd(scratch.dual_x.data() + at, _mm_div_pd(vx, l));
    _mm_storeu_pd(scratch.dual_y.data() + at, _mm_div_pd(vy, l));
  }
#endif
  for (std::size_t i = at; i < n; ++i) {
    const double px = points[i].x(), py = points[i].y();
    key[i] = pseudo_angle(px, py);
    len[i] = px * px + py * py;
    // Dual point a = q/‖q‖² (used by the scan below); per point, so a second pass reuses it.
    scratch.dual_x[i] = px / len[i];
    scratch.dual_y[i] = py / len[i];
  }
  // Equal keys are rare (one direction): the tie-break is a predictable branch.
  auto tie_before = [&](std::uint32_t a, std::uint32_t b) {
    if (len[a] != len[b]) return len[a] < len[b];
    return rank.empty() ? a < b : rank[a] < rank[b];
  };
  auto before = [&](double ka, std::uint32_t a, double kb, std::uint32_t b) {
    return ka < kb || (ka == kb && tie_before(a, b));
  };
  auto& sorted = scratch.sorted;
  auto& sorted_key = scratch.sorted_key;
  sorted.resize(n);
  sorted_key.resize(n);
  const std::size_t added = n - from;
  bool ranked = false;
#if defined(__SSE2__)
  if (added <= kRankSortMaxPoints) {
    // Rank sort of the added points: each goes straight to its rank, the number of added
    // keys below its own, counted two keys a time without a branch (insertion sort
    // mispredicted its loop exit about once a point). Two equal keys share a rank: that
    // rare case (one direction) is left to the insertion sort and its exact tie-break.
    key[n] = std::numeric_limits<double>::infinity();  // pads an odd count: below no key
    const double* kb = key.data() + from;
    std::uint64_t taken = 0;
    bool ties = false;
    for (std::size_t i = 0; i < added; ++i) {
      const __m128d ki = _mm_set1_pd(kb[i]);
      __m128i below = _mm_setzero_si128();
      for (std::size_t j = 0; j < added; j += 2) {
        below = _mm_sub_epi64(below, _mm_castpd_si128(_mm_cmplt_pd(_mm_loadu_pd(kb + j), ki)));
      }
      alignas(16) std::uint64_t lanes[2];
      _mm_store_si128(reinterpret_cast<__m128i*>(lanes), below);
      const std::uint64_t r = lanes[0] + lanes[1];
      ties |= (taken >> r & 1u) != 0;
      taken |= std::uint64_t{1} << r;
      sorted[from + r] = static_cast<std::uint32_t>(from + i);
      sorted_key[from + r] = kb[i];
    }
    ranked = !ties;
  }
#endif
  if (ranked) {
    // done above
  } else if (added <= 48) {
    // Insertion sort of the added points, on their keys held next to their positions (no
    // indirection per comparison): for the usual ~10–25 points std::sort's set-up costs more
    // than it saves. The same strict order, so the same result.
    for (std::size_t i = from; i < n; ++i) {
      const auto e = static_cast<std::uint32_t>(i);
      const double ke = key[i];
      std::size_t j = i;
      for (; j > from && before(ke, e, sorted_key[j - 1], sorted[j - 1]); --j) {
        sorted[j] = sorted[j - 1];
        sorted_key[j] = sorted_key[j - 1];
      }
      sorted[j] = e;
      sorted_key[j] = ke;
    }
  } else {
    for (std::size_t i = from; i < n; ++i) sorted[i] = static_cast<std::uint32_t>(i);
    std::sort(sorted.begin() + static_cast<std::ptrdiff_t>(from), sorted.end(),
              [&](std::uint32_t a, std::uint32_t b) { return before(key[a], a, key[b], b); });
    for (std::size_t i = from; i < n; ++i) sorted_key[i] = key[sorted[i]];
  }
  if (from > 0 && from < n) {
    // Merge the earlier points' order with the added ones'; which side goes next is a coin
    // flip, so it is picked by selects, not a branch.
    auto& merged = scratch.merged;
    merged.resize(n);
    const double* const sk = sorted_key.data();
    const std::uint32_t* const sp = sorted.data();
    std::uint32_t* const out_pos = merged.data();
    std::size_t i = 0, j = from, k = 0;
    while (i < from && j < n) {
      const double ki = sk[i], kj = sk[j];
      std::size_t take = kj < ki ? 1 : 0;
      if (kj == ki) [[unlikely]] take = tie_before(sp[j], sp[i]) ? 1 : 0;
      // The side is an index computed arithmetically (a select on the values compiled to a
      // branch that mispredicted half the time).
      out_pos[k++] = sp[i + take * (j - i)];
      j += take;
      i += 1 - take;
    }
    for (; i < from; ++i) out_pos[k++] = sp[i];
    for (; j < n; ++j) out_pos[k++] = sp[j];
    sorted.swap(merged);
    for (std::size_t t = 0; t < n; ++t) sorted_key[t] = key[sorted[t]];
  }
  auto& order = scratch.order;
  order.resize(n);
  // Keep the first (nearest) of each run of equal directions; copy the kept points out.
  auto& X = scratch.x;
  auto& Y = scratch.y;
  auto& R = scratch.r_sq;
  auto& DX = scratch.dx;
  auto& DY = scratch.dy;
  X.resize(n + 1);
  Y.resize(n + 1);
  R.resize(n + 1);
  DX.resize(n + 1);
  DY.resize(n + 1);
  // The nearest kept point (the first of equals) is found on the way: the closed cell's scan
  // starts there.
  // (Raw pointers: the vectors' own would be reloaded after every store.)
  std::size_t m = 0, nearest = 0;
  double last_key = 0.0, nearest_len = std::numeric_limits<double>::infinity();
  {
    const double* const sk = sorted_key.data();
    const std::uint32_t* const sp = sorted.data();
    const double *const ln = len.data(), *const ax = scratch.dual_x.data(), *const ay = scratch.dual_y.data();
    std::uint32_t* const ord = order.data();
    double *const xs = X.data(), *const ys = Y.data(), *const rs = R.data(), *const dxs = DX.data(), *const dys = DY.data();
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t o = sp[i];
      if (m > 0 && sk[i] == last_key) continue;
      last_key = sk[i];
      ord[m] = o;
      xs[m] = points[o].x();
      ys[m] = points[o].y();
      const double r = ln[o];
      rs[m] = r;
      dxs[m] = ax[o];
      dys[m] = ay[o];
      nearest = r < nearest_len ? m : nearest;
      nearest_len = std::min(nearest_len, r);
      ++m;
    }
  }
  if (m == 1) {
    out.open = true;
    out.neighbors.push_back(order[0]);
    out.closes.push_back(0);
    return;
  }

  // Open cell (§7.3.1): an angular gap ≥ π between consecutive candidates. Take the widest.
  std::size_t gap = m;  // position k: gap between sorted k and k+1 mod m
  double widest = -1.0;
  for (std::size_t k = 0; k < m; ++k) {
    const std::size_t k1 = k + 1 == m ? 0 : k + 1;
    if (cross(X[k], Y[k], X[k1], Y[k1]) <= 0.0) {
      double width = key[order[k1]] - key[order[k]];
      if (width <= 0.0) width += 4.0;
      if (width > widest) {
        widest = width;
        gap = k;
      }
    }
  }

  // Dual points a = q/‖q‖² (copied above): q's bisector is {x : x·a = 1/2}, so q is a
  // Delaunay neighbour iff a is a strict vertex of conv({a_i} ∪ {0}). Slot m is the origin.
  const auto origin = static_cast<std::uint32_t>(m);
  DX[m] = 0.0;
  DY[m] = 0.0;
  // The stack is a plain array with its top in a register: at most the origin twice and
  // every point once.
  auto& stack = scratch.stack;
  stack.resize(m + 3);
  std::uint32_t* const st = stack.data();
  std::size_t top = 0;
  const bool tie_rule = !ids.empty();
  // `origin_in_scan` (a std::bool_constant): whether the origin's slot is pushed, i.e. the
  // cell is open; a closed cell's scan then skips the origin tests of the tie rule.
  const double *const dxp = DX.data(), *const dyp = DY.data();
  auto push = [&](std::uint32_t c, auto origin_in_scan) {
    constexpr bool kOriginInScan = decltype(origin_in_scan)::value;
    const double cx = dxp[c], cy = dyp[c];
    // Backtracking: pop B while A→B→C is not a strict left turn (B's bisector misses the cell).
    while (top >= 2) {
      const std::uint32_t a = st[top - 2], b = st[top - 1];
      const double bx = dxp[b], by = dyp[b];
      const double ux = bx - dxp[a], uy = by - dyp[a];
      const double wx = cx - bx, wy = cy - by;
      const double turn = cross(ux, uy, wx, wy);
      if (turn > 0.0 && !tie_rule) break;
      // The square root is taken only near a tie: far from it, turn² clears the squared
      // tolerance by a margin no rounding can close.
      const double prod = (ux * ux + uy * uy) * (wx * wx + wy * wy);
      if (tie_rule && (!kOriginInScan || (a != origin && c != origin)) &&
          turn * turn <= (1.0 + 1e-6) * (kCocircularTolerance * kCocircularTolerance) * prod) {
        const double tol = kCocircularTolerance * std::sqrt(prod);
        if (std::abs(turn) <= tol) {
          // p, A, B, C cocircular: keep B iff the diagonal p–B holds the quad's lowest id.
          const std::uint32_t lowest = std::min({self, ids[order[a]], ids[order[b]], ids[order[c]]});
          if (lowest == self || lowest == ids[order[b]]) break;
          --top;
          continue;
        }
      }
      if (turn > 0.0) break;
      --top;
    }
    st[top++] = c;
  };

  if (gap < m) {
    out.open = true;
    st[top++] = origin;
    // (gap + t) mod m without a division per step.
    for (std::size_t t = 1, at = gap + 1; t <= m; ++t, ++at) {
      push(static_cast<std::uint32_t>(at >= m ? at - m : at), std::true_type{});
    }
    push(origin, std::true_type{});
    out.neighbors.assign(st + 1, st + top - 1);
  } else {
    // Closed cell: the nearest candidate has the longest dual vector, so it is a hull
    // vertex; it starts and ends the scan (§4.5).
    const std::size_t start = nearest;
    st[top++] = static_cast<std::uint32_t>(start);
    for (std::size_t t = 1, at = start + 1; t <= m; ++t, ++at) {
      push(static_cast<std::uint32_t>(at >= m ? at - m : at), std::false_type{});
    }
    out.neighbors.assign(st, st + top - 1);
  }

  // neighbors hold sorted positions here; closes from the flat arrays, then map to inputs.
  const std::size_t k = out.neighbors.size();
  out.closes.resize(k);
  for (std::size_t i = 0; i < k; ++i) {
    const std::uint32_t u = out.neighbors[i], v = out.neighbors[i + 1 == k ? 0 : i + 1];
    out.closes[i] = (k >= 2 && cross(X[u], Y[u], X[v], Y[v]) > 0.0 && !(out.open && i + 1 == k)) ? 1 : 0;
  }
  for (auto& v : out.neighbors) v = order[v];
}

}  // namespace

void local_delaunay(std::span<const Eigen::Vector2d> points, LocalFanScratch& scratch, LocalFan& out,
                    std::span<const std::uint32_t> ids, std::uint32_t self) {
  solve(points, {}, ids.size() == points.size() ? ids : std::span<const std::uint32_t>{}, self, 0, scratch, out);
}

void local_delaunay_grow(std::span<const Eigen::Vector2d> points, std::span<const std::uint32_t> rank,
                         std::span<const std::uint32_t> ids, std::uint32_t self, std::size_t from,
                         LocalFanScratch& scratch, LocalFan& out) {
  solve(points, rank, ids, self, from, scratch, out);
}

}  // namespace tessera::detail
