#pragma once
// Private: the optional scale-space pass of reconstruct_ldt (LdtOptions::smoothing_iterations).

#include <Eigen/Core>

#include "tessera/ldt/ldt.hpp"

namespace tessera::detail {

/// Scale-space pass: a few iterations of projecting every point onto the PCA plane of its
/// k nearest neighbours (neighbours fixed from the input, double-buffered, so the result does
/// not depend on the schedule). Thick, noisy layers of overlapping scans collapse onto one
/// sheet; reconstruct_ldt builds the connectivity there and keeps the original positions.
Eigen::Matrix3Xd smooth_positions(const Eigen::Matrix3Xd& input, const LdtOptions& options);

}  // namespace tessera::detail
