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

namespace tessera::detail {

namespace {
constexpr double kCocircularTolerance = 1e-4;
inline double cross(double ax, double ay, double bx, double by) { return ax * by - ay * bx; }
}  // namespace

void local_delaunay(std::span<const Eigen::Vector2d> points, LocalFanScratch& scratch, LocalFan& out,
                    std::span<const std::uint32_t> ids, std::uint32_t self) {
  out.neighbors.clear();
  out.closes.clear();
  out.open = false;
  const std::size_t n = points.size();
  if (n == 0) return;

  // Step 4: angular order; ties (same direction) keep the nearest, ties of that by index.
  auto& key = scratch.key;
  auto& len = scratch.len_sq;
  auto& order = scratch.order;
  key.resize(n);
  len.resize(n);
  order.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double px = points[i].x(), py = points[i].y();
    key[i] = pseudo_angle(px, py);
    len[i] = px * px + py * py;
  }
  auto before = [&](std::uint32_t a, std::uint32_t b) {
    if (key[a] != key[b]) return key[a] < key[b];
    if (len[a] != len[b]) return len[a] < len[b];
    return a < b;
  };
  if (n <= 48) {
    // Insertion sort: for the usual ~20 candidates std::sort's set-up costs more than it
    // saves. The same strict order, so the same result. (A branch-free rank sort measured
    // no faster here: its n² comparisons cost what the mispredictions did.)
    for (std::size_t i = 0; i < n; ++i) {
      const auto e = static_cast<std::uint32_t>(i);
      std::size_t j = i;
      for (; j > 0 && before(e, order[j - 1]); --j) order[j] = order[j - 1];
      order[j] = e;
    }
  } else {
    for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<std::uint32_t>(i);
    std::sort(order.begin(), order.end(), before);
  }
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
  std::size_t m = 0;
  double last_key = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t o = order[i];
    if (m > 0 && key[o] == last_key) continue;
    last_key = key[o];
    order[m] = o;
    X[m] = points[o].x();
    Y[m] = points[o].y();
    R[m] = len[o];
    ++m;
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

  // Dual points a = q/‖q‖²: q's bisector is {x : x·a = 1/2}, so q is a Delaunay neighbour
  // iff a is a strict vertex of conv({a_i} ∪ {0}). Slot m is the origin.
  for (std::size_t t = 0; t < m; ++t) {
    DX[t] = X[t] / R[t];
    DY[t] = Y[t] / R[t];
  }
  const auto origin = static_cast<std::uint32_t>(m);
  DX[m] = 0.0;
  DY[m] = 0.0;
  auto& stack = scratch.stack;
  stack.clear();
  const bool tie_rule = ids.size() == n;
  auto push = [&](std::uint32_t c) {
    const double cx = DX[c], cy = DY[c];
    // Backtracking: pop B while A→B→C is not a strict left turn (B's bisector misses the cell).
    while (stack.size() >= 2) {
      const std::uint32_t a = stack[stack.size() - 2], b = stack.back();
      const double ux = DX[b] - DX[a], uy = DY[b] - DY[a];
      const double wx = cx - DX[b], wy = cy - DY[b];
      const double turn = cross(ux, uy, wx, wy);
      if (turn > 0.0 && !tie_rule) break;
      // The square root is taken only near a tie: far from it, turn² clears the squared
      // tolerance by a margin no rounding can close.
      const double prod = (ux * ux + uy * uy) * (wx * wx + wy * wy);
      if (tie_rule && a != origin && c != origin &&
          turn * turn <= (1.0 + 1e-6) * (kCocircularTolerance * kCocircularTolerance) * prod) {
        const double tol = kCocircularTolerance * std::sqrt(prod);
        if (std::abs(turn) <= tol) {
          // p, A, B, C cocircular: keep B iff the diagonal p–B holds the quad's lowest id.
          const std::uint32_t lowest = std::min({self, ids[order[a]], ids[order[b]], ids[order[c]]});
          if (lowest == self || lowest == ids[order[b]]) break;
          stack.pop_back();
          continue;
        }
      }
      if (turn > 0.0) break;
      stack.pop_back();
    }
    stack.push_back(c);
  };

  if (gap < m) {
    out.open = true;
    stack.push_back(origin);
    // (gap + t) mod m without a division per step.
    for (std::size_t t = 1, at = gap + 1; t <= m; ++t, ++at) push(static_cast<std::uint32_t>(at >= m ? at - m : at));
    push(origin);
    for (std::size_t t = 1; t + 1 < stack.size(); ++t) out.neighbors.push_back(stack[t]);
  } else {
    // Closed cell: the nearest candidate has the longest dual vector, so it is a hull
    // vertex; it starts and ends the scan (§4.5).
    std::size_t start = 0;
    for (std::size_t k = 1; k < m; ++k) {
      if (R[k] < R[start]) start = k;
    }
    stack.push_back(static_cast<std::uint32_t>(start));
    for (std::size_t t = 1, at = start + 1; t <= m; ++t, ++at) push(static_cast<std::uint32_t>(at >= m ? at - m : at));
    for (std::size_t t = 0; t + 1 < stack.size(); ++t) out.neighbors.push_back(stack[t]);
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

}  // namespace tessera::detail
