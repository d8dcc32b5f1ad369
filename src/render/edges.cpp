// Edge classification for the renderer and the viewer: boundary (one face) and
// non-manifold (three or more faces) edges, DESIGN.md §4.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <limits>
#include <string>

#include "core/parallel.hpp"
#include "tessera/core/error.hpp"
#include "tessera/render/render.hpp"

namespace tessera {

MeshEdges mesh_edges(const TriangleMesh& mesh, int threads) {
  const std::size_t n = mesh.num_vertices();
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    for (VertexIndex v : mesh.triangles[f]) {
      if (v >= n) {
        throw Error(ErrorCode::kInvalidArgument, "mesh: triangle " + std::to_string(f) +
                                                     " references vertex " + std::to_string(v) + " of " +
                                                     std::to_string(n));
      }
    }
  }
  if (mesh.triangles.size() > std::numeric_limits<std::uint32_t>::max() / 3) {
    throw Error(ErrorCode::kInvalidArgument, "mesh: too many triangles for edge classification");
  }
  // Counting sort of half-edges by their lower vertex (a CSR keyed by lo), then a small
  // sort of each bucket: linear time, no hashing. Threads scatter into the buckets in any
  // order, but every bucket is sorted afterwards, so the result is fixed by the indices alone.
  const std::size_t faces = mesh.triangles.size();
  std::vector<std::uint32_t> offsets(n + 1, 0);
  std::vector<VertexIndex> hi;
  MeshEdges out;
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces, 16384), [&](const auto& range) {
      for (std::size_t f = range.begin(); f != range.end(); ++f) {
        const Triangle& t = mesh.triangles[f];
        for (int k = 0; k < 3; ++k) {
          const VertexIndex a = t[k], b = t[(k + 1) % 3];
          if (a == b) continue;
          std::atomic_ref<std::uint32_t>(offsets[std::min(a, b) + 1]).fetch_add(1, std::memory_order_relaxed);
        }
      }
    });
    for (std::size_t i = 0; i < n; ++i) offsets[i + 1] += offsets[i];
    hi.resize(offsets[n]);
    std::vector<std::uint32_t> fill(offsets.begin(), offsets.end() - 1);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces, 16384), [&](const auto& range) {
      for (std::size_t f = range.begin(); f != range.end(); ++f) {
        const Triangle& t = mesh.triangles[f];
        for (int k = 0; k < 3; ++k) {
          const VertexIndex a = t[k], b = t[(k + 1) % 3];
          if (a == b) continue;
          const std::uint32_t slot =
              std::atomic_ref<std::uint32_t>(fill[std::min(a, b)]).fetch_add(1, std::memory_order_relaxed);
          hi[slot] = std::max(a, b);
        }
      }
    });
    // Sort each bucket and count its distinct edges, then write them at prefix-sum offsets.
    std::vector<std::uint32_t> distinct(n + 1, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const auto& range) {
      for (std::size_t lo = range.begin(); lo != range.end(); ++lo) {
        auto first = hi.begin() + offsets[lo], last = hi.begin() + offsets[lo + 1];
        std::sort(first, last);
        std::uint32_t count = 0;
        for (auto it = first; it != last; ++it) count += (it == first || *it != *(it - 1)) ? 1 : 0;
        distinct[lo + 1] = count;
      }
    });
    for (std::size_t i = 0; i < n; ++i) distinct[i + 1] += distinct[i];
    out.edges.resize(distinct[n]);
    out.face_count.resize(distinct[n]);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const auto& range) {
      for (std::size_t lo = range.begin(); lo != range.end(); ++lo) {
        std::size_t e = distinct[lo];
        auto last = hi.begin() + offsets[lo + 1];
        for (auto it = hi.begin() + offsets[lo]; it != last;) {
          const auto run_end = std::find_if(it, last, [&](VertexIndex v) { return v != *it; });
          out.edges[e] = {static_cast<VertexIndex>(lo), *it};
          out.face_count[e] = static_cast<std::uint32_t>(run_end - it);
          ++e;
          it = run_end;
        }
      }
    });
  });
  return out;
}

}  // namespace tessera
