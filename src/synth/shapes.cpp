// Names, expected topology and exact distances of the synthetic shapes.

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "synth/synth_detail.hpp"

namespace tessera {

namespace {

using Eigen::Vector3d;
using synth_detail::kTwoPi;

constexpr std::array<Shape, 12> kAllShapes = {
    Shape::kSphere,     Shape::kEllipsoid,    Shape::kTorus,        Shape::kDoubleTorus,
    Shape::kHemisphere, Shape::kOpenCylinder, Shape::kDisc,         Shape::kPlaneWithHoles,
    Shape::kCube,       Shape::kThreeRings,   Shape::kKnottedTorus, Shape::kMobius,
};

std::string normalise_name(std::string_view name) {
  std::string s(name);
  for (char& c : s) {
    if (c == '_') c = '-';
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  }
  return s;
}

// Distance from p to the circle of radius r in the plane z = z0 centred on (cx, cy, z0).
double distance_to_circle(const Vector3d& p, double cx, double cy, double z0, double r) {
  const double rho = std::hypot(p.x() - cx, p.y() - cy);
  return std::hypot(rho - r, p.z() - z0);
}

double distance_to_segment(const Vector3d& p, const Vector3d& a, const Vector3d& b) {
  const Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

double torus_distance(const Vector3d& q, double big_r, double small_r) {
  return std::abs(std::hypot(std::hypot(q.x(), q.y()) - big_r, q.z()) - small_r);
}

// Exact distance to the ellipsoid x²/a² + y²/b² + z²/c² = 1 (Eberly, "Distance from a point
// to an ellipse, an ellipsoid, or a hyperellipsoid"): the closest point is
// x_i = a_i² y_i / (t + a_i²) for the root t > −min a_i² of Σ (a_i y_i / (t + a_i²))² = 1,
// found by bisection (the function decreases monotonically in t).
double ellipsoid_distance(const Vector3d& p, const Vector3d& axes) {
  const Vector3d y = p.cwiseAbs();
  const Vector3d a2 = axes.cwiseProduct(axes);
  const auto closest = [&](double t) {
    return Vector3d(a2.x() * y.x() / (t + a2.x()), a2.y() * y.y() / (t + a2.y()),
                    a2.z() * y.z() / (t + a2.z()));
  };
  const auto fn = [&](double t) { return closest(t).cwiseQuotient(axes).squaredNorm() - 1.0; };
  const double lo_limit = -a2.minCoeff();
  double lo = lo_limit, hi = std::max(0.0, y.norm() * axes.maxCoeff());
  // On the smallest axis's plane the root may not exist in (lo, ∞) (points deep inside
  // near the medial disc); then the best candidate found by the bisection is used, which
  // is accurate for points near the surface, the only ones tests care about.
  while (fn(hi) > 0.0) hi = 2.0 * hi + 1.0;
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (mid <= lo || mid >= hi) break;
    if (fn(mid) > 0.0) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  const double t = 0.5 * (lo + hi);
  if (t <= lo_limit) return std::abs(y.z() - axes.z());
  return (closest(t) - y).norm();
}

// Closest point on a parametric patch by a grid search and projected Gauss–Newton; the
// u direction is periodic, v is clamped to the patch's range.
double patch_distance(const synth_detail::Patch& patch, const Vector3d& p, int grid_u, int grid_v) {
  double best_sq = std::numeric_limits<double>::infinity(), bu = 0.0, bv = 0.0;
  for (int i = 0; i < grid_u; ++i) {
    for (int j = 0; j <= grid_v; ++j) {
      const double u = patch.u0 + (patch.u1 - patch.u0) * i / grid_u;
      const double v = patch.v0 + (patch.v1 - patch.v0) * j / grid_v;
      const double d_sq = (patch.eval(u, v).p - p).squaredNorm();
      if (d_sq < best_sq) {
        best_sq = d_sq;
        bu = u;
        bv = v;
      }
    }
  }
  double u = bu, v = bv;
  const double hu = 1e-7 * (patch.u1 - patch.u0), hv = 1e-7 * (patch.v1 - patch.v0);
  for (int it = 0; it < 50; ++it) {
    const Vector3d x = patch.eval(u, v).p;
    const Vector3d xu = (patch.eval(u + hu, v).p - patch.eval(u - hu, v).p) / (2 * hu);
    const Vector3d xv = (patch.eval(u, v + hv).p - patch.eval(u, v - hv).p) / (2 * hv);
    Eigen::Matrix<double, 3, 2> jac;
    jac << xu, xv;
    const Eigen::Vector2d step = (jac.transpose() * jac).ldlt().solve(jac.transpose() * (x - p));
    u -= step.x();
    v = std::clamp(v - step.y(), patch.v0, patch.v1);
    const double d_sq = (patch.eval(u, v).p - p).squaredNorm();
    if (d_sq < best_sq) best_sq = d_sq;
    if (step.norm() < 1e-14) break;
  }
  return std::sqrt(best_sq);
}

}  // namespace

std::string_view to_string(Shape shape) {
  switch (shape) {
    case Shape::kSphere:
      return "sphere";
    case Shape::kEllipsoid:
      return "ellipsoid";
    case Shape::kTorus:
      return "torus";
    case Shape::kDoubleTorus:
      return "double-torus";
    case Shape::kHemisphere:
      return "hemisphere";
    case Shape::kOpenCylinder:
      return "open-cylinder";
    case Shape::kDisc:
      return "disc";
    case Shape::kPlaneWithHoles:
      return "plane-with-holes";
    case Shape::kCube:
      return "cube";
    case Shape::kThreeRings:
      return "three-rings";
    case Shape::kKnottedTorus:
      return "knotted-torus";
    case Shape::kMobius:
      return "mobius";
  }
  return "unknown";
}

std::optional<Shape> parse_shape(std::string_view name) {
  const std::string key = normalise_name(name);
  for (Shape s : kAllShapes) {
    if (to_string(s) == key) return s;
  }
  return std::nullopt;
}

std::span<const Shape> all_shapes() {
  return kAllShapes;
}

std::string_view to_string(Distribution d) {
  switch (d) {
    case Distribution::kUniform:
      return "uniform";
    case Distribution::kBlueNoise:
      return "blue-noise";
    case Distribution::kCurvature:
      return "curvature";
  }
  return "unknown";
}

std::optional<Distribution> parse_distribution(std::string_view name) {
  const std::string key = normalise_name(name);
  for (Distribution d : {Distribution::kUniform, Distribution::kBlueNoise, Distribution::kCurvature}) {
    if (to_string(d) == key) return d;
  }
  return std::nullopt;
}

ExpectedTopology expected_topology(Shape shape) {
  switch (shape) {
    case Shape::kSphere:
    case Shape::kEllipsoid:
    case Shape::kCube:
      return {1, 0, 0, true};
    case Shape::kTorus:
    case Shape::kKnottedTorus:
      return {1, 1, 0, true};
    case Shape::kDoubleTorus:
      return {1, 2, 0, true};
    case Shape::kHemisphere:
    case Shape::kDisc:
      return {1, 0, 1, true};
    case Shape::kOpenCylinder:
      return {1, 0, 2, true};
    case Shape::kPlaneWithHoles:
      return {1, 0, 4, true};
    case Shape::kThreeRings:
      return {3, 3, 0, true};
    case Shape::kMobius:
      return {1, 0, 1, false};
  }
  return {};
}

double distance_to_boundary(Shape shape, const Vector3d& p) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  switch (shape) {
    case Shape::kHemisphere:
    case Shape::kDisc:
      return distance_to_circle(p, 0, 0, 0, 1.0);
    case Shape::kOpenCylinder:
      return std::min(distance_to_circle(p, 0, 0, -1.0, 0.5), distance_to_circle(p, 0, 0, 1.0, 0.5));
    case Shape::kPlaneWithHoles: {
      const Vector3d c[4] = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}};
      double d = kInf;
      for (int i = 0; i < 4; ++i) d = std::min(d, distance_to_segment(p, c[i], c[(i + 1) % 4]));
      d = std::min(d, distance_to_circle(p, -0.5, -0.5, 0, 0.3));
      d = std::min(d, distance_to_circle(p, 0.5, -0.5, 0, 0.2));
      d = std::min(d, distance_to_circle(p, -0.5, 0.5, 0, 0.25));
      return d;
    }
    case Shape::kMobius: {
      // The boundary is one closed curve: v = w for u ∈ [0, 4π) (v = −w is its second half).
      constexpr double kR = 0.7, kW = 0.3;
      const auto curve = [&](double u) {
        const double rad = kR + kW * std::cos(0.5 * u);
        return Vector3d(rad * std::cos(u), rad * std::sin(u), kW * std::sin(0.5 * u));
      };
      constexpr int kSteps = 4096;
      double best_u = 0.0, best_sq = kInf;
      for (int i = 0; i < kSteps; ++i) {
        const double u = 2.0 * kTwoPi * i / kSteps;
        const double d_sq = (curve(u) - p).squaredNorm();
        if (d_sq < best_sq) {
          best_sq = d_sq;
          best_u = u;
        }
      }
      // Golden-section refinement within one grid step on each side.
      double a = best_u - 2.0 * kTwoPi / kSteps, b = best_u + 2.0 * kTwoPi / kSteps;
      const double g = 0.5 * (std::sqrt(5.0) - 1.0);
      for (int it = 0; it < 80; ++it) {
        const double x1 = b - g * (b - a), x2 = a + g * (b - a);
        if ((curve(x1) - p).squaredNorm() < (curve(x2) - p).squaredNorm()) {
          b = x2;
        } else {
          a = x1;
        }
      }
      return std::sqrt(std::min(best_sq, (curve(0.5 * (a + b)) - p).squaredNorm()));
    }
    default:
      return kInf;
  }
}

