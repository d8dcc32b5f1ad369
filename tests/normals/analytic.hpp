#pragma once
// Small analytic test clouds with exact normals for the normals tests (area-uniform i.i.d.
// samples, optional Gaussian noise along the normal). Independent of tessera::synth so the
// normals stage is checked against formulas written here.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>

#include "tessera/core/point_cloud.hpp"

namespace tessera::test {

enum class Analytic { kSphere, kTorus, kHemisphere, kDisc, kOpenCylinder, kPlaneWithHoles, kCube, kMobius };

inline const char* name(Analytic a) {
  switch (a) {
    case Analytic::kSphere: return "sphere";
    case Analytic::kTorus: return "torus";
    case Analytic::kHemisphere: return "hemisphere";
    case Analytic::kDisc: return "disc";
    case Analytic::kOpenCylinder: return "open-cylinder";
    case Analytic::kPlaneWithHoles: return "plane-with-holes";
    case Analytic::kCube: return "cube";
    case Analytic::kMobius: return "mobius";
  }
  return "?";
}

/// n samples; `normals` holds the exact unit normal (outward for closed shapes).
/// noise: Gaussian σ along the normal as a fraction of the bounding-box diagonal.
inline PointCloud analytic_cloud(Analytic shape, std::size_t n, std::uint64_t seed, double noise = 0.0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const double pi = std::numbers::pi;
  PointCloud c;
  c.positions.resize(3, static_cast<Eigen::Index>(n));
  c.normals.resize(3, static_cast<Eigen::Index>(n));
  double diag = 0.0;
  for (std::size_t s = 0; s < n; ++s) {
    Eigen::Vector3d p = Eigen::Vector3d::Zero(), nn = Eigen::Vector3d::UnitZ();
    switch (shape) {
      case Analytic::kSphere: {
        Eigen::Vector3d g(gauss(rng), gauss(rng), gauss(rng));
        nn = g.normalized();
        p = nn;
        diag = 2.0 * std::sqrt(3.0);
        break;
      }
      case Analytic::kHemisphere: {
        Eigen::Vector3d g(gauss(rng), gauss(rng), std::abs(gauss(rng)));
        nn = g.normalized();
        p = nn;
        diag = std::sqrt(4.0 + 4.0 + 1.0);
        break;
      }
      case Analytic::kTorus: {
        const double R = 1.0, r = 0.35;
        double phi;
        do phi = 2 * pi * u01(rng); while (u01(rng) * (R + r) > R + r * std::cos(phi));
        const double th = 2 * pi * u01(rng);
        nn = Eigen::Vector3d(std::cos(phi) * std::cos(th), std::cos(phi) * std::sin(th), std::sin(phi));
        p = Eigen::Vector3d(R * std::cos(th), R * std::sin(th), 0.0) + r * nn;
        diag = std::sqrt(2 * 2.7 * 2.7 + 0.7 * 0.7);
        break;
      }
      case Analytic::kDisc: {
        const double rad = std::sqrt(u01(rng)), th = 2 * pi * u01(rng);
        p = Eigen::Vector3d(rad * std::cos(th), rad * std::sin(th), 0.0);
        nn = Eigen::Vector3d::UnitZ();
        diag = std::sqrt(8.0);
        break;
      }
      case Analytic::kOpenCylinder: {
        const double th = 2 * pi * u01(rng);
        nn = Eigen::Vector3d(std::cos(th), std::sin(th), 0.0);
        p = 0.6 * nn + Eigen::Vector3d(0, 0, 2.0 * u01(rng) - 1.0);
        diag = std::sqrt(1.2 * 1.2 * 2 + 4.0);
        break;
      }
      case Analytic::kPlaneWithHoles: {
        const Eigen::Vector2d holes[3] = {{-0.45, -0.4}, {0.5, -0.3}, {0.0, 0.5}};
        Eigen::Vector2d q;
        bool inside;
        do {
          q = Eigen::Vector2d(2 * u01(rng) - 1, 2 * u01(rng) - 1);
          inside = false;
          for (const auto& h : holes) inside = inside || (q - h).norm() < 0.25;
        } while (inside);
        p = Eigen::Vector3d(q.x(), q.y(), 0.0);
        nn = Eigen::Vector3d::UnitZ();
        diag = std::sqrt(8.0);
        break;
      }
      case Analytic::kCube: {
        const int face = static_cast<int>(u01(rng) * 6) % 6;
        const int axis = face / 2;
        const double side = face % 2 == 0 ? 1.0 : -1.0;
        p = Eigen::Vector3d(2 * u01(rng) - 1, 2 * u01(rng) - 1, 2 * u01(rng) - 1);
        p(axis) = side;
        nn = Eigen::Vector3d::Zero();
        nn(axis) = side;
        diag = 2.0 * std::sqrt(3.0);
        break;
      }
      case Analytic::kMobius: {
        // x = (R + v cos(t/2)) cos t, ..., z = v sin(t/2); area-uniform by rejection on |x_t × x_v|.
        const double R = 1.0, w = 0.4;
        double t, v, jac, jmax = std::sqrt((R + w) * (R + w) + 0.25 * w * w);
        do {
          t = 2 * pi * u01(rng);
          v = w * (2 * u01(rng) - 1);
          const double a = R + v * std::cos(t / 2);
          jac = std::sqrt(a * a + 0.25 * v * v);
        } while (u01(rng) * jmax > jac);
        const double a = R + v * std::cos(t / 2);
        p = Eigen::Vector3d(a * std::cos(t), a * std::sin(t), v * std::sin(t / 2));
        const Eigen::Vector3d xt(-a * std::sin(t) - 0.5 * v * std::sin(t / 2) * std::cos(t),
                                 a * std::cos(t) - 0.5 * v * std::sin(t / 2) * std::sin(t), 0.5 * v * std::cos(t / 2));
        const Eigen::Vector3d xv(std::cos(t / 2) * std::cos(t), std::cos(t / 2) * std::sin(t), std::sin(t / 2));
        nn = xt.cross(xv).normalized();
        diag = std::sqrt(2 * 2.8 * 2.8 + 0.8 * 0.8);
        break;
      }
    }
    c.positions.col(static_cast<Eigen::Index>(s)) = p;
    c.normals.col(static_cast<Eigen::Index>(s)) = nn;
  }
  if (noise > 0.0) {
    for (Eigen::Index s = 0; s < c.positions.cols(); ++s) c.positions.col(s) += noise * diag * gauss(rng) * c.normals.col(s);
  }
  return c;
}

}  // namespace tessera::test
