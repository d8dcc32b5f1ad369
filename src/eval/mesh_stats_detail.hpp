#pragma once
// Private: mesh_stats with its fast path switchable, so tests can check it against the
// general path (design in mesh_stats.cpp).

#include "tessera/eval/mesh_stats.hpp"

namespace tessera::detail {

/// mesh_stats(); allow_fast_path = false always takes the general half-edge path.
MeshStats mesh_stats_impl(const TriangleMesh& mesh, const MeshStatsOptions& options, bool allow_fast_path);

}  // namespace tessera::detail
