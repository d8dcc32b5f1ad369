#pragma once
// Helpers for the marching-cubes tests: dense sampling of fields, mesh checks through
// mesh_stats, and brute-force topology oracles of the piecewise-trilinear interpolant
// computed by fine voxel sampling (independent of the sweep used by the mesher).

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numeric>
#include <string>
#include <vector>

#include "mc/cell_topology.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/mc/marching_cubes.hpp"

namespace tessera::mc_test {

inline std::vector<double> sample(const GridSpec& grid, const std::function<double(const Eigen::Vector3d&)>& f) {
  std::vector<double> v;
  v.reserve(static_cast<std::size_t>((grid.cells[0] + 1) * (grid.cells[1] + 1) * (grid.cells[2] + 1)));
  for (int k = 0; k <= grid.cells[2]; ++k)
    for (int j = 0; j <= grid.cells[1]; ++j)
      for (int i = 0; i <= grid.cells[0]; ++i)
        v.push_back(f(grid.origin + grid.cell_size * Eigen::Vector3d(i, j, k)));
  return v;
}

/// Closed, manifold at edges and vertices, consistently oriented, no degenerate face.
inline ::testing::AssertionResult closed_manifold(const TriangleMesh& mesh) {
  const MeshStats s = mesh_stats(mesh);
  if (s.boundary_edges == 0 && s.nonmanifold_edges == 0 && s.nonmanifold_vertices == 0 && s.consistently_oriented &&
      s.degenerate_faces == 0 && s.duplicate_faces == 0 && s.isolated_vertices == 0)
    return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "boundary_edges=" << s.boundary_edges << " nonmanifold_edges=" << s.nonmanifold_edges
                                       << " nonmanifold_vertices=" << s.nonmanifold_vertices
                                       << " oriented=" << s.consistently_oriented << " degenerate=" << s.degenerate_faces
                                       << " duplicate=" << s.duplicate_faces << " isolated=" << s.isolated_vertices;
}

/// Trilinear interpolation of dense lattice values at lattice coordinates p.
struct DenseField {
  std::array<int, 3> cells;
  const std::vector<double>* values;
  double at(int i, int j, int k) const {
    return (*values)[static_cast<std::size_t>(i + (cells[0] + 1) * (j + (cells[1] + 1) * k))];
  }
  double operator()(double x, double y, double z) const {
    const int i = std::min(static_cast<int>(x), cells[0] - 1), j = std::min(static_cast<int>(y), cells[1] - 1),
              k = std::min(static_cast<int>(z), cells[2] - 1);
    const double u = x - i, v = y - j, w = z - k;
    const auto lerp = [](double a, double b, double t) { return a + t * (b - a); };
    const double c00 = lerp(at(i, j, k), at(i + 1, j, k), u), c10 = lerp(at(i, j + 1, k), at(i + 1, j + 1, k), u);
    const double c01 = lerp(at(i, j, k + 1), at(i + 1, j, k + 1), u), c11 = lerp(at(i, j + 1, k + 1), at(i + 1, j + 1, k + 1), u);
    return lerp(lerp(c00, c10, v), lerp(c01, c11, v), w);
  }
};

struct UnionFind {
  std::vector<std::uint32_t> p;
  explicit UnionFind(std::size_t n) : p(n) { std::iota(p.begin(), p.end(), 0u); }
  std::uint32_t find(std::uint32_t x) {
    while (p[x] != x) x = p[x] = p[p[x]];
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a != b) p[std::max(a, b)] = std::min(a, b);
  }
};

/// Topology of N = {f < 0} of the interpolant, sampled at the points of a lattice r times
/// finer than the grid (so cell faces, where the asymptotic decider acts, are sampled too):
/// χ of the cubical complex spanned by negative samples (every vertex, edge, square and cube
/// whose corners are all negative), its components (6-connected samples) and the components of
/// the positive samples (26-connected, the dual rule; outside the grid counts as positive).
struct VoxelTopology {
  long euler = 0;
  std::size_t negative_components = 0;
  std::size_t positive_components = 0;
  bool operator==(const VoxelTopology&) const = default;
};

inline VoxelTopology voxel_topology(const GridSpec& grid, const std::vector<double>& values, int r) {
  const DenseField f{grid.cells, &values};
  // Samples 0..cells·r per axis, padded by one positive sample on each side.
  const int nx = grid.cells[0] * r + 1, ny = grid.cells[1] * r + 1, nz = grid.cells[2] * r + 1;
  const int px = nx + 2, py = ny + 2, pz = nz + 2;
  std::vector<std::uint8_t> neg(static_cast<std::size_t>(px) * py * pz, 0);
  const auto id = [&](int x, int y, int z) { return static_cast<std::size_t>(x + px * (y + py * z)); };
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x)
        neg[id(x + 1, y + 1, z + 1)] =
            f(static_cast<double>(x) / r, static_cast<double>(y) / r, static_cast<double>(z) / r) < 0.0 ? 1 : 0;
  VoxelTopology t;
  long V = 0, E = 0, F = 0, C = 0;
  const auto all = [&](int x0, int x1, int y0, int y1, int z0, int z1) {
    for (int z = z0; z <= z1; ++z)
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x)
          if (!neg[id(x, y, z)]) return false;
    return true;
  };
  for (int z = 1; z + 1 < pz; ++z)
    for (int y = 1; y + 1 < py; ++y)
      for (int x = 1; x + 1 < px; ++x) {
        if (!neg[id(x, y, z)]) continue;
        V += 1;
        E += all(x, x + 1, y, y, z, z) + all(x, x, y, y + 1, z, z) + all(x, x, y, y, z, z + 1);
        F += all(x, x + 1, y, y + 1, z, z) + all(x, x + 1, y, y, z, z + 1) + all(x, x, y, y + 1, z, z + 1);
        C += all(x, x + 1, y, y + 1, z, z + 1);
      }
  t.euler = V - E + F - C;
  UnionFind uf(neg.size());
  for (int z = 0; z < pz; ++z)
    for (int y = 0; y < py; ++y)
      for (int x = 0; x < px; ++x) {
        const bool n = neg[id(x, y, z)] != 0;
        // Forward half of the neighbourhood: each pair is seen once.
        for (int dz = 0; dz <= 1; ++dz)
          for (int dy = (dz == 0 ? 0 : -1); dy <= 1; ++dy)
            for (int dx = (dz == 0 && dy == 0 ? 1 : -1); dx <= 1; ++dx) {
              const int m = std::abs(dx) + std::abs(dy) + std::abs(dz);
              if (n && m != 1) continue;
              const int a = x + dx, b = y + dy, c = z + dz;
              if (a < 0 || b < 0 || c < 0 || a >= px || b >= py || c >= pz) continue;
              if ((neg[id(a, b, c)] != 0) == n) uf.unite(static_cast<std::uint32_t>(id(x, y, z)), static_cast<std::uint32_t>(id(a, b, c)));
            }
      }
  for (std::size_t i = 0; i < neg.size(); ++i)
    if (uf.find(static_cast<std::uint32_t>(i)) == i) (neg[i] ? t.negative_components : t.positive_components) += 1;
  return t;
}

