#pragma once
// Private: a bounding-volume hierarchy over triangles for exact closest-point queries
// (surface distances). Median split on centroids along the widest axis; the node layout
// depends only on the input, so results never depend on the thread count.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <map>
#include <vector>

#include "tessera/core/triangle_mesh.hpp"

namespace tessera::detail {

struct BvhHit {
  double dist_sq = std::numeric_limits<double>::infinity();
  std::uint32_t face = std::numeric_limits<std::uint32_t>::max();  ///< index into the mesh's triangles
  Eigen::Vector3d point = Eigen::Vector3d::Zero();                 ///< closest point on that face
};

class TriangleBvh {
 public:
  /// Indexes the faces listed in `faces` (indices into mesh.triangles; the caller drops
  /// degenerate ones). Copies the triangle corners. `threads` as everywhere (0 = all).
  TriangleBvh(const TriangleMesh& mesh, const std::vector<std::uint32_t>& faces, int threads = 0);

  std::size_t size() const noexcept { return prims_.size(); }

  /// The closest point of the indexed surface to `p`. Thread-safe (const). Ties between
  /// faces at the same distance go to the one met first in the fixed traversal order.
  BvhHit closest(const Eigen::Vector3d& p) const;

 private:
  struct Node {
    Eigen::Vector3d lo, hi;   // bounding box
    std::uint32_t first = 0;  // leaf: first primitive; inner: index of the right child
    std::uint32_t count = 0;  // leaf: number of primitives; inner: 0 (left child = this + 1)
  };
  struct Prim {
    Eigen::Vector3d a, b, c;
    std::uint32_t face = 0;
  };
  struct BuildItem {
    Eigen::Vector3d centroid;
    std::uint32_t index = 0;  // into the build's source primitives
  };
  void build(std::uint32_t node, std::uint32_t begin, std::uint32_t end, std::vector<BuildItem>& items,
             const std::vector<Prim>& source, const std::map<std::uint32_t, std::uint32_t>& subtree_nodes);

  std::vector<Node> nodes_;
  std::vector<Prim> prims_;
};

}  // namespace tessera::detail
