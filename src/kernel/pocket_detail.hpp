#pragma once
// Private: finding the pockets of the outside region {f ≥ 0} that reach the exterior only
// through narrow mouths (holes in the scan), on a dense lattice. See docs/kernel.md
// "Handles from the scan's holes".

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace tessera::detail {

struct PocketLabels {
  std::array<int, 3> dims{0, 0, 0};  ///< lattice points per axis (x fastest)
  /// 1 where a lattice point with f ≥ 0 belongs to a pocket (to be made inside), else 0;
  /// empty when nothing was found.
  std::vector<std::uint8_t> pocket;
  std::size_t pocket_points = 0;
  std::size_t pocket_cores = 0;  ///< components of the deep part not reaching the grid boundary
};

/// inside[i] != 0 marks lattice point i (x fastest) with f < 0. The deep outside ("core") is
/// every f ≥ 0 point at Euclidean distance ≥ radius_cells (lattice units) from every inside
/// point, plus the lattice boundary. Core components that contain no boundary point are
/// pockets; every f ≥ 0 point is then given to the nearest core (breadth-first, 6-connected,
/// all cores at once, ties to the earlier-queued core point), so a mouth is split halfway
/// between the pocket's core and the exterior's. Deterministic; serial.
/// Morphological closing of the inside by a ball of radius_cells (lattice units): returns 1 at
/// the f ≥ 0 points the ball cannot reach from the outside (gaps and tunnels narrower than
/// 2·radius), empty when there are none; `filled` counts them. Deterministic; serial.
std::vector<std::uint8_t> close_inside(const std::array<int, 3>& dims, const std::vector<std::uint8_t>& inside, double radius_cells,
                                       std::size_t& filled);

PocketLabels find_pockets(const std::array<int, 3>& dims, const std::vector<std::uint8_t>& inside, double radius_cells);

}  // namespace tessera::detail
