// Edge classification for the renderer and the viewer: boundary (one face) and
// non-manifold (three or more faces) edges, DESIGN.md §4.

#include <algorithm>
#include <string>

#include "tessera/core/error.hpp"
#include "tessera/render/render.hpp"

namespace tessera {

MeshEdges mesh_edges(const TriangleMesh& mesh) {
  const std::size_t n = mesh.num_vertices();
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    for (VertexIndex v : mesh.triangles[f]) {
      if (v >= n) {
        throw Error(ErrorCode::kInvalidArgument, "mesh: triangle " + std::to_string(f) + " references vertex " +
                                                     std::to_string(v) + " of " + std::to_string(n));
      }
    }
  }
  // Counting sort of half-edges by their lower vertex (a CSR keyed by lo), then a small
  // sort of each bucket: linear time, no hashing, and the order is fixed by the indices.
  std::vector<std::uint32_t> offsets(n + 1, 0);
  for (const Triangle& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const VertexIndex a = t[k], b = t[(k + 1) % 3];
      if (a != b) ++offsets[std::min(a, b) + 1];
    }
  }
  for (std::size_t i = 0; i < n; ++i) offsets[i + 1] += offsets[i];
  std::vector<VertexIndex> hi(offsets[n]);
  std::vector<std::uint32_t> fill(offsets.begin(), offsets.end() - 1);
  for (const Triangle& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const VertexIndex a = t[k], b = t[(k + 1) % 3];
      if (a != b) hi[fill[std::min(a, b)]++] = std::max(a, b);
    }
  }
  MeshEdges out;
  out.edges.reserve(hi.size() / 2 + 1);
  out.face_count.reserve(hi.size() / 2 + 1);
  for (std::size_t lo = 0; lo < n; ++lo) {
    auto first = hi.begin() + offsets[lo];
    auto last = hi.begin() + offsets[lo + 1];
    std::sort(first, last);
    for (auto it = first; it != last;) {
      auto run_end = std::find_if(it, last, [&](VertexIndex v) { return v != *it; });
      out.edges.push_back({static_cast<VertexIndex>(lo), *it});
      out.face_count.push_back(static_cast<std::uint32_t>(run_end - it));
      it = run_end;
    }
  }
  return out;
}

}  // namespace tessera
