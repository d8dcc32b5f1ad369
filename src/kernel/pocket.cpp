// Pockets of the outside region behind narrow mouths (docs/kernel.md, "Handles from the
// scan's holes"). The squared Euclidean distance transform is the separable lower envelope of
// parabolas of Felzenszwalb & Huttenlocher (2012), one axis at a time.

#include "kernel/pocket_detail.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace tessera::detail {
namespace {

// In place: f[k] ← min_q (f[q] + (k − q)²) over one line of n values (stride apart).
void envelope_1d(double* f, std::size_t stride, int n, std::vector<double>& g, std::vector<int>& v, std::vector<double>& z) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  g.resize(static_cast<std::size_t>(n));
  v.resize(static_cast<std::size_t>(n));
  z.resize(static_cast<std::size_t>(n) + 1);
  for (int q = 0; q < n; ++q) g[q] = f[static_cast<std::size_t>(q) * stride];
  int k = -1;
  for (int q = 0; q < n; ++q) {
    if (!(g[q] < kInf)) continue;  // infinite parabolas never form the envelope
    double s = -kInf;
    while (k >= 0) {
      const int p = v[k];
      s = ((g[q] + static_cast<double>(q) * q) - (g[p] + static_cast<double>(p) * p)) / (2.0 * (q - p));
      if (s <= z[k]) {
        --k;
        continue;
      }
      break;
    }
    ++k;
    v[k] = q;
    z[k] = k == 0 ? -kInf : s;
    z[k + 1] = kInf;
  }
  if (k < 0) return;  // whole line infinite
  int j = 0;
  for (int q = 0; q < n; ++q) {
    while (z[j + 1] < q) ++j;
    const double d = q - v[j];
    f[static_cast<std::size_t>(q) * stride] = g[v[j]] + d * d;
  }
}

// Squared distance (lattice units) to the nearest point with seed[i] != 0; +inf without seeds.
std::vector<double> distance_sq(const std::array<int, 3>& dims, const std::vector<std::uint8_t>& seed) {
  const std::size_t nx = static_cast<std::size_t>(dims[0]), ny = static_cast<std::size_t>(dims[1]), nz = static_cast<std::size_t>(dims[2]);
  std::vector<double> d(nx * ny * nz);
  for (std::size_t i = 0; i < d.size(); ++i) d[i] = seed[i] ? 0.0 : std::numeric_limits<double>::infinity();
  std::vector<double> g, z;
  std::vector<int> v;
  for (std::size_t c = 0; c < nz; ++c)
    for (std::size_t b = 0; b < ny; ++b) envelope_1d(&d[nx * (b + ny * c)], 1, dims[0], g, v, z);
  for (std::size_t c = 0; c < nz; ++c)
    for (std::size_t a = 0; a < nx; ++a) envelope_1d(&d[a + nx * ny * c], nx, dims[1], g, v, z);
  for (std::size_t b = 0; b < ny; ++b)
    for (std::size_t a = 0; a < nx; ++a) envelope_1d(&d[a + nx * b], nx * ny, dims[2], g, v, z);
  return d;
}

}  // namespace

std::vector<std::uint8_t> close_inside(const std::array<int, 3>& dims, const std::vector<std::uint8_t>& inside, double radius_cells,
                                       std::size_t& filled) {
  filled = 0;
  const std::size_t total = static_cast<std::size_t>(dims[0]) * dims[1] * dims[2];
  if (total == 0 || inside.size() != total || !(radius_cells > 0.0)) return {};
  const double r_sq = radius_cells * radius_cells;
  // Opening of the outside: its points farther than r from the inside, grown back by r.
  const std::vector<double> to_inside = distance_sq(dims, inside);
  std::vector<std::uint8_t> deep(total);
  for (std::size_t i = 0; i < total; ++i) deep[i] = to_inside[i] > r_sq ? 1 : 0;
  const std::vector<double> to_deep = distance_sq(dims, deep);
  std::vector<std::uint8_t> fill(total, 0);
  for (std::size_t i = 0; i < total; ++i)
    if (!inside[i] && to_deep[i] > r_sq) {
      fill[i] = 1;
      ++filled;
    }
  if (filled == 0) return {};
  return fill;
}

