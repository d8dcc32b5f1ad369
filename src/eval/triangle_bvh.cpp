// Triangle BVH for exact closest-point queries. Build: median split of centroids along the
// widest axis of their bounds, leaves of at most kLeafSize triangles. Because the split is
// always at count/2, the size of every subtree is known in advance, so both halves can be
// built in parallel into fixed node slots (pre-order, left child right after its parent).

#include "triangle_bvh.hpp"

#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <map>

#include "core/parallel.hpp"
#include "eval/closest_point_detail.hpp"

namespace tessera::detail {
namespace {

constexpr std::uint32_t kLeafSize = 4;
constexpr std::uint32_t kParallelBuildMin = 1 << 14;

inline double box_dist_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  double d = 0.0;
  for (int k = 0; k < 3; ++k) {
    const double e = std::max(std::max(lo[k] - p[k], p[k] - hi[k]), 0.0);
    d += e * e;
  }
  return d;
}

// nodes(n) = 1 for a leaf, else 1 + nodes(n/2) + nodes(n − n/2); memoised for the few
// distinct sizes that occur (at most two per depth).
std::uint32_t count_nodes(std::uint32_t n, std::map<std::uint32_t, std::uint32_t>& memo) {
  if (n <= kLeafSize) return 1;
  if (auto it = memo.find(n); it != memo.end()) return it->second;
  const std::uint32_t r = 1 + count_nodes(n / 2, memo) + count_nodes(n - n / 2, memo);
  memo.emplace(n, r);
  return r;
}

}  // namespace

TriangleBvh::TriangleBvh(const TriangleMesh& mesh, const std::vector<std::uint32_t>& faces, int threads) {
  const auto n = static_cast<std::uint32_t>(faces.size());
  std::vector<Prim> source(n);
  std::vector<BuildItem> items(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    const Triangle& t = mesh.triangles[faces[i]];
    source[i] = {mesh.vertices.col(t[0]), mesh.vertices.col(t[1]), mesh.vertices.col(t[2]), faces[i]};
    items[i] = {(source[i].a + source[i].b + source[i].c) / 3.0, i};
  }
  if (n == 0) return;
  std::map<std::uint32_t, std::uint32_t> memo;
  nodes_.resize(count_nodes(n, memo));
  prims_.resize(n);
  // The memo now holds nodes(size) for every inner-node size in the tree; read-only below.
  with_threads(threads, [&] { build(0, 0, n, items, source, memo); });
}

void TriangleBvh::build(std::uint32_t node, std::uint32_t begin, std::uint32_t end,
                        std::vector<BuildItem>& items, const std::vector<Prim>& source,
                        const std::map<std::uint32_t, std::uint32_t>& subtree_nodes) {
  Node& nd = nodes_[node];
  const std::uint32_t count = end - begin;
  if (count <= kLeafSize) {
    nd.first = begin;
    nd.count = count;
    nd.lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
    nd.hi = -nd.lo;
    for (std::uint32_t i = begin; i < end; ++i) {
      const Prim& p = source[items[i].index];
      prims_[i] = p;
      nd.lo = nd.lo.cwiseMin(p.a).cwiseMin(p.b).cwiseMin(p.c);
      nd.hi = nd.hi.cwiseMax(p.a).cwiseMax(p.b).cwiseMax(p.c);
    }
    return;
  }
  // Split axis: the widest extent of the centroids (the items are contiguous here, so
  // this pass is sequential in memory).
  Eigen::Vector3d clo = items[begin].centroid, chi = clo;
  for (std::uint32_t i = begin + 1; i < end; ++i) {
    clo = clo.cwiseMin(items[i].centroid);
    chi = chi.cwiseMax(items[i].centroid);
  }
  int axis = 0;
  (chi - clo).maxCoeff(&axis);
  const std::uint32_t mid = begin + count / 2;
  // Ties broken by index so the partition is a function of the input alone.
  std::nth_element(items.begin() + begin, items.begin() + mid, items.begin() + end,
                   [axis](const BuildItem& x, const BuildItem& y) {
                     const double cx = x.centroid[axis], cy = y.centroid[axis];
                     return cx != cy ? cx < cy : x.index < y.index;
                   });
  const std::uint32_t left = node + 1;
  const std::uint32_t left_count = mid - begin;
  const std::uint32_t right = left + (left_count <= kLeafSize ? 1 : subtree_nodes.at(left_count));
  nd.first = right;
  nd.count = 0;
  if (count >= kParallelBuildMin) {
    tbb::parallel_invoke([&] { build(left, begin, mid, items, source, subtree_nodes); },
                         [&] { build(right, mid, end, items, source, subtree_nodes); });
  } else {
    build(left, begin, mid, items, source, subtree_nodes);
    build(right, mid, end, items, source, subtree_nodes);
  }
  // Boxes bottom-up: the union of the children's.
  nd.lo = nodes_[left].lo.cwiseMin(nodes_[right].lo);
  nd.hi = nodes_[left].hi.cwiseMax(nodes_[right].hi);
}

BvhHit TriangleBvh::closest(const Eigen::Vector3d& p) const {
  BvhHit best;
  if (nodes_.empty()) return best;
  // Pending nodes with their box distance, so each box is measured once.
  struct Pending {
    std::uint32_t node;
    double dist_sq;
  };
  Pending stack[64];
  int top = 0;
  stack[top++] = {0, box_dist_sq(p, nodes_[0].lo, nodes_[0].hi)};
  while (top > 0) {
    const Pending cur = stack[--top];
    if (cur.dist_sq >= best.dist_sq) continue;
    const Node& nd = nodes_[cur.node];
    if (nd.count > 0) {
      for (std::uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
        const Prim& t = prims_[i];
        const TrianglePoint c = closest_point_on_triangle_inline(p, t.a, t.b, t.c);
        if (c.dist_sq < best.dist_sq) {
          best.dist_sq = c.dist_sq;
          best.face = t.face;
          best.point = c.point;
        }
      }
      continue;
    }
    // Visit the nearer child first (pushed last); the farther one is skipped when popped
    // if the best distance has shrunk below its box distance by then.
    const std::uint32_t left = cur.node + 1, right = nd.first;
    const Pending l{left, box_dist_sq(p, nodes_[left].lo, nodes_[left].hi)};
    const Pending r{right, box_dist_sq(p, nodes_[right].lo, nodes_[right].hi)};
    const Pending& near = l.dist_sq <= r.dist_sq ? l : r;
    const Pending& far = l.dist_sq <= r.dist_sq ? r : l;
    if (far.dist_sq < best.dist_sq) stack[top++] = far;
    if (near.dist_sq < best.dist_sq) stack[top++] = near;
  }
  return best;
}

}  // namespace tessera::detail
