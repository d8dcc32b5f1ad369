// Mesh topology and triangle quality (DESIGN.md §4). Two paths give the same numbers:
// - Fast path (topology_clean), taken when every edge has one face, or two that traverse it
//   in opposite directions (what the reconstructions produce): per-vertex corner lists
//   (CSR, filled in parallel), and each vertex's link w → u of its faces (v, w, u) read in
//   parallel: fans are link components, boundary edges pair at the ends of link paths,
//   edges are counted at their lower endpoint; components by a lock-free union–find.
// - General path (topology_general), any face soup: half-edges bucketed (CSR) by their lower
//   vertex and sorted inside each bucket, so edges come out of one linear scan with no hash
//   map of vertex pairs. The same scan joins the corners of faces that share an edge
//   (union–find), which gives the fans at every vertex; boundary loops pair one-face edges
//   within fans; components are vertex-connected.
// Angles are computed per face in parallel; the 1st percentile by a histogram and a
// selection inside one bin.

#include "tessera/eval/mesh_stats.hpp"

#include <tbb/blocked_range.h>
#include <tbb/combinable.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <bit>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <numbers>
#include <span>
#include <string>

#include "core/parallel.hpp"
#include "eval/mesh_stats_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
// A face whose doubled area is below this fraction of its longest squared edge has a
// smallest angle under ~1e-14 rad: treated as zero area (collinear in floating point).
constexpr double kZeroAreaRelative = 1e-14;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// Half-edge record in the bucket of its lower endpoint.
constexpr std::uint32_t kForwardBit = 1u << 31;  // set in `h` when the half-edge runs lower → upper
struct HalfEdge {
  VertexIndex hi;   // upper endpoint
  std::uint32_t h;  // 3·face + corner, | kForwardBit
  VertexIndex opp;  // the face's third vertex
};

enum FaceStatus : std::uint8_t { kGood = 0, kRepeatedIndex = 1, kZeroArea = 2 };

// Union–find whose root is always the smallest index of its set, so roots (and hence
// component labels) do not depend on the order of unions.
class MinRootUnionFind {
 public:
  explicit MinRootUnionFind(std::size_t n) : parent_(n) {
    for (std::size_t i = 0; i < n; ++i) parent_[i] = static_cast<std::uint32_t>(i);
  }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];  // path halving
      x = parent_[x];
    }
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a < b)
      parent_[b] = a;
    else if (b < a)
      parent_[a] = b;
  }

 private:
  std::vector<std::uint32_t> parent_;
};

/// Lock-free union–find for threads: a root is only ever linked below a smaller root, so the
/// root of every set is its smallest element and the partition does not depend on the order
/// in which threads unite (parents only decrease, so no cycle can form).
class ConcurrentMinUnionFind {
 public:
  explicit ConcurrentMinUnionFind(std::size_t n) : parent_(n) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 16), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) parent_[i] = static_cast<std::uint32_t>(i);
    });
  }
  std::uint32_t find(std::uint32_t x) {
    while (true) {
      std::uint32_t p = ref(x).load(std::memory_order_relaxed);
      if (p == x) return x;
      const std::uint32_t g = ref(p).load(std::memory_order_relaxed);
      if (g != p) ref(x).compare_exchange_weak(p, g, std::memory_order_relaxed);  // path halving
      x = g;
    }
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    while (true) {
      a = find(a);
      b = find(b);
      if (a == b) return;
      if (a < b) std::swap(a, b);
      std::uint32_t expected = a;  // link root a below the smaller root b, if a is still a root
      if (ref(a).compare_exchange_strong(expected, b, std::memory_order_relaxed)) return;
    }
  }

 private:
  std::atomic_ref<std::uint32_t> ref(std::uint32_t i) { return std::atomic_ref<std::uint32_t>(parent_[i]); }
  std::vector<std::uint32_t> parent_;
};

long floor_div2(long x) {
  return x >= 0 ? x / 2 : -((-x + 1) / 2);
}

