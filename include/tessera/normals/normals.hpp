#pragma once
// Normals (DESIGN.md §1; dissertation ch. 4 steps 1–2): PCA estimation from the k nearest
// neighbours and Hoppe's minimum-spanning-tree orientation.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"

namespace tessera {

enum class NormalStatus : std::uint8_t {
  kOk = 0,
  kCoincident,  ///< all neighbours coincide with the point: normal arbitrary (+z), confidence 0
  kCollinear,   ///< neighbours (nearly) on a line: normal arbitrary ⟂ line, confidence 0
};

struct NormalOptions {
  std::size_t k = 15;  ///< neighbours per point including the point itself? No: k others, ≥ 2
  int threads = 0;     ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress;
};

struct NormalResult {
  Eigen::Matrix3Xd normals;          ///< 3 × n, unit length, never NaN (unoriented)
  std::vector<double> confidence;    ///< 1 − 3·λ_min / (λ0 + λ1 + λ2), in [0, 1]
  std::vector<NormalStatus> status;  ///< per point
  std::size_t flagged = 0;           ///< points whose status is not kOk
};

/// PCA normals. Throws Error(kInvalidArgument) for k < 2 or a cloud of < 3 points.
NormalResult estimate_normals(const PointCloud& cloud, const NormalOptions& options = {});

struct OrientOptions {
  std::size_t k = 15;  ///< kNN graph degree before symmetrisation
  int threads = 0;
  ProgressCallback progress;
};

struct OrientResult {
  Eigen::Matrix3Xd normals;             ///< 3 × n, consistently oriented per component
  std::vector<std::uint32_t> component; ///< component id per point (0 = largest)
  std::size_t components = 0;
  std::size_t flipped = 0;              ///< normals flipped relative to the input
  /// false when some component admits no consistent orientation (e.g. a Möbius strip):
  /// the normals are still the MST propagation, but a user must know.
  bool orientable = true;
  std::size_t inconsistent_edges = 0;   ///< graph edges whose normals disagree after orientation
};

/// Orients `cloud.normals` (which must be present). Closed components point outward.
OrientResult orient_normals(const PointCloud& cloud, const OrientOptions& options = {});

}  // namespace tessera
