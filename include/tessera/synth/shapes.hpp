#pragma once
// Synthetic surfaces with known topology (`tessera sample`): the backbone of every
// reconstruction test. Each shape samples points with exact normals and has a fine truth
// tessellation with the same topology. Shapes fit in roughly [-1, 1]^3.
//
// Geometry of each shape (all lengths in model units, centred at the origin unless noted):
//   sphere            radius 1.
//   ellipsoid         semi-axes (1, 0.7, 0.5) along x, y, z.
//   torus             axis z, major radius R = 0.7, tube radius r = 0.3.
//   double-torus      genus 2: the zero set of a C¹ smooth union (polynomial smooth-min,
//                     blend width k = 0.1) of the signed distances of two tori with axis z,
//                     centres (±0.5, 0, 0), R = 0.4, r = 0.2. Outside where f > 0.
//   hemisphere        the unit sphere's part z ≥ 0; boundary: the unit circle in z = 0.
//   open-cylinder     axis z, radius 0.5, z ∈ [-1, 1], no caps; normals point away from the
//                     axis; boundary: the two rim circles.
//   disc              unit disc in z = 0, normal +z; boundary: the unit circle.
//   plane-with-holes  the square [-1, 1]² in z = 0, normal +z, minus three round holes:
//                     centre (-0.5, -0.5) radius 0.3, (0.5, -0.5) radius 0.2,
//                     (-0.5, 0.5) radius 0.25. Boundary: the square and the three circles.
//   cube              the surface of [-0.8, 0.8]³ (sharp edges, face normals).
//   three-rings       three disjoint tori (R = 0.4, r = 0.08) linked as a chain, like the
//                     kernel paper's "three non-touching rings": centres (-0.55, 0, 0) axis z,
//                     (0, 0, 0) axis y, (0.55, 0, 0) axis z. Closest gap between tubes ≈ 0.09.
//   knotted-torus     a tube of radius 0.12 around the trefoil
//                     c(t) = (sin t + 2 sin 2t, cos t − 2 cos 2t, −sin 3t) / 3.2, t ∈ [0, 2π).
//                     The core's curvature radius is ≥ 0.40 and its closest approach between
//                     distant parts is ≈ 0.38, so the tube does not self-intersect.
//   mobius            ((R + v cos(u/2)) cos u, (R + v cos(u/2)) sin u, v sin(u/2)), R = 0.7,
//                     u ∈ [0, 2π), v ∈ [-0.3, 0.3]; the normal is the local normal
//                     p_u × p_v / |p_u × p_v| of this parametrisation (it flips across u = 0).

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

enum class Shape : std::uint8_t {
  kSphere,
  kEllipsoid,
  kTorus,
  kDoubleTorus,     ///< genus 2
  kHemisphere,      ///< one boundary loop
  kOpenCylinder,    ///< two boundary loops
  kDisc,            ///< one boundary loop
  kPlaneWithHoles,  ///< square with 3 round holes: 4 boundary loops
  kCube,            ///< sharp edges, genus 0
  kThreeRings,      ///< three separate tori (kernel paper)
  kKnottedTorus,    ///< a tube around a trefoil knot, genus 1
  kMobius,          ///< non-orientable, one boundary loop
};

enum class Distribution : std::uint8_t {
  kUniform,    ///< i.i.d. area-uniform
  kBlueNoise,  ///< area-uniform Poisson-disc-like (dart throwing / elimination)
  kCurvature,  ///< denser where curvature is high
};

struct ExpectedTopology {
  int components = 1;
  int genus = 0;           ///< total over components (Möbius: 0, the floor of 1/2, as mesh_stats reports)
  int boundary_loops = 0;  ///< total
  bool orientable = true;
};

struct SampleOptions {
  std::size_t n = 10000;  ///< number of points, ≥ 1
  std::uint64_t seed = 1;
  double noise = 0.0;  ///< Gaussian σ along the normal, as a fraction of the bbox diagonal, ≥ 0
  Distribution distribution = Distribution::kBlueNoise;
};

struct TruthOptions {
  std::size_t target_faces = 200000;  ///< approximate face count of the tessellation, ≥ 100
};

/// n samples with exact unit normals (outward for closed shapes) in `normals`.
/// Deterministic for a given seed (std::mt19937_64 with the library's own uniform and
/// Gaussian transforms, so the same on every standard library). Distributions:
/// - kUniform: i.i.d. area-uniform (rejection by the area element of each parametrisation;
///   the double torus samples a fine tessellation and projects exactly onto the surface).
/// - kBlueNoise: weighted sample elimination (Yuksel 2015) from 4n uniform candidates with
///   Euclidean distances: area-uniform, with a minimum spacing near the Poisson-disc one.
/// - kCurvature: area density ∝ min(1 + (0.5·κ)², 100), κ² = κ₁² + κ₂² (principal
///   curvatures). Flat shapes are uniform; the cube treats its edges as rounded with radius
///   0.1, κ = 1 / (0.1 + distance to the nearest edge).
/// With noise > 0 every point moves along its normal by a Gaussian of σ = noise ×
/// shape_bounds(shape).diagonal().norm(); the normals stay those of the unmoved point.
/// Throws Error(kInvalidArgument) for n == 0, n > 2^31, or noise < 0 or not finite.
PointCloud sample_shape(Shape shape, const SampleOptions& options = {});

/// A fine, manifold, outward-oriented tessellation with the shape's topology. Vertices lie
/// on the surface (projected exactly; the Möbius strip and cube vertices are exact points
/// of their parametrisations); `normals` holds the exact surface normals at the vertices.
/// Throws Error(kInvalidArgument) for target_faces < 100.
TriangleMesh truth_mesh(Shape shape, const TruthOptions& options = {});

ExpectedTopology expected_topology(Shape shape);

/// Distance from `p` to the shape's true boundary curves (+inf for closed shapes).
double distance_to_boundary(Shape shape, const Eigen::Vector3d& p);

/// Unsigned Euclidean distance from `p` to the shape's surface. Exact (to rounding or a
/// converged 1-D/2-D minimisation) for every shape except the double torus, where it is
/// |f| / |∇f|, exact away from the blend and first-order accurate near the surface there.
/// For the knotted torus it is exact within the tube's reach (distance < 0.19).
double distance_to_surface(Shape shape, const Eigen::Vector3d& p);

/// Axis-aligned bounding box of the true surface (analytic; for the double torus measured
/// once on a fine tessellation). Its diagonal is the noise reference of SampleOptions.
Eigen::AlignedBox3d shape_bounds(Shape shape);

/// "sphere", "ellipsoid", "torus", "double-torus", "hemisphere", "open-cylinder", "disc",
/// "plane-with-holes", "cube", "three-rings", "knotted-torus", "mobius".
std::string_view to_string(Shape shape);
std::optional<Shape> parse_shape(std::string_view name);  ///< also accepts '_' for '-'
std::span<const Shape> all_shapes();

/// "uniform", "blue-noise", "curvature".
std::string_view to_string(Distribution d);
std::optional<Distribution> parse_distribution(std::string_view name);  ///< also accepts '_'

}  // namespace tessera
