#pragma once
// PointCloud: struct-of-arrays positions (3 × n), optional normals (3 × n or empty),
// optional named per-point attributes (each of length n).

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <span>

#include "tessera/core/attributes.hpp"

namespace tessera {

struct PointCloud {
  Eigen::Matrix3Xd positions;  ///< 3 × n, one column per point
  Eigen::Matrix3Xd normals;    ///< 3 × n (unit length) or 3 × 0 when absent
  Attributes attributes;       ///< each vector has n entries

  std::size_t size() const noexcept { return static_cast<std::size_t>(positions.cols()); }
  bool empty() const noexcept { return positions.cols() == 0; }
  bool has_normals() const noexcept { return normals.cols() == positions.cols() && normals.cols() > 0; }
};

/// Throws Error(kInvalidArgument) when shapes disagree (normals or an attribute of the
/// wrong length) or a coordinate is NaN/Inf. `what` names the caller in the message.
void validate(const PointCloud& cloud, const char* what = "point cloud");

/// The points ids[0], ids[1], … of `cloud` — positions, normals and every attribute — in that
/// order (a permutation reorders the cloud, a subset selects from it). Throws
/// Error(kInvalidArgument) for an id ≥ cloud.size().
PointCloud select_points(const PointCloud& cloud, std::span<const std::uint32_t> ids);

}  // namespace tessera
