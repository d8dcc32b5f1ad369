#pragma once
// Private pieces of the synthetic shapes: a portable PRNG, parametric patches, the
// implicit double torus, curvature, and a tiny mesh builder.

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <vector>

#include "tessera/core/triangle_mesh.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera::synth_detail {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

/// std::mt19937_64's output sequence is fixed by the standard; the transforms to uniform
/// and Gaussian numbers are ours, because std:: distributions differ between libraries.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}
  /// Uniform in [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Standard normal, Marsaglia's polar method (the spare value is kept).
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double x = 0.0, y = 0.0, s = 0.0;
    do {
      x = uniform(-1.0, 1.0);
      y = uniform(-1.0, 1.0);
      s = x * x + y * y;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = y * f;
    has_spare_ = true;
    return x * f;
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

/// One evaluation of a parametrisation: point, exact unit normal, area element |p_u × p_v|.
struct PatchEval {
  Eigen::Vector3d p;
  Eigen::Vector3d n;
  double area_element = 0.0;
};

/// A parametric piece of a surface over [u0, u1] × [v0, v1].
struct Patch {
  double u0 = 0.0, u1 = 1.0, v0 = 0.0, v1 = 1.0;
  std::function<PatchEval(double u, double v)> eval;
  std::function<bool(double u, double v)> keep;  ///< domain mask (empty: whole rectangle)
  double area_element_max = 1.0;                 ///< upper bound of area_element (rejection)
  double weight = 1.0;                           ///< relative area among the shape's patches
  /// κ₁² + κ₂² at (u, v); empty: finite differences of eval.
  std::function<double(double u, double v, const Eigen::Vector3d& p)> curvature_sq;
};

/// The patches of a parametric shape (every shape except the double torus).
std::vector<Patch> shape_patches(Shape shape);

/// κ₁² + κ₂² at (u, v) by central differences of p and n (the Weingarten map in an
/// orthonormal tangent frame).
double finite_difference_curvature_sq(const Patch& patch, double u, double v);

// ---- double torus: smooth union of two torus distance functions ----
/// f and (optionally) its exact gradient; f > 0 outside.
double double_torus_f(const Eigen::Vector3d& p, Eigen::Vector3d* gradient);
/// Newton steps along the gradient until |f| < 1e-15 (or no progress).
Eigen::Vector3d project_double_torus(const Eigen::Vector3d& p);
Eigen::Vector3d double_torus_normal(const Eigen::Vector3d& p);
double double_torus_curvature_sq(const Eigen::Vector3d& p);
/// Marching tetrahedra on a grid of spacing h over the double torus's box, vertices
/// projected onto the surface; closed, manifold, outward-oriented.
TriangleMesh double_torus_mesh(double h);
/// A fixed fine tessellation (built once) used for sampling and bounds.
const TriangleMesh& double_torus_sampling_mesh();

// ---- knotted torus ----
constexpr double kKnotScale = 1.0 / 3.2;
constexpr double kKnotTube = 0.12;
Eigen::Vector3d knot_curve(double t);
/// Distance from p to the trefoil core curve.
double distance_to_knot_curve(const Eigen::Vector3d& p);

/// Indexed mesh assembly with vertex identification by an integer key.
class MeshBuilder {
 public:
  using Key = std::array<std::int64_t, 4>;
  VertexIndex vertex(const Key& key, const Eigen::Vector3d& p, const Eigen::Vector3d& n) {
    auto [it, inserted] = index_.try_emplace(key, static_cast<VertexIndex>(positions_.size()));
    if (inserted) {
      positions_.push_back(p);
      normals_.push_back(n);
    }
    return it->second;
  }
  void triangle(VertexIndex a, VertexIndex b, VertexIndex c) { triangles_.push_back({a, b, c}); }
  const Eigen::Vector3d& position(VertexIndex v) const { return positions_[v]; }
  TriangleMesh finish() const;

 private:
  std::map<Key, VertexIndex> index_;
  std::vector<Eigen::Vector3d> positions_;
  std::vector<Eigen::Vector3d> normals_;
  std::vector<Triangle> triangles_;
};

}  // namespace tessera::synth_detail
