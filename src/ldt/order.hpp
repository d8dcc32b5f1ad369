#pragma once
// Private: LDT solves on samples in spatial (Morton) order; this maps a result back.

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <span>

#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera::detail {

/// `r` computed on the samples order[0], order[1], … of the input, re-expressed in input ids:
/// status, representatives, triangles, vertices and vertex attributes. Runs in the calling
/// oneTBB arena (wrap it in detail::with_threads); the result does not depend on it.
LdtResult to_input_order(LdtResult&& r, std::span<const std::uint32_t> order);

/// reconstruct_ldt(cloud, options, reuse), and when `consumable` (the graph reuse.graph points
/// to) is given, that graph is freed as soon as LDT no longer needs it: the pipeline's peak
/// memory would otherwise hold the kNN graph and every later stage at once.
LdtResult reconstruct_ldt_consuming(const PointCloud& cloud, const LdtOptions& options, const LdtNeighborhoods& reuse,
                                    KnnGraph* consumable);

/// The same, and with `index` (what reuse.index points to) and `normals` (cloud.normals
/// itself) also freeing the index after step 2 and taking the normals over, where the cloud
/// is already in spatial order (the pipeline's case). Results identical.
LdtResult reconstruct_ldt_consuming(const PointCloud& cloud, const LdtOptions& options, const LdtNeighborhoods& reuse,
                                    KnnGraph* consumable, std::optional<KnnIndex>* index, Eigen::Matrix3Xd* normals);

}  // namespace tessera::detail
