#pragma once
// Private: exact closest point on a triangle, inline for the BVH's inner loop. The public
// wrapper is tessera::closest_point_on_triangle (eval/distance.hpp).
//
// Method: write p − a in the edge directions e0 = b − a, e1 = c − a and test the seven
// Voronoi regions of the triangle (three vertices, three edges, the face) with dot products
// only; the first region whose conditions hold gives the answer. The edge tests use the
// signed areas (scaled barycentric numerators) va, vb, vc of the projection of p.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>

#include "tessera/eval/distance.hpp"

namespace tessera::detail {

inline Eigen::Vector3d closest_on_segment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b) {
  const Eigen::Vector3d d = b - a;
  const double len_sq = d.squaredNorm();
  if (len_sq == 0.0) return a;
  const double t = std::clamp((p - a).dot(d) / len_sq, 0.0, 1.0);
  return a + t * d;
}

inline TrianglePoint closest_point_on_triangle_inline(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                                      const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  auto done = [&](const Eigen::Vector3d& q) { return TrianglePoint{q, (p - q).squaredNorm()}; };
  const Eigen::Vector3d e0 = b - a, e1 = c - a;
  // Collinear or coincident corners (sine of every angle below ~1e-12): the region tests
  // below would divide by zero-length edges, and the triangle is its edges anyway.
  if (e0.cross(e1).squaredNorm() <= 1e-24 * e0.squaredNorm() * e1.squaredNorm()) {
    const Eigen::Vector3d q0 = closest_on_segment(p, a, b), q1 = closest_on_segment(p, b, c),
                          q2 = closest_on_segment(p, c, a);
    const double s0 = (p - q0).squaredNorm(), s1 = (p - q1).squaredNorm(), s2 = (p - q2).squaredNorm();
    if (s0 <= s1 && s0 <= s2) return {q0, s0};
    return s1 <= s2 ? TrianglePoint{q1, s1} : TrianglePoint{q2, s2};
  }
  const Eigen::Vector3d pa = p - a;
  const double d1 = e0.dot(pa), d2 = e1.dot(pa);
  if (d1 <= 0.0 && d2 <= 0.0) return done(a);  // behind a along both edges

  const Eigen::Vector3d pb = p - b;
  const double d3 = e0.dot(pb), d4 = e1.dot(pb);
  if (d3 >= 0.0 && d4 <= d3) return done(b);  // beyond b along ab, and not towards c

  const double vc = d1 * d4 - d3 * d2;  // ∝ barycentric weight of c
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) return done(a + (d1 / (d1 - d3)) * e0);  // edge ab

  const Eigen::Vector3d pc = p - c;
  const double d5 = e0.dot(pc), d6 = e1.dot(pc);
  if (d6 >= 0.0 && d5 <= d6) return done(c);

  const double vb = d5 * d2 - d1 * d6;                                              // ∝ weight of b
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) return done(a + (d2 / (d2 - d6)) * e1);  // edge ac

  const double va = d3 * d6 - d5 * d4;  // ∝ weight of a
  const double along_bc_from_b = d4 - d3, along_bc_from_c = d5 - d6;
  if (va <= 0.0 && along_bc_from_b >= 0.0 && along_bc_from_c >= 0.0) {
    return done(b + (along_bc_from_b / (along_bc_from_b + along_bc_from_c)) * (c - b));  // edge bc
  }

  const double sum = va + vb + vc;                     // ∝ twice the squared area, > 0 here
  return done(a + (vb / sum) * e0 + (vc / sum) * e1);  // inside the face
}

}  // namespace tessera::detail
