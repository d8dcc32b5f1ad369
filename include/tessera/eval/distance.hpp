#pragma once
// Two-sided surface distances between a mesh and a reference mesh, from area-uniform
// samples (fixed seed) with exact point–triangle distances, and the share of input points
// that are mesh vertices.

#include <cstddef>
#include <cstdint>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

struct DistanceOptions {
  std::size_t samples = 200000;  ///< area-uniform samples on each surface
  std::uint64_t seed = 1;
  int threads = 0;
};

struct DistanceStats {
  double hausdorff = 0.0;  ///< max of the two one-sided maxima
  double mean = 0.0;       ///< mean of both sides' sample distances
  double rms = 0.0;
  double chamfer = 0.0;    ///< mean(mesh→ref) + mean(ref→mesh)
  double mesh_to_ref_max = 0.0;
  double ref_to_mesh_max = 0.0;
  double reference_diagonal = 0.0;  ///< bounding-box diagonal of the reference
  double hausdorff_relative = 0.0;  ///< hausdorff / reference_diagonal
  double mean_relative = 0.0;
  double rms_relative = 0.0;
  double chamfer_relative = 0.0;
  /// Mean |n_mesh · n_ref| at the closest points (1 = normals agree up to sign).
  double normal_consistency = 0.0;
};

/// Throws Error(kInvalidArgument) when either mesh has no faces of positive area.
DistanceStats surface_distance(const TriangleMesh& mesh, const TriangleMesh& reference,
                               const DistanceOptions& options = {});

/// Share of cloud points that coincide (within 1e-9 of the cloud's diagonal) with a
/// vertex referenced by a face of `mesh`.
double points_used_fraction(const TriangleMesh& mesh, const PointCloud& cloud);

}  // namespace tessera