/// General topology (any face soup): half-edges bucketed by lower endpoint. Fills every
/// topological field of `stats`.
void topology_general(const TriangleMesh& mesh, std::span<const std::uint8_t> status, const MeshStatsOptions& options,
                      MeshStats& stats) {
  const std::size_t nv = mesh.num_vertices();
  const std::size_t nf = mesh.num_triangles();
  // Topology runs on vertex ids renumbered by first use in the face list: reconstructions
  // list faces in spatial order but keep the input's vertex order, often shuffled, and the
  // edge scan below then jumped across the corner arrays at every vertex. Every count is
  // independent of the numbering; the component tie-break keeps the original ids.
  std::vector<std::uint32_t> old_id(nv);
  std::vector<Triangle> tris(nf);
  {
    std::vector<std::uint32_t> new_id(nv, kNone);
    std::uint32_t next = 0;
    for (std::size_t f = 0; f < nf; ++f) {
      for (int k = 0; k < 3; ++k) {
        const VertexIndex v = mesh.triangles[f][k];
        if (new_id[v] == kNone) {
          new_id[v] = next;
          old_id[next++] = v;
        }
        tris[f][k] = new_id[v];
      }
    }
    for (std::size_t v = 0; v < nv; ++v) {
      if (new_id[v] == kNone) old_id[next++] = static_cast<std::uint32_t>(v);
    }
  }

  std::vector<std::uint8_t> referenced(nv, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    for (VertexIndex v : tris[f]) referenced[v] = 1;
    if (status[f] != kGood) ++stats.degenerate_faces;
  }
  stats.isolated_vertices = static_cast<std::size_t>(std::count(referenced.begin(), referenced.end(), 0));

  // Faces that take part in topology: three distinct indices.
  auto is_topo = [&](std::size_t f) { return status[f] != kRepeatedIndex; };

  std::vector<std::uint8_t> in_topology(nv, 0);  // referenced by a face with distinct indices
  for (std::size_t f = 0; f < nf; ++f) {
    if (is_topo(f)) {
      for (VertexIndex v : tris[f]) in_topology[v] = 1;
    }
  }

  // ---- half-edges bucketed by lower endpoint, sorted by (upper endpoint, half-edge) ----
  // Half-edge h = 3f + k runs from tris[f][k] to tris[f][k+1]. Each record carries what the
  // edge scan needs (direction, third vertex) so the scan never goes back to `tris`.
  std::vector<std::uint32_t> he_offset(nv + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    if (!is_topo(f)) continue;
    const Triangle& t = tris[f];
    for (int k = 0; k < 3; ++k) ++he_offset[std::min(t[k], t[(k + 1) % 3]) + 1];
  }
  for (std::size_t v = 0; v < nv; ++v) he_offset[v + 1] += he_offset[v];
  std::vector<HalfEdge> he(he_offset[nv]);
  {
    std::vector<std::uint32_t> cursor(he_offset.begin(), he_offset.end() - 1);
    for (std::size_t f = 0; f < nf; ++f) {
      if (!is_topo(f)) continue;
      const Triangle& t = tris[f];
      for (std::uint32_t k = 0; k < 3; ++k) {
        const VertexIndex u = t[k], w = t[(k + 1) % 3];
        const auto h = static_cast<std::uint32_t>(3 * f + k);
        he[cursor[std::min(u, w)]++] = {std::max(u, w), u < w ? h | kForwardBit : h, t[(k + 2) % 3]};
      }
    }
  }
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 1024), [&](const auto& range) {
      for (std::size_t v = range.begin(); v != range.end(); ++v) {
        std::sort(he.begin() + he_offset[v], he.begin() + he_offset[v + 1],
                  [](const HalfEdge& x, const HalfEdge& y) {
                    return x.hi != y.hi ? x.hi < y.hi : (x.h & ~kForwardBit) < (y.h & ~kForwardBit);
                  });
      }
    });
  });

  // ---- edges: one linear scan over runs of equal (lower, upper) ----
  // twin[h] = the other half-edge of a two-face edge, with kForwardBit set when both faces
  // run along the edge in the same direction; kNone for other edges.
  std::vector<std::uint32_t> twin(3 * nf, kNone);
  std::vector<std::uint32_t> edge_first_face;  // a face of each edge (for its component)
  std::vector<std::uint8_t> duplicate(nf, 0);
  std::vector<std::pair<VertexIndex, std::uint32_t>> third;  // (third vertex, face) of a run
  std::vector<std::uint32_t> boundary_he;                    // the half-edge of each one-face edge
  bool consistent = true;
  // Corner c = 3f + k is face f at vertex tris[f][k]. Corners of faces that share an edge
  // are joined at both endpoints, so the groups at a vertex are its fans.
  MinRootUnionFind corner_sets(3 * nf);
  auto corner_at_start = [](std::uint32_t h) { return h; };
  auto corner_at_end = [](std::uint32_t h) { return h - h % 3 + (h % 3 + 1) % 3; };
  for (std::size_t lo = 0; lo < nv; ++lo) {
    const std::size_t end = he_offset[lo + 1];
    for (std::size_t i = he_offset[lo]; i < end;) {
      const VertexIndex hi = he[i].hi;
      std::size_t j = i + 1;
      while (j < end && he[j].hi == hi) ++j;
      const std::size_t count = j - i;
      edge_first_face.push_back((he[i].h & ~kForwardBit) / 3);
      std::size_t forward = 0;
      for (std::size_t r = i; r < j; ++r) forward += (he[r].h & kForwardBit) ? 1 : 0;
      // A directed edge used by two faces breaks consistency (with three or more faces on
      // an edge this always happens).
      if (forward > 1 || count - forward > 1) consistent = false;
      for (std::size_t r = i + 1; r < j; ++r) {
        const std::uint32_t h0 = he[i].h & ~kForwardBit, h1 = he[r].h & ~kForwardBit;
        const bool f0 = (he[i].h & kForwardBit) != 0, f1 = (he[r].h & kForwardBit) != 0;
        // The corner at `lo` is the start of a forward half-edge, the end of a backward one.
        corner_sets.unite(f0 ? corner_at_start(h0) : corner_at_end(h0),
                          f1 ? corner_at_start(h1) : corner_at_end(h1));
        corner_sets.unite(f0 ? corner_at_end(h0) : corner_at_start(h0),
                          f1 ? corner_at_end(h1) : corner_at_start(h1));
      }
      if (count == 1) {
        boundary_he.push_back(he[i].h & ~kForwardBit);
      } else if (count == 2) {
        const std::uint32_t h0 = he[i].h & ~kForwardBit, h1 = he[i + 1].h & ~kForwardBit;
        const std::uint32_t same = ((he[i].h ^ he[i + 1].h) & kForwardBit) ? 0 : kForwardBit;
        twin[h0] = h1 | same;
        twin[h1] = h0 | same;
        // Faces with the same vertex set share every edge, so they meet in a run with the
        // same third vertex; the later one (higher index) is the duplicate.
        if (he[i].opp == he[i + 1].opp) duplicate[std::max(h0, h1) / 3] = 1;
      } else {
        ++stats.nonmanifold_edges;
        third.clear();
        for (std::size_t r = i; r < j; ++r) third.emplace_back(he[r].opp, (he[r].h & ~kForwardBit) / 3);
        std::sort(third.begin(), third.end());
        for (std::size_t r = 1; r < third.size(); ++r) {
          if (third[r].first == third[r - 1].first) duplicate[third[r].second] = 1;
        }
      }
      i = j;
    }
  }
  stats.edges = edge_first_face.size();
  stats.boundary_edges = boundary_he.size();
  stats.duplicate_faces = static_cast<std::size_t>(std::count(duplicate.begin(), duplicate.end(), 1));
  stats.consistently_oriented = consistent;
  he = {};

  // ---- components: faces connected through shared vertices ----
  MinRootUnionFind vertex_sets(nv);
  for (std::size_t f = 0; f < nf; ++f) {
    if (!is_topo(f)) continue;
    vertex_sets.unite(tris[f][0], tris[f][1]);
    vertex_sets.unite(tris[f][0], tris[f][2]);
  }

  // ---- fans: corner groups per vertex; more than one is a pinch ----
  {
    std::vector<std::uint32_t> fans(nv, 0);
    for (std::size_t f = 0; f < nf; ++f) {
      if (!is_topo(f)) continue;
      for (std::uint32_t k = 0; k < 3; ++k) {
        const auto c = static_cast<std::uint32_t>(3 * f + k);
        if (corner_sets.find(c) == c) ++fans[tris[f][k]];
      }
    }
    stats.nonmanifold_vertices = static_cast<std::size_t>(
        std::count_if(fans.begin(), fans.end(), [](std::uint32_t n) { return n > 1; }));
  }
  stats.manifold = stats.nonmanifold_edges == 0 && stats.nonmanifold_vertices == 0;

  // ---- boundary loops: pair the one-face edges within each fan, then follow the pairs ----
  // At a manifold vertex the fan has exactly two boundary edges; at a pinch each fan pairs
  // its own, and leftovers (next to non-manifold edges) pair in edge order or stay open.
  MinRootUnionFind loop_sets(boundary_he.size());
  {
    std::vector<std::pair<std::uint32_t, std::uint32_t>> ends;  // (fan = corner root, boundary edge)
    ends.reserve(2 * boundary_he.size());
    for (std::size_t b = 0; b < boundary_he.size(); ++b) {
      const std::uint32_t h = boundary_he[b];
      ends.emplace_back(corner_sets.find(corner_at_start(h)), static_cast<std::uint32_t>(b));
      ends.emplace_back(corner_sets.find(corner_at_end(h)), static_cast<std::uint32_t>(b));
    }
    std::sort(ends.begin(), ends.end());
    for (std::size_t e = 0; e + 1 < ends.size();) {
      if (ends[e].first == ends[e + 1].first) {
        loop_sets.unite(ends[e].second, ends[e + 1].second);
        e += 2;
      } else {
        ++e;
      }
    }
  }

  // ---- per-component accumulation ----
  // Component label = root vertex (the smallest vertex of the component).
  std::vector<std::uint32_t> comp_of_root(nv, kNone);
  struct Acc {
    std::uint32_t root = 0;
    std::uint32_t lowest_input_vertex = kNone;  // for the report order
    std::size_t vertices = 0, edges = 0, faces = 0, loops = 0;
    bool orientable = true;
  };
  std::vector<Acc> acc;
  auto comp_of_face = [&](std::size_t f) {
    const std::uint32_t r = vertex_sets.find(tris[f][0]);
    if (comp_of_root[r] == kNone) {
      comp_of_root[r] = static_cast<std::uint32_t>(acc.size());
      acc.push_back({.root = r});
    }
    return comp_of_root[r];
  };
  for (std::size_t f = 0; f < nf; ++f) {
    if (is_topo(f)) ++acc[comp_of_face(f)].faces;
  }
  for (std::uint32_t f : edge_first_face) ++acc[comp_of_face(f)].edges;
  for (std::size_t v = 0; v < nv; ++v) {
    if (!in_topology[v]) continue;
    Acc& a = acc[comp_of_root[vertex_sets.find(static_cast<std::uint32_t>(v))]];
    ++a.vertices;
    a.lowest_input_vertex = std::min(a.lowest_input_vertex, old_id[v]);
  }
  for (std::size_t b = 0; b < boundary_he.size(); ++b) {
    if (loop_sets.find(static_cast<std::uint32_t>(b)) == b) ++acc[comp_of_face(boundary_he[b] / 3)].loops;
  }

  // ---- orientability: propagate a flip bit across two-face edges (breadth first) ----
  {
    std::vector<std::int8_t> flip(nf, -1);
    std::vector<std::uint32_t> queue;
    for (std::size_t seed = 0; seed < nf; ++seed) {
      if (!is_topo(seed) || flip[seed] >= 0) continue;
      flip[seed] = 0;
      queue.assign(1, static_cast<std::uint32_t>(seed));
      bool ok = true;
      for (std::size_t q = 0; q < queue.size(); ++q) {
        const std::uint32_t f = queue[q];
        for (std::uint32_t k = 0; k < 3; ++k) {
          const std::uint32_t t = twin[3 * f + k];
          if (t == kNone) continue;
          const std::uint32_t g = t & ~kForwardBit;
          // Two faces agree when they run along their shared edge in opposite directions.
          const bool same_direction = (t & kForwardBit) != 0;
          const std::int8_t want = static_cast<std::int8_t>(flip[f] ^ (same_direction ? 1 : 0));
          if (flip[g / 3] < 0) {
            flip[g / 3] = want;
            queue.push_back(g / 3);
          } else if (flip[g / 3] != want) {
            ok = false;
          }
        }
      }
      if (!ok) acc[comp_of_face(seed)].orientable = false;
    }
  }

  // ---- components in report order: descending faces, ties by lowest vertex ----
  std::sort(acc.begin(), acc.end(), [](const Acc& a, const Acc& b) {
    return a.faces != b.faces ? a.faces > b.faces : a.lowest_input_vertex < b.lowest_input_vertex;
  });
  stats.components = acc.size();
  stats.orientable = true;
  for (const Acc& a : acc) {
    ComponentStats c;
    c.vertices = a.vertices;
    c.edges = a.edges;
    c.faces = a.faces;
    c.euler_characteristic =
        static_cast<long>(a.vertices) - static_cast<long>(a.edges) + static_cast<long>(a.faces);
    c.boundary_loops = a.loops;
    c.genus = floor_div2(2 - c.euler_characteristic - static_cast<long>(a.loops));
    c.orientable = a.orientable;
    stats.euler_characteristic += c.euler_characteristic;
    stats.genus += c.genus;
    stats.boundary_loops += c.boundary_loops;
    stats.orientable = stats.orientable && c.orientable;
    stats.per_component.push_back(c);
  }

}

