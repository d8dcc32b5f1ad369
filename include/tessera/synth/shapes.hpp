#pragma once
// Synthetic surfaces with known topology (`tessera sample`): the backbone of every
// reconstruction test. Each shape samples points with exact normals and has a fine truth
// tessellation with the same topology. Shapes fit in roughly [-1, 1]^3.

#include <Eigen/Core>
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
  int genus = 0;           ///< total over components
  int boundary_loops = 0;  ///< total
  bool orientable = true;
};

struct SampleOptions {
  std::size_t n = 10000;                            ///< number of points, ≥ 1
  std::uint64_t seed = 1;
  double noise = 0.0;  ///< Gaussian σ along the normal, as a fraction of the bbox diagonal
  Distribution distribution = Distribution::kBlueNoise;
};

struct TruthOptions {
  std::size_t target_faces = 200000;  ///< approximate face count of the tessellation
};

/// n samples with exact unit normals (outward for closed shapes) in `normals`.
/// Deterministic for a given seed. Throws Error(kInvalidArgument) for n == 0.
PointCloud sample_shape(Shape shape, const SampleOptions& options = {});

/// A fine, manifold, outward-oriented tessellation with the shape's topology.
TriangleMesh truth_mesh(Shape shape, const TruthOptions& options = {});

ExpectedTopology expected_topology(Shape shape);

/// Distance from `p` to the shape's true boundary curves (+inf for closed shapes).
double distance_to_boundary(Shape shape, const Eigen::Vector3d& p);

/// "sphere", "ellipsoid", "torus", "double-torus", "hemisphere", "open-cylinder", "disc",
/// "plane-with-holes", "cube", "three-rings", "knotted-torus", "mobius".
std::string_view to_string(Shape shape);
std::optional<Shape> parse_shape(std::string_view name);  ///< also accepts '_' for '-'
std::span<const Shape> all_shapes();

std::string_view to_string(Distribution d);
std::optional<Distribution> parse_distribution(std::string_view name);

}  // namespace tessera
