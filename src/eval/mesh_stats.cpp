// Mesh topology and triangle quality (DESIGN.md §4). Everything is built from flat arrays:
// a vertex→face CSR and a half-edge list bucketed by its lower vertex and sorted inside
// each bucket, so edges come out of one linear scan with no hash map of vertex pairs.

#include "tessera/eval/mesh_stats.hpp"

#include <Eigen/Geometry>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <string>

#include "core/parallel.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
// A face whose doubled area is below this fraction of its longest squared edge has a
// smallest angle under ~1e-14 rad: treated as zero area (collinear in floating point).
constexpr double kZeroAreaRelative = 1e-14;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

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
    if (a < b) parent_[b] = a;
    else if (b < a) parent_[a] = b;
  }

 private:
  std::vector<std::uint32_t> parent_;
};

long floor_div2(long x) { return x >= 0 ? x / 2 : -((-x + 1) / 2); }

// Position of the directed edge {u,w} in face t: corner k such that the edge (t[k], t[k+1])
// has endpoints {u, w}.
int corner_of_edge(const Triangle& t, VertexIndex u, VertexIndex w) {
  for (int k = 0; k < 3; ++k) {
    const VertexIndex a = t[k], b = t[(k + 1) % 3];
    if ((a == u && b == w) || (a == w && b == u)) return k;
  }
  return -1;
}

}  // namespace

