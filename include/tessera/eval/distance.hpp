#pragma once
// Two-sided surface distances between a mesh and a reference mesh, from area-uniform
// samples (fixed seed) with exact point–triangle distances, and the share of input points
// that are mesh vertices.

#include <cstddef>
#include <cstdint>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

struct DistanceOptions {
  std::size_t samples = 200000;    ///< area-uniform samples on each surface, ≥ 1
  std::uint64_t seed = 1;          ///< sample i depends only on (seed, i), not on the thread count
  int threads = 0;                 ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress = {};  ///< stages "distance-index", "distance" (fraction of queries)
};

struct DistanceStats {
  double hausdorff = 0.0;  ///< max of the two one-sided maxima
  double mean = 0.0;       ///< mean of both sides' sample distances
  double rms = 0.0;
  double chamfer = 0.0;  ///< mean(mesh→ref) + mean(ref→mesh)
  double mesh_to_ref_max = 0.0;
  double ref_to_mesh_max = 0.0;
  double reference_diagonal = 0.0;  ///< bounding-box diagonal of the reference
  double hausdorff_relative = 0.0;  ///< hausdorff / reference_diagonal
  double mean_relative = 0.0;
  double rms_relative = 0.0;
  double chamfer_relative = 0.0;
  /// Mean |n_mesh · n_ref| at the closest points (1 = normals agree up to sign).
  double normal_consistency = 0.0;
  double mesh_to_ref_mean = 0.0;  ///< one-sided means (chamfer = their sum)
  double ref_to_mesh_mean = 0.0;
  std::size_t mesh_samples = 0;  ///< samples actually drawn on each side
  std::size_t reference_samples = 0;
};

/// Two-sided distances. Each surface gets `samples` area-uniform random points (faces of zero
/// area or with a repeated index are ignored); each point's exact distance to the other
/// surface comes from a BVH over its triangles. Normals are the geometric face normals of
/// the sampled face and of the face holding the closest point. Deterministic for any
/// thread count. Units: those of the vertices.
/// Throws Error(kInvalidArgument) when either mesh has no faces of positive area, an index
/// is out of range, a coordinate is NaN/Inf or samples == 0.
DistanceStats surface_distance(const TriangleMesh& mesh, const TriangleMesh& reference,
                               const DistanceOptions& options = {});

/// The closest point of triangle (a, b, c) to p and its squared distance, exact in every
/// Voronoi region (vertices, edges, face). A zero-area triangle is the union of its edges.
struct TrianglePoint {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  double dist_sq = 0.0;
};
TrianglePoint closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                        const Eigen::Vector3d& b, const Eigen::Vector3d& c);

/// Share of cloud points that coincide (within 1e-9 of the cloud's diagonal) with a
/// vertex referenced by a face of `mesh`.
/// Returns 0 for an empty cloud. Throws Error(kInvalidArgument) on an out-of-range index.
double points_used_fraction(const TriangleMesh& mesh, const PointCloud& cloud);

}  // namespace tessera