/// Components of {g < 0} and {g ≥ 0} of the trilinear interpolant in the unit cell, sampled at
/// (r + 1)³ points with 6-connectivity, as labels of the 8 corners (smallest corner).
inline std::array<std::uint8_t, 8> sampled_cell_regions(const std::array<double, 8>& g, int r) {
  const int n = r + 1;
  const auto val = [&](int i, int j, int k) {
    const double u = static_cast<double>(i) / r, v = static_cast<double>(j) / r, w = static_cast<double>(k) / r;
    const auto lerp = [](double a, double b, double t) { return a + t * (b - a); };
    const double c00 = lerp(g[0], g[1], u), c10 = lerp(g[2], g[3], u), c01 = lerp(g[4], g[5], u), c11 = lerp(g[6], g[7], u);
    return lerp(lerp(c00, c10, v), lerp(c01, c11, v), w);
  };
  std::vector<std::uint8_t> neg(static_cast<std::size_t>(n) * n * n);
  const auto id = [n](int i, int j, int k) { return static_cast<std::size_t>(i + n * (j + n * k)); };
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) neg[id(i, j, k)] = val(i, j, k) < 0.0;
  // Corners take their exact values (the sampled product form may round differently).
  for (int c = 0; c < 8; ++c) neg[id((c & 1) * r, ((c >> 1) & 1) * r, ((c >> 2) & 1) * r)] = g[static_cast<std::size_t>(c)] < 0.0;
  UnionFind uf(neg.size());
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        if (i + 1 < n && neg[id(i, j, k)] == neg[id(i + 1, j, k)]) uf.unite(static_cast<std::uint32_t>(id(i, j, k)), static_cast<std::uint32_t>(id(i + 1, j, k)));
        if (j + 1 < n && neg[id(i, j, k)] == neg[id(i, j + 1, k)]) uf.unite(static_cast<std::uint32_t>(id(i, j, k)), static_cast<std::uint32_t>(id(i, j + 1, k)));
        if (k + 1 < n && neg[id(i, j, k)] == neg[id(i, j, k + 1)]) uf.unite(static_cast<std::uint32_t>(id(i, j, k)), static_cast<std::uint32_t>(id(i, j, k + 1)));
      }
  std::array<std::uint8_t, 8> labels{};
  for (int c = 0; c < 8; ++c) {
    labels[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>(c);
    for (int d = 0; d < c; ++d) {
      if (uf.find(static_cast<std::uint32_t>(id((c & 1) * r, ((c >> 1) & 1) * r, ((c >> 2) & 1) * r))) ==
          uf.find(static_cast<std::uint32_t>(id((d & 1) * r, ((d >> 1) & 1) * r, ((d >> 2) & 1) * r)))) {
        labels[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>(d);
        break;
      }
    }
  }
  return labels;
}

/// Cells of a dense grid whose region partition (mc_detail::cell_topology) differs from the
/// sampled interpolant at resolution r, among the cells with an ambiguous face or an interior
/// test (the others are fixed by their corner signs). Used when a whole-grid voxel oracle is
/// unsure: per cell the sampling converges much faster.
inline std::size_t hard_cells_mismatching(const GridSpec& grid, const std::vector<double>& v, int r);

inline std::string labels_str(const std::array<std::uint8_t, 8>& l) {
  std::string s;
  for (auto x : l) s += std::to_string(x) + " ";
  return s;
}

inline std::size_t hard_cells_mismatching(const GridSpec& grid, const std::vector<double>& v, int r) {
  std::size_t bad = 0;
  const int px = grid.cells[0] + 1, py = grid.cells[1] + 1;
  for (int z = 0; z < grid.cells[2]; ++z)
    for (int y = 0; y < grid.cells[1]; ++y)
      for (int x = 0; x < grid.cells[0]; ++x) {
        std::array<double, 8> g{};
        for (int c = 0; c < 8; ++c)
          g[static_cast<std::size_t>(c)] = v[static_cast<std::size_t>((x + (c & 1)) + px * ((y + ((c >> 1) & 1)) + py * (z + ((c >> 2) & 1))))];
        const auto t = mc_detail::cell_topology(g);
        if (t.ambiguous_faces == 0 && !t.interior_tested) continue;
        bad += sampled_cell_regions(g, r) != t.region;
      }
  return bad;
}

}  // namespace tessera::mc_test