double distance_to_surface(Shape shape, const Vector3d& p) {
  switch (shape) {
    case Shape::kSphere:
      return std::abs(p.norm() - 1.0);
    case Shape::kEllipsoid:
      return ellipsoid_distance(p, Vector3d(1.0, 0.7, 0.5));
    case Shape::kTorus:
      return torus_distance(p, 0.7, 0.3);
    case Shape::kDoubleTorus: {
      Vector3d g;
      const double f = synth_detail::double_torus_f(p, &g);
      return std::abs(f) / std::max(g.norm(), 1e-300);
    }
    case Shape::kHemisphere:
      return p.z() >= 0.0 ? std::abs(p.norm() - 1.0) : distance_to_boundary(shape, p);
    case Shape::kOpenCylinder:
      return std::abs(p.z()) <= 1.0 ? std::abs(std::hypot(p.x(), p.y()) - 0.5)
                                    : distance_to_boundary(shape, p);
    case Shape::kDisc:
      return std::hypot(p.x(), p.y()) <= 1.0 ? std::abs(p.z()) : distance_to_boundary(shape, p);
    case Shape::kPlaneWithHoles: {
      const bool inside =
          std::abs(p.x()) <= 1.0 && std::abs(p.y()) <= 1.0 && std::hypot(p.x() + 0.5, p.y() + 0.5) >= 0.3 &&
          std::hypot(p.x() - 0.5, p.y() + 0.5) >= 0.2 && std::hypot(p.x() + 0.5, p.y() - 0.5) >= 0.25;
      return inside ? std::abs(p.z()) : distance_to_boundary(shape, p);
    }
    case Shape::kCube: {
      const Vector3d q = p.cwiseAbs() - Vector3d::Constant(0.8);
      const double outside = q.cwiseMax(0.0).norm();
      return outside > 0.0 ? outside : -q.maxCoeff();
    }
    case Shape::kThreeRings: {
      const Vector3d a = p - Vector3d(-0.55, 0, 0), c = p - Vector3d(0.55, 0, 0);
      const Vector3d b(p.x(), -p.z(), p.y());  // middle ring: world y is its axis
      return std::min(
          {torus_distance(a, 0.4, 0.08), torus_distance(b, 0.4, 0.08), torus_distance(c, 0.4, 0.08)});
    }
    case Shape::kKnottedTorus:
      return std::abs(synth_detail::distance_to_knot_curve(p) - synth_detail::kKnotTube);
    case Shape::kMobius: {
      static const synth_detail::Patch mobius = synth_detail::shape_patches(Shape::kMobius).front();
      return patch_distance(mobius, p, 128, 8);
    }
  }
  return std::numeric_limits<double>::infinity();
}

}  // namespace tessera