/// Fast path for the common case, a mesh that is manifold along its edges and consistently
/// oriented: every face has three distinct indices, and at every vertex no two faces leave it
/// along the same edge nor enter it along the same edge. Then an edge has one face or two
/// that traverse it in opposite directions, the faces at a vertex form paths and cycles in
/// its link (w → u for each face (v, w, u)), and every count is a property of one vertex:
/// fans are link components, a fan that is a path pairs the two boundary edges at its ends
/// (the only pairing the general rule can make), every component is orientable (no flip
/// ever propagates). Vertex → corner lists are built and read in parallel; no count depends
/// on the order within a list. Returns false, with `stats` untouched, when the mesh does not
/// qualify (the general path then runs); the two paths give the same numbers.
/// Vertex ids renumbered by first use, as in the general path: the faces come in spatial
/// order, so a vertex's faces are then close together in memory. The same serial pass counts
/// the faces at each vertex. It runs while the angle pass runs on the other threads.
/// The same pass then lists the corners at each vertex (a second serial pass, while the angle
/// pass still runs: filling them in parallel with atomic cursors took longer than that).
struct Renumbered {
  std::vector<std::uint32_t> old_id;
  std::vector<Triangle> tris;
  std::vector<std::uint32_t> first;  ///< offsets of the corner lists: corners at new vertex v from first[v]
  std::unique_ptr<std::uint32_t[]> corners;  ///< corners 3f + k, by vertex, ascending within one
  std::uint32_t max_degree = 0;              ///< longest corner list
};