MeshStats mesh_stats(const TriangleMesh& mesh, const MeshStatsOptions& options) {
  validate(mesh, "mesh_stats");
  const std::size_t nv = mesh.num_vertices();
  const std::size_t nf = mesh.num_triangles();
  if (nf > (std::numeric_limits<std::uint32_t>::max() - 1) / 3 || nv >= kNone) {
    throw Error(ErrorCode::kInvalidArgument, "mesh_stats: " + std::to_string(nf) +
                                                 " faces exceed the 32-bit half-edge index range");
  }
  const auto& tris = mesh.triangles;
  const auto& pos = mesh.vertices;

  MeshStats stats;
  stats.vertices = nv;
  stats.faces = nf;

  // ---- per-face status and smallest angle (parallel, one slot per face) ----
  std::vector<std::uint8_t> status(nf);
  std::vector<double> min_angle_rad(nf, 0.0);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nf, 4096), [&](const auto& range) {
      for (std::size_t f = range.begin(); f != range.end(); ++f) {
        const Triangle& t = tris[f];
        if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) {
          status[f] = kRepeatedIndex;
          continue;
        }
        const Eigen::Vector3d a = pos.col(t[0]), b = pos.col(t[1]), c = pos.col(t[2]);
        const Eigen::Vector3d ab = b - a, bc = c - b, ca = a - c;
        const double twice_area = ab.cross(-ca).norm();
        const double longest_sq = std::max({ab.squaredNorm(), bc.squaredNorm(), ca.squaredNorm()});
        if (!(twice_area > kZeroAreaRelative * longest_sq)) {
          status[f] = kZeroArea;
          continue;
        }
        // All three corners share |cross| = 2·area, so each angle is atan2(2A, dot).
        const double at_a = std::atan2(twice_area, ab.dot(-ca));
        const double at_b = std::atan2(twice_area, bc.dot(-ab));
        const double at_c = std::atan2(twice_area, ca.dot(-bc));
        status[f] = kGood;
        min_angle_rad[f] = std::min({at_a, at_b, at_c});
      }
    });
  });

  std::vector<std::uint8_t> referenced(nv, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    for (VertexIndex v : tris[f]) referenced[v] = 1;
    if (status[f] != kGood) ++stats.degenerate_faces;
  }
  stats.isolated_vertices = static_cast<std::size_t>(std::count(referenced.begin(), referenced.end(), 0));

  // Faces that take part in topology: three distinct indices.
  auto is_topo = [&](std::size_t f) { return status[f] != kRepeatedIndex; };

  // ---- vertex → face CSR (faces in index order within each vertex) ----
  std::vector<std::uint32_t> vf_offset(nv + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    if (!is_topo(f)) continue;
    for (VertexIndex v : tris[f]) ++vf_offset[v + 1];
  }
  for (std::size_t v = 0; v < nv; ++v) vf_offset[v + 1] += vf_offset[v];
  const std::size_t n_corners = vf_offset[nv];
  std::vector<std::uint32_t> vf_face(n_corners);
  {
    std::vector<std::uint32_t> cursor(vf_offset.begin(), vf_offset.end() - 1);
    for (std::size_t f = 0; f < nf; ++f) {
      if (!is_topo(f)) continue;
      for (VertexIndex v : tris[f]) vf_face[cursor[v]++] = static_cast<std::uint32_t>(f);
    }
  }

  // ---- half-edges bucketed by lower endpoint, sorted by (upper endpoint, half-edge) ----
  // Half-edge h = 3f + k runs from tris[f][k] to tris[f][k+1]. Key = upper << 32 | h.
  std::vector<std::uint32_t> he_offset(nv + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    if (!is_topo(f)) continue;
    const Triangle& t = tris[f];
    for (int k = 0; k < 3; ++k) ++he_offset[std::min(t[k], t[(k + 1) % 3]) + 1];
  }
  for (std::size_t v = 0; v < nv; ++v) he_offset[v + 1] += he_offset[v];
  std::vector<std::uint64_t> he_key(he_offset[nv]);
  {
    std::vector<std::uint32_t> cursor(he_offset.begin(), he_offset.end() - 1);
    for (std::size_t f = 0; f < nf; ++f) {
      if (!is_topo(f)) continue;
      const Triangle& t = tris[f];
      for (int k = 0; k < 3; ++k) {
        const VertexIndex u = t[k], w = t[(k + 1) % 3];
        const std::uint64_t h = 3 * f + static_cast<std::size_t>(k);
        he_key[cursor[std::min(u, w)]++] = (static_cast<std::uint64_t>(std::max(u, w)) << 32) | h;
      }
    }
  }
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 1024), [&](const auto& range) {
      for (std::size_t v = range.begin(); v != range.end(); ++v) {
        std::sort(he_key.begin() + he_offset[v], he_key.begin() + he_offset[v + 1]);
      }
    });
  });

  // ---- edges: one linear scan over runs of equal (lower, upper) ----
  std::vector<std::uint32_t> twin(3 * nf, kNone);  // the other half-edge of a two-face edge
  std::vector<std::uint32_t> edge_first_face;      // a face of each edge (for its component)
  std::vector<std::uint8_t> duplicate(nf, 0);
  std::vector<std::pair<VertexIndex, std::uint32_t>> third;  // (third vertex, face) of a run
  std::vector<std::uint32_t> boundary_he;                    // the half-edge of each one-face edge
  bool consistent = true;
  for (std::size_t lo = 0; lo < nv; ++lo) {
    const std::size_t end = he_offset[lo + 1];
    for (std::size_t i = he_offset[lo]; i < end;) {
      const std::uint64_t hi = he_key[i] >> 32;
      std::size_t j = i + 1;
      while (j < end && (he_key[j] >> 32) == hi) ++j;
      const std::size_t count = j - i;
      edge_first_face.push_back(static_cast<std::uint32_t>(he_key[i] & 0xffffffffu) / 3);
      int forward = 0, backward = 0;
      for (std::size_t r = i; r < j; ++r) {
        const auto h = static_cast<std::uint32_t>(he_key[r] & 0xffffffffu);
        if (tris[h / 3][h % 3] == lo) ++forward;
        else ++backward;
      }
      // A directed edge used by two faces breaks consistency (with three or more faces on
      // an edge this always happens).
      if (forward > 1 || backward > 1) consistent = false;
      if (count == 1) {
        boundary_he.push_back(static_cast<std::uint32_t>(he_key[i] & 0xffffffffu));
      } else if (count == 2) {
        const auto h0 = static_cast<std::uint32_t>(he_key[i] & 0xffffffffu);
        const auto h1 = static_cast<std::uint32_t>(he_key[i + 1] & 0xffffffffu);
        twin[h0] = h1;
        twin[h1] = h0;
      } else {
        ++stats.nonmanifold_edges;
      }
      if (count >= 2) {
        // Faces with the same vertex set share every edge, so they meet in this run with
        // the same third vertex; the later ones (higher index) are duplicates.
        third.clear();
        for (std::size_t r = i; r < j; ++r) {
          const auto h = static_cast<std::uint32_t>(he_key[r] & 0xffffffffu);
          third.emplace_back(tris[h / 3][(h % 3 + 2) % 3], h / 3);
        }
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
  he_key = {};

  // ---- components: faces connected through shared vertices ----
  MinRootUnionFind vertex_sets(nv);
  for (std::size_t f = 0; f < nf; ++f) {
    if (!is_topo(f)) continue;
    vertex_sets.unite(tris[f][0], tris[f][1]);
    vertex_sets.unite(tris[f][0], tris[f][2]);
  }

  // ---- fans and boundary pairing at each vertex (parallel, slots in the vertex's CSR) ----
  // pair_a/pair_b[vf_offset[v] + i] hold the i-th pair of boundary half-edges joined at v.
  std::vector<std::uint8_t> pinched(nv, 0);
  std::vector<std::uint32_t> pair_a(n_corners, kNone), pair_b(n_corners, kNone);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nv, 256), [&](const auto& range) {
      std::vector<std::pair<VertexIndex, std::uint32_t>> spokes;  // (other vertex, local face)
      std::vector<std::uint32_t> local_parent;
      std::vector<std::pair<std::uint32_t, std::uint32_t>> boundary;  // (group, half-edge)
      for (std::size_t v = range.begin(); v != range.end(); ++v) {
        const std::uint32_t first = vf_offset[v];
        const std::uint32_t m = vf_offset[v + 1] - first;
        if (m == 0) continue;
        spokes.clear();
        for (std::uint32_t i = 0; i < m; ++i) {
          const Triangle& t = tris[vf_face[first + i]];
          for (VertexIndex w : t) {
            if (w != v) spokes.emplace_back(w, i);
          }
        }
        std::sort(spokes.begin(), spokes.end());
        local_parent.resize(m);
        for (std::uint32_t i = 0; i < m; ++i) local_parent[i] = i;
        auto find = [&](std::uint32_t x) {
          while (local_parent[x] != x) x = local_parent[x] = local_parent[local_parent[x]];
          return x;
        };
        // Faces that share an edge (v, w) belong to the same fan group.
        for (std::size_t s = 1; s < spokes.size(); ++s) {
          if (spokes[s].first != spokes[s - 1].first) continue;
          const std::uint32_t a = find(spokes[s].second), b = find(spokes[s - 1].second);
          if (a < b) local_parent[b] = a;
          else if (b < a) local_parent[a] = b;
        }
        std::uint32_t groups = 0;
        for (std::uint32_t i = 0; i < m; ++i) groups += find(i) == i ? 1 : 0;
        pinched[v] = groups > 1 ? 1 : 0;
        // A spoke seen once is a one-face (boundary) edge at v.
        boundary.clear();
        for (std::size_t s = 0; s < spokes.size(); ++s) {
          const bool single = (s == 0 || spokes[s].first != spokes[s - 1].first) &&
                              (s + 1 == spokes.size() || spokes[s].first != spokes[s + 1].first);
          if (!single) continue;
          const std::uint32_t f = vf_face[first + spokes[s].second];
          const int k = corner_of_edge(tris[f], static_cast<VertexIndex>(v), spokes[s].first);
          boundary.emplace_back(find(spokes[s].second), 3 * f + static_cast<std::uint32_t>(k));
        }
        std::sort(boundary.begin(), boundary.end());
        std::uint32_t slot = first;
        for (std::size_t b = 0; b + 1 < boundary.size();) {
          if (boundary[b].first == boundary[b + 1].first) {
            pair_a[slot] = boundary[b].second;
            pair_b[slot] = boundary[b + 1].second;
            ++slot;
            b += 2;
          } else {
            ++b;  // an unpaired end: the loop stays open here
          }
        }
      }
    });
  });
  stats.nonmanifold_vertices = static_cast<std::size_t>(std::count(pinched.begin(), pinched.end(), 1));
  stats.manifold = stats.nonmanifold_edges == 0 && stats.nonmanifold_vertices == 0;

  // ---- boundary loops: connected groups of boundary half-edges under the pairing ----
  MinRootUnionFind loop_sets(3 * nf);
  for (std::size_t s = 0; s < n_corners; ++s) {
    if (pair_a[s] != kNone) loop_sets.unite(pair_a[s], pair_b[s]);
  }
  pair_a = {};
  pair_b = {};

  // ---- per-component accumulation ----
  // Component label = root vertex (the smallest vertex of the component).
  std::vector<std::uint32_t> comp_of_root(nv, kNone);
  struct Acc {
    std::uint32_t root = 0;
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
    if (vf_offset[v + 1] > vf_offset[v]) ++acc[comp_of_root[vertex_sets.find(static_cast<std::uint32_t>(v))]].vertices;
  }
  for (std::uint32_t h : boundary_he) {
    if (loop_sets.find(h) == h) ++acc[comp_of_face(h / 3)].loops;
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
          const std::uint32_t h = 3 * f + k, g = twin[h];
          if (g == kNone) continue;
          // Two faces agree when they run along their shared edge in opposite directions.
          const bool same_direction = tris[f][k] == tris[g / 3][g % 3];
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
    return a.faces != b.faces ? a.faces > b.faces : a.root < b.root;
  });
  stats.components = acc.size();
  stats.orientable = true;
  for (const Acc& a : acc) {
    ComponentStats c;
    c.vertices = a.vertices;
    c.edges = a.edges;
    c.faces = a.faces;
    c.euler_characteristic = static_cast<long>(a.vertices) - static_cast<long>(a.edges) + static_cast<long>(a.faces);
    c.boundary_loops = a.loops;
    c.genus = floor_div2(2 - c.euler_characteristic - static_cast<long>(a.loops));
    c.orientable = a.orientable;
    stats.euler_characteristic += c.euler_characteristic;
    stats.genus += c.genus;
    stats.boundary_loops += c.boundary_loops;
    stats.orientable = stats.orientable && c.orientable;
    stats.per_component.push_back(c);
  }

  // ---- angle statistics over good faces ----
  std::vector<double> angles;
  angles.reserve(nf);
  for (std::size_t f = 0; f < nf; ++f) {
    if (status[f] == kGood) angles.push_back(min_angle_rad[f]);
  }
  if (!angles.empty()) {
    const double ten_deg_rad = 10.0 / kRadToDeg;
    stats.min_angle_deg = *std::min_element(angles.begin(), angles.end()) * kRadToDeg;
    stats.share_min_angle_under_10deg =
        static_cast<double>(std::count_if(angles.begin(), angles.end(), [&](double a) { return a < ten_deg_rad; })) /
        static_cast<double>(angles.size());
    const auto rank = static_cast<std::size_t>(0.01 * static_cast<double>(angles.size() - 1));
    std::nth_element(angles.begin(), angles.begin() + static_cast<std::ptrdiff_t>(rank), angles.end());
    stats.min_angle_p01_deg = angles[rank] * kRadToDeg;
  }
  return stats;
}

}  // namespace tessera
