#pragma once
// Hand-made meshes with known topology for the eval tests.

#include <Eigen/Core>
#include <cmath>
#include <map>
#include <numbers>
#include <utility>
#include <vector>

#include "tessera/core/triangle_mesh.hpp"

namespace tessera::test {

inline TriangleMesh make_mesh(const std::vector<Eigen::Vector3d>& points, std::vector<Triangle> faces) {
  TriangleMesh m;
  m.vertices.resize(3, static_cast<Eigen::Index>(points.size()));
  for (std::size_t i = 0; i < points.size(); ++i) m.vertices.col(static_cast<Eigen::Index>(i)) = points[i];
  m.triangles = std::move(faces);
  return m;
}

/// Regular-ish tetrahedron, outward (counter-clockwise seen from outside).
inline TriangleMesh tetrahedron() {
  return make_mesh({{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}},
                   {{0, 1, 2}, {0, 3, 1}, {0, 2, 3}, {1, 3, 2}});
}

/// Unit cube [0,1]^3 as 12 outward triangles.
inline TriangleMesh cube(const Eigen::Vector3d& offset = Eigen::Vector3d::Zero()) {
  std::vector<Eigen::Vector3d> p;
  for (int i = 0; i < 8; ++i) p.push_back(offset + Eigen::Vector3d(i & 1, (i >> 1) & 1, (i >> 2) & 1));
  // Quads listed counter-clockwise seen from outside; each split along its first diagonal.
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  std::vector<Triangle> t;
  for (const auto& q : quads) {
    t.push_back({VertexIndex(q[0]), VertexIndex(q[1]), VertexIndex(q[2])});
    t.push_back({VertexIndex(q[0]), VertexIndex(q[2]), VertexIndex(q[3])});
  }
  return make_mesh(p, t);
}

/// nu × nv periodic grid on a torus (major radius 2, minor 0.7): genus 1, closed.
inline TriangleMesh torus_grid(int nu, int nv) {
  std::vector<Eigen::Vector3d> p;
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const double u = 2 * std::numbers::pi * i / nu, v = 2 * std::numbers::pi * j / nv;
      p.emplace_back((2 + 0.7 * std::cos(v)) * std::cos(u), (2 + 0.7 * std::cos(v)) * std::sin(u),
                     0.7 * std::sin(v));
    }
  }
  auto id = [&](int i, int j) { return VertexIndex(((i % nu + nu) % nu) * nv + (j % nv + nv) % nv); };
  std::vector<Triangle> t;
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      t.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      t.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  }
  return make_mesh(p, t);
}

/// Triangle fan around the origin in the z = 0 plane: a disc, one boundary loop.
inline TriangleMesh disc(int rim) {
  std::vector<Eigen::Vector3d> p{{0, 0, 0}};
  for (int i = 0; i < rim; ++i) {
    const double a = 2 * std::numbers::pi * i / rim;
    p.emplace_back(std::cos(a), std::sin(a), 0);
  }
  std::vector<Triangle> t;
  for (int i = 0; i < rim; ++i) t.push_back({0, VertexIndex(1 + i), VertexIndex(1 + (i + 1) % rim)});
  return make_mesh(p, t);
}

/// Ring between radii 1 and 2 in the z = 0 plane: two boundary loops.
inline TriangleMesh annulus(int k) {
  std::vector<Eigen::Vector3d> p;
  for (int i = 0; i < k; ++i) {
    const double a = 2 * std::numbers::pi * i / k;
    p.emplace_back(std::cos(a), std::sin(a), 0);
    p.emplace_back(2 * std::cos(a), 2 * std::sin(a), 0);
  }
  std::vector<Triangle> t;
  for (int i = 0; i < k; ++i) {
    const auto in0 = VertexIndex(2 * i), out0 = VertexIndex(2 * i + 1);
    const auto in1 = VertexIndex(2 * ((i + 1) % k)), out1 = VertexIndex(2 * ((i + 1) % k) + 1);
    t.push_back({in0, out0, out1});
    t.push_back({in0, out1, in1});
  }
  return make_mesh(p, t);
}

/// Möbius strip of n quads (n ≥ 5), the last quad glued with a half twist.
inline TriangleMesh mobius(int n) {
  std::vector<Eigen::Vector3d> p;
  for (int i = 0; i < n; ++i) {
    const double u = 2 * std::numbers::pi * i / n;
    for (int s = -1; s <= 1; s += 2) {
      const double w = 0.3 * s;
      p.emplace_back((1 + w * std::cos(u / 2)) * std::cos(u), (1 + w * std::cos(u / 2)) * std::sin(u),
                     w * std::sin(u / 2));
    }
  }
  std::vector<Triangle> t;
  for (int i = 0; i < n; ++i) {
    const auto a = VertexIndex(2 * i), b = VertexIndex(2 * i + 1);
    VertexIndex c = VertexIndex(2 * ((i + 1) % n)), d = VertexIndex(2 * ((i + 1) % n) + 1);
    if (i == n - 1) std::swap(c, d);  // the half twist
    t.push_back({a, c, d});
    t.push_back({a, d, b});
  }
  return make_mesh(p, t);
}

/// Icosahedron subdivided `levels` times, vertices pushed onto the sphere of `radius`.
inline TriangleMesh icosphere(int levels, double radius = 1.0) {
  const double g = (1 + std::sqrt(5.0)) / 2;
  std::vector<Eigen::Vector3d> p{{-1, g, 0},  {1, g, 0},  {-1, -g, 0}, {1, -g, 0}, {0, -1, g},  {0, 1, g},
                                 {0, -1, -g}, {0, 1, -g}, {g, 0, -1},  {g, 0, 1},  {-g, 0, -1}, {-g, 0, 1}};
  std::vector<Triangle> t{{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                          {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                          {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<VertexIndex, VertexIndex>, VertexIndex> mid;
    auto midpoint = [&](VertexIndex a, VertexIndex b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      p.push_back((p[a] + p[b]) / 2);
      const auto id = VertexIndex(p.size() - 1);
      mid.emplace(key, id);
      return id;
    };
    std::vector<Triangle> next;
    for (const auto& f : t) {
      const VertexIndex ab = midpoint(f[0], f[1]), bc = midpoint(f[1], f[2]), ca = midpoint(f[2], f[0]);
      next.push_back({f[0], ab, ca});
      next.push_back({f[1], bc, ab});
      next.push_back({f[2], ca, bc});
      next.push_back({ab, bc, ca});
    }
    t = std::move(next);
  }
  for (auto& q : p) q = q.normalized() * radius;
  return make_mesh(p, t);
}

/// Appends `b` to `a` (indices shifted).
inline TriangleMesh join(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh m;
  m.vertices.resize(3, a.vertices.cols() + b.vertices.cols());
  m.vertices << a.vertices, b.vertices;
  m.triangles = a.triangles;
  const auto shift = VertexIndex(a.vertices.cols());
  for (auto t : b.triangles) m.triangles.push_back({t[0] + shift, t[1] + shift, t[2] + shift});
  return m;
}

}  // namespace tessera::test