Renumbered renumber(const TriangleMesh& mesh) {
  const std::size_t nv = mesh.num_vertices();
  const std::size_t nf = mesh.num_triangles();
  Renumbered r{.old_id = std::vector<std::uint32_t>(nv), .tris = std::vector<Triangle>(nf),
               .first = std::vector<std::uint32_t>(nv + 1, 0), .corners = nullptr, .max_degree = 0};
  std::vector<std::uint32_t>& old_id = r.old_id;
  std::vector<Triangle>& tris = r.tris;
  std::vector<std::uint32_t>& first = r.first;
  {
    std::vector<std::uint32_t> new_id(nv, kNone);
    std::uint32_t next = 0;
    for (std::size_t f = 0; f < nf; ++f) {
      if (f + 16 < nf) {
        for (VertexIndex v : mesh.triangles[f + 16]) __builtin_prefetch(new_id.data() + v);
      }
      for (int k = 0; k < 3; ++k) {
        const VertexIndex v = mesh.triangles[f][k];
        if (new_id[v] == kNone) {
          new_id[v] = next;
          old_id[next++] = v;
        }
        tris[f][k] = new_id[v];
        ++first[new_id[v] + 1];
      }
    }
    for (std::size_t v = 0; v < nv; ++v) {
      if (new_id[v] == kNone) old_id[next++] = static_cast<std::uint32_t>(v);
    }
  }
  for (std::size_t v = 0; v < nv; ++v) {
    r.max_degree = std::max(r.max_degree, first[v + 1]);
    first[v + 1] += first[v];
  }
  r.corners.reset(new std::uint32_t[3 * nf]);
  std::vector<std::uint32_t> cursor(first.begin(), first.end() - 1);
  for (std::size_t f = 0; f < nf; ++f) {
    for (std::uint32_t k = 0; k < 3; ++k) r.corners[cursor[tris[f][k]]++] = static_cast<std::uint32_t>(3 * f + k);
  }
  return r;
}