PocketLabels find_pockets(const std::array<int, 3>& dims, const std::vector<std::uint8_t>& inside, double radius_cells) {
  PocketLabels out;
  out.dims = dims;
  const std::size_t nx = static_cast<std::size_t>(dims[0]), ny = static_cast<std::size_t>(dims[1]), nz = static_cast<std::size_t>(dims[2]);
  const std::size_t total = nx * ny * nz;
  if (total == 0 || inside.size() != total) return out;

  if (std::find(inside.begin(), inside.end(), std::uint8_t{1}) == inside.end()) return out;
  // Squared distance to the nearest inside point, in lattice units.
  const std::vector<double> dist_sq = distance_sq(dims, inside);

  // Core components (6-connected), flagged when they hold a lattice boundary point.
  const double r_sq = radius_cells * radius_cells;
  auto on_boundary = [&](std::size_t a, std::size_t b, std::size_t c) {
    return a == 0 || b == 0 || c == 0 || a + 1 == nx || b + 1 == ny || c + 1 == nz;
  };
  // label: 0 unassigned, 1 exterior, 2 pocket; kept as the final assignment too.
  std::vector<std::uint8_t> label(total, 0);
  std::vector<std::uint8_t> comp(total, 0);  // visited by the core labelling
  std::vector<std::size_t> stack, members;
  std::vector<std::size_t> queue;
  queue.reserve(total / 4);
  const std::ptrdiff_t step[3] = {1, static_cast<std::ptrdiff_t>(nx), static_cast<std::ptrdiff_t>(nx * ny)};
  auto is_core = [&](std::size_t i, std::size_t a, std::size_t b, std::size_t c) {
    return !inside[i] && (dist_sq[i] >= r_sq || on_boundary(a, b, c));
  };
  // visit(q, qa, qb, qc) for each of the ≤ 6 face neighbours q of lattice point p, in a fixed
  // order (x−, x+, y−, y+, z−, z+), so both floods below are deterministic.
  auto for_each_face_neighbour = [&](std::size_t p, auto&& visit) {
    const std::size_t coord[3] = {p % nx, (p / nx) % ny, p / (nx * ny)};
    const std::size_t lim[3] = {nx, ny, nz};
    for (int d = 0; d < 3; ++d)
      for (int sgn = -1; sgn <= 1; sgn += 2) {
        if ((sgn < 0 && coord[d] == 0) || (sgn > 0 && coord[d] + 1 == lim[d])) continue;
        std::size_t qc[3] = {coord[0], coord[1], coord[2]};
        qc[d] += static_cast<std::size_t>(sgn);
        visit(static_cast<std::size_t>(static_cast<std::ptrdiff_t>(p) + sgn * step[d]), qc[0], qc[1], qc[2]);
      }
  };
  for (std::size_t c = 0; c < nz; ++c)
    for (std::size_t b = 0; b < ny; ++b)
      for (std::size_t a = 0; a < nx; ++a) {
        const std::size_t i = a + nx * (b + ny * c);
        if (comp[i] || !is_core(i, a, b, c)) continue;
        bool touches = false;
        members.clear();
        stack.assign(1, i);
        comp[i] = 1;
        while (!stack.empty()) {
          const std::size_t p = stack.back();
          stack.pop_back();
          members.push_back(p);
          touches = touches || on_boundary(p % nx, (p / nx) % ny, p / (nx * ny));
          for_each_face_neighbour(p, [&](std::size_t q, std::size_t qa, std::size_t qb, std::size_t qc) {
            if (comp[q] || !is_core(q, qa, qb, qc)) return;
            comp[q] = 1;
            stack.push_back(q);
          });
        }
        if (!touches) ++out.pocket_cores;
        for (std::size_t p : members) label[p] = touches ? 1 : 2;
      }
  if (out.pocket_cores == 0) return out;

  // All cores grow at once, breadth first in index order, over the f ≥ 0 points.
  for (std::size_t i = 0; i < total; ++i)
    if (label[i]) queue.push_back(i);
  for (std::size_t h = 0; h < queue.size(); ++h) {
    const std::size_t p = queue[h];
    for_each_face_neighbour(p, [&](std::size_t q, std::size_t, std::size_t, std::size_t) {
      if (label[q] || inside[q]) return;
      label[q] = label[p];
      queue.push_back(q);
    });
  }
  out.pocket.assign(total, 0);
  for (std::size_t i = 0; i < total; ++i)
    if (label[i] == 2) {
      out.pocket[i] = 1;
      ++out.pocket_points;
    }
  return out;
}

}  // namespace tessera::detail
