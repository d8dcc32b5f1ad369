// Parametrisations, exact normals and area elements of the synthetic shapes, the implicit
// double torus, and the trefoil core of the knotted torus. Constants are documented in
// include/tessera/synth/shapes.hpp.

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "synth/synth_detail.hpp"

namespace tessera::synth_detail {

namespace {

using Eigen::Vector3d;

// A torus with axis `axis_z` (the local z axis in world coordinates), local x axis `axis_x`.
Patch torus_patch(double big_r, double small_r, const Vector3d& centre, const Eigen::Matrix3d& frame) {
  Patch patch;
  patch.u0 = 0.0;
  patch.u1 = kTwoPi;
  patch.v0 = 0.0;
  patch.v1 = kTwoPi;
  patch.eval = [=](double u, double v) {
    const double cu = std::cos(u), su = std::sin(u), cv = std::cos(v), sv = std::sin(v);
    const Vector3d local_n(cv * cu, cv * su, sv);
    const Vector3d local_p((big_r + small_r * cv) * cu, (big_r + small_r * cv) * su, small_r * sv);
    return PatchEval{centre + frame * local_p, frame * local_n, small_r * (big_r + small_r * cv)};
  };
  patch.area_element_max = small_r * (big_r + small_r);
  patch.weight = big_r * small_r;  // area 4π²Rr
  patch.curvature_sq = [=](double, double v, const Vector3d&) {
    const double k2 = std::cos(v) / (big_r + small_r * std::cos(v));
    return 1.0 / (small_r * small_r) + k2 * k2;
  };
  return patch;
}

// Sphere-like patch over (φ, z) ∈ [0, 2π) × [z0, 1]; Archimedes: dA = dφ dz on the sphere.
Patch ellipsoid_patch(double a, double b, double c, double z0) {
  Patch patch;
  patch.u0 = 0.0;
  patch.u1 = kTwoPi;
  patch.v0 = z0;
  patch.v1 = 1.0;
  patch.eval = [=](double u, double v) {
    const double rho = std::sqrt(std::max(0.0, 1.0 - v * v));
    const Vector3d s(rho * std::cos(u), rho * std::sin(u), v);
    const Vector3d g(s.x() / a, s.y() / b, s.z() / c);
    // The linear map diag(a,b,c) scales the sphere's area element by abc·|diag⁻¹ s|.
    return PatchEval{Vector3d(a * s.x(), b * s.y(), c * s.z()), g.normalized(), a * b * c * g.norm()};
  };
  patch.area_element_max = a * b * c / std::min({a, b, c});
  patch.curvature_sq = [=](double, double, const Vector3d& p) {
    // Ellipsoid x²/a² + y²/b² + z²/c² = 1: with q = Σ x_i²/a_i⁴,
    // K = 1/(a²b²c² q²), H = (|p|² − a² − b² − c²) / (2 a²b²c² q^{3/2}); κ₁² + κ₂² = 4H² − 2K.
    const double abc_sq = a * a * b * b * c * c;
    const double q =
        p.x() * p.x() / (a * a * a * a) + p.y() * p.y() / (b * b * b * b) + p.z() * p.z() / (c * c * c * c);
    const double gauss = 1.0 / (abc_sq * q * q);
    const double mean = (p.squaredNorm() - a * a - b * b - c * c) / (2.0 * abc_sq * std::pow(q, 1.5));
    return std::max(0.0, 4.0 * mean * mean - 2.0 * gauss);
  };
  return patch;
}

Patch plane_patch(double half, std::function<bool(double, double)> keep) {
  Patch patch;
  patch.u0 = -half;
  patch.u1 = half;
  patch.v0 = -half;
  patch.v1 = half;
  patch.eval = [](double u, double v) { return PatchEval{Vector3d(u, v, 0.0), Vector3d::UnitZ(), 1.0}; };
  patch.keep = std::move(keep);
  patch.curvature_sq = [](double, double, const Vector3d&) { return 0.0; };
  return patch;
}

constexpr double kCubeHalf = 0.8;
constexpr double kCubeEdgeRadius = 0.1;  // curvature proxy of the sharp edges

Patch cube_face(int axis, double sign) {
  // Face frame: normal e_axis·sign, tangents chosen so that t1 × t2 = normal.
  Vector3d nrm = Vector3d::Zero();
  nrm[axis] = sign;
  Vector3d t1 = Vector3d::Zero();
  t1[(axis + 1) % 3] = 1.0;
  const Vector3d t2 = nrm.cross(t1);
  Patch patch;
  patch.u0 = -kCubeHalf;
  patch.u1 = kCubeHalf;
  patch.v0 = -kCubeHalf;
  patch.v1 = kCubeHalf;
  patch.eval = [=](double u, double v) { return PatchEval{kCubeHalf * nrm + u * t1 + v * t2, nrm, 1.0}; };
  patch.curvature_sq = [](double u, double v, const Vector3d&) {
    const double d = kCubeHalf - std::max(std::abs(u), std::abs(v));
    const double k = 1.0 / (kCubeEdgeRadius + d);
    return k * k;
  };
  return patch;
}

constexpr double kMobiusR = 0.7;
constexpr double kMobiusHalfWidth = 0.3;

Patch mobius_patch() {
  Patch patch;
  patch.u0 = 0.0;
  patch.u1 = kTwoPi;
  patch.v0 = -kMobiusHalfWidth;
  patch.v1 = kMobiusHalfWidth;
  patch.eval = [](double u, double v) {
    const double cu = std::cos(u), su = std::sin(u), ch = std::cos(0.5 * u), sh = std::sin(0.5 * u);
    const double rad = kMobiusR + v * ch;
    const Vector3d p(rad * cu, rad * su, v * sh);
    const Vector3d pu(-rad * su - 0.5 * v * sh * cu, rad * cu - 0.5 * v * sh * su, 0.5 * v * ch);
    const Vector3d pv(ch * cu, ch * su, sh);
    const Vector3d cr = pu.cross(pv);
    const double len = cr.norm();
    return PatchEval{p, cr / len, len};
  };
  // |p_u × p_v| ≤ |p_u||p_v|, |p_v| = 1 and |p_u|² = (R + v cos(u/2))² + v²/4.
  patch.area_element_max = std::hypot(kMobiusR + kMobiusHalfWidth, 0.5 * kMobiusHalfWidth);
  return patch;
}

// ---- trefoil ----
Vector3d knot_d1(double t) {
  return kKnotScale * Vector3d(std::cos(t) + 4.0 * std::cos(2 * t), -std::sin(t) + 4.0 * std::sin(2 * t),
                               -3.0 * std::cos(3 * t));
}
Vector3d knot_d2(double t) {
  return kKnotScale * Vector3d(-std::sin(t) - 8.0 * std::sin(2 * t), -std::cos(t) + 8.0 * std::cos(2 * t),
                               9.0 * std::sin(3 * t));
}

Patch knot_patch() {
  Patch patch;
  patch.u0 = 0.0;
  patch.u1 = kTwoPi;
  patch.v0 = 0.0;
  patch.v1 = kTwoPi;
  // Frenet frame (the trefoil's curvature never vanishes, and the frame is periodic).
  // p = c + r(N cos θ + B sin θ); by Frenet–Serret, |p_t × p_θ| = r|c'|(1 − rκ cos θ).
  patch.eval = [](double t, double th) {
    const Vector3d d1 = knot_d1(t), d2 = knot_d2(t);
    const double speed = d1.norm();
    const Vector3d tangent = d1 / speed;
    const Vector3d cr = d1.cross(d2);
    const double kappa = cr.norm() / (speed * speed * speed);
    const Vector3d binormal = cr.normalized();
    const Vector3d principal = binormal.cross(tangent);
    const Vector3d radial = std::cos(th) * principal + std::sin(th) * binormal;
    return PatchEval{knot_curve(t) + kKnotTube * radial, radial,
                     kKnotTube * speed * (1.0 - kKnotTube * kappa * std::cos(th))};
  };
  double bound = 0.0;
  for (int i = 0; i < 4096; ++i) {
    const double t = kTwoPi * i / 4096.0;
    const Vector3d d1 = knot_d1(t), d2 = knot_d2(t);
    const double speed = d1.norm();
    const double kappa = d1.cross(d2).norm() / (speed * speed * speed);
    bound = std::max(bound, kKnotTube * speed * (1.0 + kKnotTube * kappa));
  }
  patch.area_element_max = 1.02 * bound;  // margin over the sampled maximum
  return patch;
}

// ---- double torus ----
constexpr double kDtCentre = 0.5, kDtR = 0.4, kDtr = 0.2, kDtBlend = 0.1;

double torus_sdf(const Vector3d& p, double cx, Vector3d* grad) {
  const double qx = p.x() - cx, qy = p.y(), qz = p.z();
  const double rho = std::hypot(qx, qy);
  const double a = rho - kDtR;
  const double d = std::hypot(a, qz);
  if (grad != nullptr) {
    if (d > 0.0 && rho > 0.0) {
      *grad = Vector3d(a * qx / rho, a * qy / rho, qz) / d;
    } else {
      *grad = Vector3d::UnitZ();
    }
  }
  return d - kDtr;
}

}  // namespace

Vector3d knot_curve(double t) {
  return kKnotScale *
         Vector3d(std::sin(t) + 2.0 * std::sin(2 * t), std::cos(t) - 2.0 * std::cos(2 * t), -std::sin(3 * t));
}

double distance_to_knot_curve(const Vector3d& p) {
  // Global search on a fine parameter grid, then Newton on d/dt |c(t) − p|² = 0.
  constexpr int kSteps = 512;
  double best_t = 0.0, best_sq = std::numeric_limits<double>::infinity();
  for (int i = 0; i < kSteps; ++i) {
    const double t = kTwoPi * i / kSteps;
    const double d_sq = (knot_curve(t) - p).squaredNorm();
    if (d_sq < best_sq) {
      best_sq = d_sq;
      best_t = t;
    }
  }
  double t = best_t;
  for (int it = 0; it < 30; ++it) {
    const Vector3d diff = knot_curve(t) - p;
    const Vector3d d1 = knot_d1(t);
    const double g = diff.dot(d1);
    const double h = d1.squaredNorm() + diff.dot(knot_d2(t));
    if (h <= 0.0) break;
    const double step = g / h;
    t -= std::clamp(step, -0.01, 0.01);
    if (std::abs(step) < 1e-15) break;
  }
  return std::min(std::sqrt(best_sq), (knot_curve(t) - p).norm());
}

double double_torus_f(const Vector3d& p, Vector3d* gradient) {
  Vector3d g1, g2;
  const double t1 = torus_sdf(p, -kDtCentre, gradient ? &g1 : nullptr);
  const double t2 = torus_sdf(p, kDtCentre, gradient ? &g2 : nullptr);
  // Polynomial smooth minimum; its gradient is exactly the h-mix of the two gradients.
  const double h = std::clamp(0.5 + 0.5 * (t2 - t1) / kDtBlend, 0.0, 1.0);
  if (gradient != nullptr) *gradient = h * g1 + (1.0 - h) * g2;
  return t2 + h * (t1 - t2) - kDtBlend * h * (1.0 - h);
}

Vector3d project_double_torus(const Vector3d& p) {
  Vector3d x = p;
  for (int it = 0; it < 60; ++it) {
    Vector3d g;
    const double f = double_torus_f(x, &g);
    if (std::abs(f) < 1e-15) break;
    const double gg = g.squaredNorm();
    if (gg < 1e-12) break;
    x -= (f / gg) * g;
  }
  return x;
}

Vector3d double_torus_normal(const Vector3d& p) {
  Vector3d g;
  double_torus_f(p, &g);
  return g.normalized();
}

double double_torus_curvature_sq(const Vector3d& p) {
  // Shape operator from central differences of the unit gradient field in the tangent plane.
  const Vector3d n = double_torus_normal(p);
  const Vector3d t1 = n.unitOrthogonal();
  const Vector3d t2 = n.cross(t1);
  constexpr double kH = 1e-5;
  const Vector3d dn1 = (double_torus_normal(p + kH * t1) - double_torus_normal(p - kH * t1)) / (2 * kH);
  const Vector3d dn2 = (double_torus_normal(p + kH * t2) - double_torus_normal(p - kH * t2)) / (2 * kH);
  return dn1.dot(t1) * dn1.dot(t1) + dn1.dot(t2) * dn1.dot(t2) + dn2.dot(t1) * dn2.dot(t1) +
         dn2.dot(t2) * dn2.dot(t2);
}

double finite_difference_curvature_sq(const Patch& patch, double u, double v) {
  const double hu = 1e-5 * (patch.u1 - patch.u0), hv = 1e-5 * (patch.v1 - patch.v0);
  const PatchEval pu0 = patch.eval(u - hu, v), pu1 = patch.eval(u + hu, v);
  const PatchEval pv0 = patch.eval(u, v - hv), pv1 = patch.eval(u, v + hv);
  const Vector3d xu = (pu1.p - pu0.p) / (2 * hu), xv = (pv1.p - pv0.p) / (2 * hv);
  const Vector3d nu = (pu1.n - pu0.n) / (2 * hu), nv = (pv1.n - pv0.n) / (2 * hv);
  const Vector3d e1 = xu.normalized();
  const Vector3d e2 = (xv - xv.dot(e1) * e1).normalized();
  Eigen::Matrix2d jac, dn;
  jac << e1.dot(xu), e1.dot(xv), e2.dot(xu), e2.dot(xv);
  dn << e1.dot(nu), e1.dot(nv), e2.dot(nu), e2.dot(nv);
  const Eigen::Matrix2d shape_op = dn * jac.inverse();
  return shape_op.squaredNorm();
}

std::vector<Patch> shape_patches(Shape shape) {
  std::vector<Patch> patches;
  switch (shape) {
    case Shape::kSphere:
      patches.push_back(ellipsoid_patch(1.0, 1.0, 1.0, -1.0));
      break;
    case Shape::kEllipsoid:
      patches.push_back(ellipsoid_patch(1.0, 0.7, 0.5, -1.0));
      break;
    case Shape::kHemisphere:
      patches.push_back(ellipsoid_patch(1.0, 1.0, 1.0, 0.0));
      break;
    case Shape::kTorus:
      patches.push_back(torus_patch(0.7, 0.3, Vector3d::Zero(), Eigen::Matrix3d::Identity()));
      break;
    case Shape::kThreeRings: {
      Eigen::Matrix3d upright;  // local z → world y: the middle ring lies in the xz plane
      upright << 1, 0, 0, 0, 0, -1, 0, 1, 0;
      patches.push_back(torus_patch(0.4, 0.08, Vector3d(-0.55, 0, 0), Eigen::Matrix3d::Identity()));
      patches.push_back(torus_patch(0.4, 0.08, Vector3d(0, 0, 0), upright));
      patches.push_back(torus_patch(0.4, 0.08, Vector3d(0.55, 0, 0), Eigen::Matrix3d::Identity()));
      break;
    }
    case Shape::kOpenCylinder: {
      Patch patch;
      patch.u0 = 0.0;
      patch.u1 = kTwoPi;
      patch.v0 = -1.0;
      patch.v1 = 1.0;
      patch.eval = [](double u, double v) {
        const Vector3d radial(std::cos(u), std::sin(u), 0.0);
        return PatchEval{0.5 * radial + Vector3d(0, 0, v), radial, 0.5};
      };
      patch.area_element_max = 0.5;
      patch.curvature_sq = [](double, double, const Vector3d&) { return 4.0; };
      patches.push_back(patch);
      break;
    }
    case Shape::kDisc:
      patches.push_back(plane_patch(1.0, [](double u, double v) { return u * u + v * v <= 1.0; }));
      break;
    case Shape::kPlaneWithHoles:
      patches.push_back(plane_patch(1.0, [](double u, double v) {
        const auto outside = [&](double cx, double cy, double r) {
          return (u - cx) * (u - cx) + (v - cy) * (v - cy) >= r * r;
        };
        return outside(-0.5, -0.5, 0.3) && outside(0.5, -0.5, 0.2) && outside(-0.5, 0.5, 0.25);
      }));
      break;
    case Shape::kCube:
      for (int axis = 0; axis < 3; ++axis) {
        patches.push_back(cube_face(axis, 1.0));
        patches.push_back(cube_face(axis, -1.0));
      }
      break;
    case Shape::kKnottedTorus:
      patches.push_back(knot_patch());
      break;
    case Shape::kMobius:
      patches.push_back(mobius_patch());
      break;
    case Shape::kDoubleTorus:
      break;  // implicit
  }
  return patches;
}

TriangleMesh MeshBuilder::finish() const {
  TriangleMesh mesh;
  const auto n = static_cast<Eigen::Index>(positions_.size());
  mesh.vertices.resize(3, n);
  mesh.normals.resize(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    mesh.vertices.col(i) = positions_[static_cast<std::size_t>(i)];
    mesh.normals.col(i) = normals_[static_cast<std::size_t>(i)];
  }
  mesh.triangles = triangles_;
  return mesh;
}

}  // namespace tessera::synth_detail