bool topology_clean(const TriangleMesh& mesh, std::span<const std::uint8_t> status, Renumbered&& renumbered,
                    const MeshStatsOptions& options, MeshStats& stats) {
  const std::size_t nv = mesh.num_vertices();
  const std::size_t nf = mesh.num_triangles();
  if (std::find(status.begin(), status.end(), kRepeatedIndex) != status.end()) return false;
  const std::vector<std::uint32_t> old_id = std::move(renumbered.old_id);
  const std::vector<Triangle> tris = std::move(renumbered.tris);
  // Vertex → corner (3f + k) lists, from renumber().
  const std::vector<std::uint32_t> first = std::move(renumbered.first);
  const std::unique_ptr<std::uint32_t[]> corners = std::move(renumbered.corners);
  const std::uint32_t max_degree = renumbered.max_degree;
  constexpr std::size_t kGrain = 1 << 14;

  // ---- per vertex: link shape, edges at their lower endpoint, boundary pairs ----
  std::atomic<bool> clean{true};
  std::atomic<std::size_t> edges{0}, boundary_edges{0}, pinched{0};
  std::vector<std::uint32_t> low_edges(nv, 0), low_boundary(nv, 0);  // edges (v, x > v)
  std::vector<std::uint8_t> duplicate(nf, 0);
  const std::size_t blocks = (nv + kGrain - 1) / kGrain;
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> block_pairs(blocks);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::vector<std::uint32_t> scratch(6 * std::size_t{max_degree});
      std::vector<std::uint8_t> marks(max_degree);
      std::uint32_t* const w = scratch.data();
      std::uint32_t* const u = w + max_degree;
      std::uint32_t* const face = u + max_degree;
      std::uint32_t* const at = face + max_degree;
      std::uint32_t* const next = at + max_degree;
      std::uint32_t* const prev = next + max_degree;
      std::uint8_t* const mark = marks.data();
      std::size_t my_edges = 0, my_boundary = 0, my_pinched = 0;
      for (std::size_t v = b * kGrain, end = std::min(nv, (b + 1) * kGrain); v < end && clean.load(std::memory_order_relaxed); ++v) {
        const std::uint32_t k = first[v + 1] - first[v];
        if (k == 0) continue;
        std::fill(mark, mark + k, std::uint8_t{0});
        for (std::uint32_t j = 0; j < k; ++j) {
          const std::uint32_t c = corners[first[v] + j];
          face[j] = c / 3;
          at[j] = c % 3;
          w[j] = tris[face[j]][(at[j] + 1) % 3];
          u[j] = tris[face[j]][(at[j] + 2) % 3];
        }
        // next[j] = the face whose w is u[j]; more than one such face, or a repeated u, is a
        // directed edge used twice: not clean.
        bool ok = true;
        for (std::uint32_t j = 0; j < k; ++j) {
          // Branch-free: each of w[j], u[j] must occur once (itself).
          std::uint32_t same = 0, nx = kNone;
          const std::uint32_t wj = w[j], uj = u[j];
          for (std::uint32_t i = 0; i < k; ++i) {
            same += (w[i] == wj ? 1u : 0u) + (u[i] == uj ? 1u : 0u);
            nx = w[i] == uj ? i : nx;
          }
          ok = ok && same == 2;
          next[j] = nx;
          if (nx != kNone) mark[nx] |= 1, prev[nx] = j;  // has a predecessor
        }
        if (!ok) {
          clean.store(false, std::memory_order_relaxed);
          break;
        }
        // Fans: walk each path from its start, then the cycles that are left.
        std::uint32_t fans = 0;
        for (std::uint32_t j = 0; j < k; ++j) {
          if (mark[j] & 1) continue;
          ++fans;
          std::uint32_t last = j;
          for (std::uint32_t i = j, guard = 0; i != kNone && guard < k; i = next[i], ++guard) mark[i] |= 2, last = i;
          // Boundary edges at the ends of this path: v→w[j] (face j) and u[last]→v (face last).
          const std::uint32_t h0 = 3 * face[j] + at[j];
          const std::uint32_t h1 = 3 * face[last] + (at[last] + 2) % 3;
          block_pairs[b].emplace_back(std::min(h0, h1), std::max(h0, h1));
        }
        for (std::uint32_t j = 0; j < k; ++j) {
          if (mark[j] & 2) continue;
          ++fans;
          for (std::uint32_t i = j, guard = 0; i != kNone && !(mark[i] & 2) && guard < k; i = next[i], ++guard) mark[i] |= 2;
        }
        if (fans > 1) ++my_pinched;
        // Edges (v, x) with x > v, each counted once: x = w[j] (two faces when some face
        // has u = x, i.e. j has a predecessor), or x = u[j] with no face leaving along it.
        for (std::uint32_t j = 0; j < k; ++j) {
          if (w[j] > v) {
            ++low_edges[v];
            if (!(mark[j] & 1)) {
              ++low_boundary[v];
            } else {
              // The two faces of edge (v, w[j]): j and the face i with u[i] = w[j]. The same
              // third vertex means the same vertex set: the later face is a duplicate.
              const std::uint32_t i = prev[j];
              if (w[i] == u[j]) {
                std::atomic_ref<std::uint8_t>(duplicate[std::max(face[i], face[j])]).store(1, std::memory_order_relaxed);
              }
            }
          }
          if (u[j] > v && next[j] == kNone) ++low_edges[v], ++low_boundary[v];
        }
        my_edges += low_edges[v];
        my_boundary += low_boundary[v];
      }
      edges.fetch_add(my_edges, std::memory_order_relaxed);
      boundary_edges.fetch_add(my_boundary, std::memory_order_relaxed);
      pinched.fetch_add(my_pinched, std::memory_order_relaxed);
    });
  });
  if (!clean.load()) return false;

  // ---- boundary loops: the pairs join boundary half-edges into cycles ----
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  for (const auto& part : block_pairs) pairs.insert(pairs.end(), part.begin(), part.end());
  block_pairs = {};
  std::vector<std::uint32_t> boundary_he;
  boundary_he.reserve(2 * pairs.size());
  for (const auto& [h0, h1] : pairs) boundary_he.push_back(h0), boundary_he.push_back(h1);
  std::sort(boundary_he.begin(), boundary_he.end());
  boundary_he.erase(std::unique(boundary_he.begin(), boundary_he.end()), boundary_he.end());
  auto boundary_index = [&](std::uint32_t h) {
    return static_cast<std::uint32_t>(std::lower_bound(boundary_he.begin(), boundary_he.end(), h) - boundary_he.begin());
  };
  MinRootUnionFind loop_sets(boundary_he.size());
  for (const auto& [h0, h1] : pairs) loop_sets.unite(boundary_index(h0), boundary_index(h1));

  // ---- components: faces connected through shared vertices; root = lowest vertex ----
  std::vector<std::uint32_t> root(nv);
  detail::with_threads(options.threads, [&] {
    ConcurrentMinUnionFind vertex_sets(nv);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, kGrain), [&](const auto& range) {
      for (std::size_t f = range.begin(); f != range.end(); ++f) {
        vertex_sets.unite(tris[f][0], tris[f][1]);
        vertex_sets.unite(tris[f][0], tris[f][2]);
      }
    });
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, kGrain), [&](const auto& range) {
      for (std::size_t v = range.begin(); v != range.end(); ++v) root[v] = vertex_sets.find(static_cast<std::uint32_t>(v));
    });
  });
  struct Acc {
    std::uint32_t lowest_input_vertex = kNone;
    std::size_t vertices = 0, edges = 0, corners = 0, loops = 0;
  };
  std::vector<Acc> acc;
  std::vector<std::uint32_t> comp_of_root(nv, kNone);
  auto comp_of_vertex = [&](std::uint32_t v) -> Acc& {
    const std::uint32_t r = root[v];
    if (comp_of_root[r] == kNone) {
      comp_of_root[r] = static_cast<std::uint32_t>(acc.size());
      acc.emplace_back();
    }
    return acc[comp_of_root[r]];
  };
  std::size_t isolated = 0;
  for (std::uint32_t v = 0; v < nv; ++v) {
    const std::uint32_t k = first[v + 1] - first[v];
    if (k == 0) {
      ++isolated;
      continue;
    }
    Acc& a = comp_of_vertex(v);
    a.lowest_input_vertex = std::min(a.lowest_input_vertex, old_id[v]);
    ++a.vertices;
    a.corners += k;
    a.edges += low_edges[v];
  }
  for (std::size_t b = 0; b < boundary_he.size(); ++b) {
    if (loop_sets.find(static_cast<std::uint32_t>(b)) == b) ++comp_of_vertex(tris[boundary_he[b] / 3][0]).loops;
  }

  stats.isolated_vertices = isolated;
  stats.degenerate_faces = static_cast<std::size_t>(std::count_if(status.begin(), status.end(), [](std::uint8_t s) { return s != kGood; }));
  stats.duplicate_faces = static_cast<std::size_t>(std::count(duplicate.begin(), duplicate.end(), 1));
  stats.edges = edges.load();
  stats.boundary_edges = boundary_edges.load();
  stats.nonmanifold_edges = 0;
  stats.nonmanifold_vertices = pinched.load();
  stats.manifold = stats.nonmanifold_vertices == 0;
  stats.consistently_oriented = true;
  std::sort(acc.begin(), acc.end(), [](const Acc& a, const Acc& b) {
    const std::size_t fa = a.corners / 3, fb = b.corners / 3;
    return fa != fb ? fa > fb : a.lowest_input_vertex < b.lowest_input_vertex;
  });
  stats.components = acc.size();
  stats.orientable = true;
  for (const Acc& a : acc) {
    ComponentStats c;
    c.vertices = a.vertices;
    c.edges = a.edges;
    c.faces = a.corners / 3;
    c.euler_characteristic = static_cast<long>(c.vertices) - static_cast<long>(c.edges) + static_cast<long>(c.faces);
    c.boundary_loops = a.loops;
    c.genus = floor_div2(2 - c.euler_characteristic - static_cast<long>(a.loops));
    c.orientable = true;
    stats.euler_characteristic += c.euler_characteristic;
    stats.genus += c.genus;
    stats.boundary_loops += c.boundary_loops;
    stats.per_component.push_back(c);
  }
  return true;
}

}  // namespace

