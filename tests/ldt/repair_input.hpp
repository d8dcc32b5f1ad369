#pragma once
// Test fixture shared by the repair tests: what repair_mesh reads, built by hand.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "ldt/repair.hpp"

namespace tessera::detail {

struct RepairInput {
  CandidateGraph graph;
  std::vector<FanTriangle> candidates;
  Eigen::Matrix3Xd positions, normals;
  std::vector<std::uint8_t> open_cell;
};

}  // namespace tessera::detail
