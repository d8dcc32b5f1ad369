// The per-point Delaunay-neighbour pass of LDT (dissertation §4.4–4.5).

#include "ldt/local_delaunay.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace tessera::detail {

namespace {
constexpr double kCocircularTolerance = 1e-4;
inline double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }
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
  auto& order = scratch.order;
  key.resize(n);
  order.resize(n);
  for (std::size_t i = 0; i < n; ++i) key[i] = pseudo_angle(points[i].x(), points[i].y());
  auto before = [&](std::uint32_t a, std::uint32_t b) {
    if (key[a] != key[b]) return key[a] < key[b];
    const double la = points[a].squaredNorm(), lb = points[b].squaredNorm();
    if (la != lb) return la < lb;
    return a < b;
  };
  if (n <= 48) {
    // Insertion sort: for the usual ~20 candidates std::sort's set-up costs more than it
    // saves. The same strict order, so the same result.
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
  // Keep the first (nearest) of each run of equal directions.
  std::size_t m = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (m > 0 && key[order[i]] == key[order[m - 1]]) continue;
    order[m++] = order[i];
  }
  order.resize(m);

  if (m == 1) {
    out.open = true;
    out.neighbors.push_back(order[0]);
    out.closes.push_back(0);
    return;
  }

  // Open cell (§7.3.1): an angular gap ≥ π between consecutive candidates. Take the widest.
  std::size_t gap = m;  // position k: gap between order[k] and order[k+1 mod m]
  double widest = -1.0;
  for (std::size_t k = 0; k < m; ++k) {
    const auto& u = points[order[k]];
    const auto& v = points[order[(k + 1) % m]];
    if (cross(u, v) <= 0.0) {
      double width = key[order[(k + 1) % m]] - key[order[k]];
      if (width <= 0.0) width += 4.0;
      if (width > widest) {
        widest = width;
        gap = k;
      }
    }
  }

  // Dual points a = q/‖q‖²: q's bisector is {x : x·a = 1/2}, so q is a Delaunay neighbour
  // iff a is a strict vertex of conv({a_i} ∪ {0}).
  constexpr std::uint32_t kOrigin = std::numeric_limits<std::uint32_t>::max();
  auto& duals = scratch.dual;
  duals.resize(n);
  for (std::size_t t = 0; t < m; ++t) duals[order[t]] = points[order[t]] / points[order[t]].squaredNorm();
  auto dual = [&](std::uint32_t i) -> Eigen::Vector2d {
    if (i == kOrigin) return Eigen::Vector2d::Zero();
    return duals[i];
  };
  auto& stack = scratch.stack;
  stack.clear();
  const bool tie_rule = ids.size() == n;
  auto push = [&](std::uint32_t c) {
    const Eigen::Vector2d ac = dual(c);
    // Backtracking: pop B while A→B→C is not a strict left turn (B's bisector misses the cell).
    while (stack.size() >= 2) {
      const std::uint32_t a = stack[stack.size() - 2], b = stack.back();
      const Eigen::Vector2d aa = dual(a);
      const Eigen::Vector2d ab = dual(b);
      const Eigen::Vector2d u = ab - aa, w = ac - ab;
      const double turn = cross(u, w);
      if (turn > 0.0 && !tie_rule) break;
      // The square root is taken only near a tie: far from it, turn² clears the squared
      // tolerance by a margin no rounding can close.
      const double prod = u.squaredNorm() * w.squaredNorm();
      if (tie_rule && a != kOrigin && c != kOrigin &&
          turn * turn <= (1.0 + 1e-6) * (kCocircularTolerance * kCocircularTolerance) * prod) {
        const double tol = kCocircularTolerance * std::sqrt(prod);
        if (std::abs(turn) <= tol) {
          // p, A, B, C cocircular: keep B iff the diagonal p–B holds the quad's lowest id.
          const std::uint32_t lowest = std::min({self, ids[a], ids[b], ids[c]});
          if (lowest == self || lowest == ids[b]) break;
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
    stack.push_back(kOrigin);
    for (std::size_t t = 1; t <= m; ++t) push(order[(gap + t) % m]);
    push(kOrigin);
    for (std::size_t t = 1; t + 1 < stack.size(); ++t) out.neighbors.push_back(stack[t]);
  } else {
    // Closed cell: the nearest candidate has the longest dual vector, so it is a hull
    // vertex; it starts and ends the scan (§4.5).
    std::size_t start = 0;
    for (std::size_t k = 1; k < m; ++k) {
      if (points[order[k]].squaredNorm() < points[order[start]].squaredNorm()) start = k;
    }
    stack.push_back(order[start]);
    for (std::size_t t = 1; t <= m; ++t) push(order[(start + t) % m]);
    for (std::size_t t = 0; t + 1 < stack.size(); ++t) out.neighbors.push_back(stack[t]);
  }

  const std::size_t k = out.neighbors.size();
  out.closes.resize(k);
  for (std::size_t i = 0; i < k; ++i) {
    const auto& u = points[out.neighbors[i]];
    const auto& v = points[out.neighbors[(i + 1) % k]];
    out.closes[i] = (k >= 2 && cross(u, v) > 0.0 && !(out.open && i + 1 == k)) ? 1 : 0;
  }
}

}  // namespace tessera::detail