namespace detail {

MeshStats mesh_stats_impl(const TriangleMesh& mesh, const MeshStatsOptions& options, bool allow_fast_path) {
  validate(mesh, "mesh_stats");
  const std::size_t nv = mesh.num_vertices();
  const std::size_t nf = mesh.num_triangles();
  if (nf >= kForwardBit / 3 || nv >= kNone) {
    throw Error(ErrorCode::kInvalidArgument,
                "mesh_stats: " + std::to_string(nf) + " faces exceed the 32-bit half-edge index range");
  }
  const auto& pos = mesh.vertices;

  MeshStats stats;
  stats.vertices = nv;
  stats.faces = nf;

  // ---- per-face status and smallest angle (parallel, one slot per face) ----
  std::vector<std::uint8_t> status(nf);
  std::vector<double> min_angle_tan(nf, 0.0);  // tan of the face's smallest angle
  Renumbered renumbered;
  detail::with_threads(options.threads, [&] {
    tbb::parallel_invoke(
        [&] {
          if (allow_fast_path) renumbered = renumber(mesh);
        },
        [&] {
          tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const auto& range) {
            for (std::size_t f = range.begin(); f != range.end(); ++f) {
              // The vertices are often in shuffled input order: request those of a face a few
              // steps ahead so that the loads overlap.
              if (f + 16 < range.end()) {
                for (VertexIndex v : mesh.triangles[f + 16]) __builtin_prefetch(pos.data() + 3 * static_cast<std::size_t>(v));
              }
              const Triangle& t = mesh.triangles[f];
              if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) {
                status[f] = kRepeatedIndex;
                continue;
              }
              const Eigen::Vector3d a = pos.col(t[0]), b = pos.col(t[1]), c = pos.col(t[2]);
              const Eigen::Vector3d ab = b - a, bc = c - b, ca = a - c;
              const double twice_area = ab.cross(-ca).norm();
              const double ab_sq = ab.squaredNorm(), bc_sq = bc.squaredNorm(), ca_sq = ca.squaredNorm();
              if (!(twice_area > kZeroAreaRelative * std::max({ab_sq, bc_sq, ca_sq}))) {
                status[f] = kZeroArea;
                continue;
              }
              // The smallest angle is opposite the shortest edge and is at most 60°, so its
              // tangent 2A / (dot of the two edges at that corner) is positive and monotone in
              // the angle: store it and take atan only for the reported quantiles (atan2 per
              // face dominated the whole function).
              double dot;
              if (bc_sq <= ca_sq && bc_sq <= ab_sq)
                dot = ab.dot(-ca);  // corner a
              else if (ca_sq <= ab_sq)
                dot = bc.dot(-ab);  // corner b
              else
                dot = ca.dot(-bc);  // corner c
              status[f] = kGood;
              min_angle_tan[f] = twice_area / dot;
            }
          });
        });
  });

  if (!allow_fast_path || !topology_clean(mesh, status, std::move(renumbered), options, stats)) {
    topology_general(mesh, status, options, stats);
  }

  // ---- angle statistics over good faces (on tangents, which order like the angles) ----
  // Positive doubles order like their bit patterns: the 1st percentile is found by a
  // histogram of the top 16 bits (parallel, exact counts), then a selection inside its bin.
  constexpr std::size_t kBins = std::size_t{1} << 16;
  struct Partial {
    std::vector<std::uint32_t> bins = std::vector<std::uint32_t>(kBins, 0);
    std::size_t good = 0, under_10deg = 0;
    double min_tan = std::numeric_limits<double>::infinity();
  };
  const double tan_10deg = std::tan(10.0 / kRadToDeg);
  auto top_bits = [](double t) {
    // Order-preserving key of a double (the tangents are positive; negatives kept in order anyway).
    const std::uint64_t bits = std::bit_cast<std::uint64_t>(t);
    const std::uint64_t key = (bits >> 63) != 0 ? ~bits : bits | (std::uint64_t{1} << 63);
    return static_cast<std::size_t>(key >> 48);
  };
  tbb::combinable<Partial> partials;
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 1 << 14), [&](const auto& range) {
      Partial& part = partials.local();
      for (std::size_t f = range.begin(); f != range.end(); ++f) {
        if (status[f] != kGood) continue;
        const double t = min_angle_tan[f];
        ++part.good;
        part.under_10deg += t < tan_10deg ? 1 : 0;
        part.min_tan = std::min(part.min_tan, t);
        ++part.bins[top_bits(t)];
      }
    });
  });
  Partial all;
  partials.combine_each([&](const Partial& part) {
    all.good += part.good;
    all.under_10deg += part.under_10deg;
    all.min_tan = std::min(all.min_tan, part.min_tan);
    for (std::size_t b = 0; b < kBins; ++b) all.bins[b] += part.bins[b];
  });
  if (all.good > 0) {
    stats.min_angle_deg = std::atan(all.min_tan) * kRadToDeg;
    stats.share_min_angle_under_10deg = static_cast<double>(all.under_10deg) / static_cast<double>(all.good);
    std::size_t rank = static_cast<std::size_t>(0.01 * static_cast<double>(all.good - 1));
    std::size_t bin = 0;
    while (rank >= all.bins[bin]) rank -= all.bins[bin++];
    // The bin's values, gathered in parallel by blocks of faces (the selected value does not
    // depend on their order).
    constexpr std::size_t kScan = 1 << 16;
    const std::size_t scan_blocks = (nf + kScan - 1) / kScan;
    std::vector<std::vector<double>> parts(scan_blocks);
    detail::with_threads(options.threads, [&] {
      tbb::parallel_for(std::size_t{0}, scan_blocks, [&](std::size_t b) {
        for (std::size_t f = b * kScan, end = std::min(nf, (b + 1) * kScan); f < end; ++f) {
          if (status[f] == kGood && top_bits(min_angle_tan[f]) == bin) parts[b].push_back(min_angle_tan[f]);
        }
      });
    });
    std::vector<double> in_bin;
    in_bin.reserve(all.bins[bin]);
    for (const auto& part : parts) in_bin.insert(in_bin.end(), part.begin(), part.end());
    std::nth_element(in_bin.begin(), in_bin.begin() + static_cast<std::ptrdiff_t>(rank), in_bin.end());
    stats.min_angle_p01_deg = std::atan(in_bin[rank]) * kRadToDeg;
  }
  return stats;
}

}  // namespace detail

MeshStats mesh_stats(const TriangleMesh& mesh, const MeshStatsOptions& options) {
  return detail::mesh_stats_impl(mesh, options, true);
}

}  // namespace tessera
