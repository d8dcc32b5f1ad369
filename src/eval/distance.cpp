// Two-sided surface distances (issue 2, "Mesh evaluation"): area-uniform samples on each
// surface, exact point–triangle distances through a BVH over the other surface.
// Sample i is a pure function of (seed, side, i) — a counter-based generator — and every
// query writes its own slot, so sums are formed afterwards in index order and the result
// is bit-identical for any thread count.

#include "tessera/eval/distance.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <string>

#include "core/parallel.hpp"
#include "eval/closest_point_detail.hpp"
#include "eval/triangle_bvh.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

// Same zero-area rule as mesh_stats: doubled area below this fraction of the longest
// squared edge (smallest angle under ~1e-14 rad) has no surface to sample or hit.
constexpr double kZeroAreaRelative = 1e-14;
constexpr int kProgressChunks = 32;

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

double unit_double(std::uint64_t bits) {
  return static_cast<double>(bits >> 11) * 0x1.0p-53;
}  // [0, 1)

// The faces of positive area, an alias table over their areas (O(1) area-proportional
// face choice, Walker/Vose) and unit normals (indexed by mesh face).
struct Surface {
  std::vector<std::uint32_t> faces;
  std::vector<double> area;
  std::vector<double> keep;          // alias table: keep entry k with this probability,
  std::vector<std::uint32_t> alias;  // else take alias[k]
  std::vector<Eigen::Vector3d> face_normal;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
};

// Vose's construction: scaled weights n·a/A; under-full entries are topped up by over-full
// ones. Sequential and in index order, so the table is a function of the mesh alone.
void build_alias_table(Surface& s, double total) {
  const std::size_t n = s.area.size();
  s.keep.resize(n);
  s.alias.resize(n);
  std::vector<double> scaled(n);
  std::vector<std::uint32_t> small, large;
  for (std::size_t k = 0; k < n; ++k) {
    scaled[k] = s.area[k] * static_cast<double>(n) / total;
    (scaled[k] < 1.0 ? small : large).push_back(static_cast<std::uint32_t>(k));
  }
  while (!small.empty() && !large.empty()) {
    const std::uint32_t lo = small.back(), hi = large.back();
    small.pop_back();
    s.keep[lo] = scaled[lo];
    s.alias[lo] = hi;
    scaled[hi] -= 1.0 - scaled[lo];
    if (scaled[hi] < 1.0) {
      large.pop_back();
      small.push_back(hi);
    }
  }
  // Leftovers are full up to rounding.
  for (std::uint32_t k : small) s.keep[k] = 1.0, s.alias[k] = k;
  for (std::uint32_t k : large) s.keep[k] = 1.0, s.alias[k] = k;
}

Surface prepare(const TriangleMesh& mesh, const char* what) {
  validate(mesh, what);
  Surface s;
  s.face_normal.assign(mesh.num_triangles(), Eigen::Vector3d::Zero());
  double total = 0.0;
  for (std::size_t f = 0; f < mesh.num_triangles(); ++f) {
    const Triangle& t = mesh.triangles[f];
    if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) continue;
    const Eigen::Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]),
                          c = mesh.vertices.col(t[2]);
    const Eigen::Vector3d n = (b - a).cross(c - a);
    const double twice_area = n.norm();
    const double longest_sq = std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()});
    if (!(twice_area > kZeroAreaRelative * longest_sq)) continue;
    total += 0.5 * twice_area;
    s.faces.push_back(static_cast<std::uint32_t>(f));
    s.area.push_back(0.5 * twice_area);
    s.face_normal[f] = n / twice_area;
    s.lo = s.lo.cwiseMin(a).cwiseMin(b).cwiseMin(c);
    s.hi = s.hi.cwiseMax(a).cwiseMax(b).cwiseMax(c);
  }
  if (s.faces.empty()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": no face of positive area (" +
                                                 std::to_string(mesh.num_triangles()) + " faces)");
  }
  build_alias_table(s, total);
  return s;
}

// Sample i of a surface: face from the alias table, then a uniform point in it
// (square-root warp of two uniforms to barycentric coordinates).
std::pair<Eigen::Vector3d, std::uint32_t> sample_point(const TriangleMesh& mesh, const Surface& s,
                                                       std::uint64_t stream, std::size_t i) {
  const std::uint64_t base = stream + 3 * static_cast<std::uint64_t>(i);
  const double u0 = unit_double(splitmix64(base)), u1 = unit_double(splitmix64(base + 1)),
               u2 = unit_double(splitmix64(base + 2));
  // One uniform picks both the table entry (integer part) and the coin (fraction).
  const double x = u0 * static_cast<double>(s.faces.size());
  const auto entry = std::min(static_cast<std::size_t>(x), s.faces.size() - 1);
  const std::size_t k = (x - static_cast<double>(entry)) < s.keep[entry] ? entry : s.alias[entry];
  const std::uint32_t f = s.faces[k];
  const Triangle& t = mesh.triangles[f];
  const double r = std::sqrt(u1);
  const Eigen::Vector3d p = (1.0 - r) * mesh.vertices.col(t[0]) + (r * (1.0 - u2)) * mesh.vertices.col(t[1]) +
                            (r * u2) * mesh.vertices.col(t[2]);
  return {p, f};
}

struct OneSide {
  double max = 0.0, sum = 0.0, sum_sq = 0.0, normal_dot_sum = 0.0;
  std::size_t n = 0;
};

// Distances from `samples` points on `from` to the surface indexed by `to_bvh`.
// Queries run in Morton order of the sample points so that consecutive queries walk the
// same part of the tree (random order was memory bound); each sample still writes its own
// slot and the sums run in sample order, so the order of work changes no result bit.
OneSide one_side(const TriangleMesh& from, const Surface& from_surface, const Surface& to_surface,
                 const detail::TriangleBvh& to_bvh, std::uint64_t stream, std::size_t samples, int threads,
                 const ProgressCallback& progress, int chunk_offset) {
  Eigen::Matrix3Xd points(3, static_cast<Eigen::Index>(samples));
  std::vector<std::uint32_t> sample_face(samples);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, samples, 1024), [&](const auto& range) {
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        const auto [p, f] = sample_point(from, from_surface, stream, i);
        points.col(static_cast<Eigen::Index>(i)) = p;
        sample_face[i] = f;
      }
    });
  });
  const std::vector<std::uint32_t> order = spatial_order(points, threads);

  std::vector<double> dist(samples), normal_dot(samples);
  for (int chunk = 0; chunk < kProgressChunks / 2; ++chunk) {
    const std::size_t begin = samples * static_cast<std::size_t>(chunk) / (kProgressChunks / 2);
    const std::size_t end = samples * static_cast<std::size_t>(chunk + 1) / (kProgressChunks / 2);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, 256), [&](const auto& range) {
        for (std::size_t j = range.begin(); j != range.end(); ++j) {
          const std::uint32_t i = order[j];
          const detail::BvhHit hit = to_bvh.closest(points.col(i));
          dist[i] = std::sqrt(hit.dist_sq);
          normal_dot[i] =
              std::abs(from_surface.face_normal[sample_face[i]].dot(to_surface.face_normal[hit.face]));
        }
      });
    });
    report(progress, "distance", static_cast<double>(chunk_offset + chunk + 1) / kProgressChunks);
  }
  OneSide r;
  r.n = samples;
  for (std::size_t i = 0; i < samples; ++i) {
    r.max = std::max(r.max, dist[i]);
    r.sum += dist[i];
    r.sum_sq += dist[i] * dist[i];
    r.normal_dot_sum += normal_dot[i];
  }
  return r;
}

}  // namespace

TrianglePoint closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                        const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  return detail::closest_point_on_triangle_inline(p, a, b, c);
}

DistanceStats surface_distance(const TriangleMesh& mesh, const TriangleMesh& reference,
                               const DistanceOptions& options) {
  if (options.samples == 0)
    throw Error(ErrorCode::kInvalidArgument, "surface_distance: samples must be at least 1");
  const Surface mesh_surface = prepare(mesh, "surface_distance: mesh");
  const Surface ref_surface = prepare(reference, "surface_distance: reference");

  report(options.progress, "distance-index", 0.0);
  const detail::TriangleBvh mesh_bvh(mesh, mesh_surface.faces, options.threads);
  const detail::TriangleBvh ref_bvh(reference, ref_surface.faces, options.threads);
  report(options.progress, "distance-index", 1.0);

  // Independent streams per side, both derived from the one seed.
  const std::uint64_t stream_mesh = splitmix64(options.seed ^ 0x6d657368ull);
  const std::uint64_t stream_ref = splitmix64(options.seed ^ 0x72656600ull);
  report(options.progress, "distance", 0.0);
  const OneSide a = one_side(mesh, mesh_surface, ref_surface, ref_bvh, stream_mesh, options.samples,
                             options.threads, options.progress, 0);
  const OneSide b = one_side(reference, ref_surface, mesh_surface, mesh_bvh, stream_ref, options.samples,
                             options.threads, options.progress, kProgressChunks / 2);

  DistanceStats s;
  const auto n = static_cast<double>(a.n + b.n);
  s.mesh_samples = a.n;
  s.reference_samples = b.n;
  s.mesh_to_ref_max = a.max;
  s.ref_to_mesh_max = b.max;
  s.hausdorff = std::max(a.max, b.max);
  s.mesh_to_ref_mean = a.sum / static_cast<double>(a.n);
  s.ref_to_mesh_mean = b.sum / static_cast<double>(b.n);
  s.mean = (a.sum + b.sum) / n;
  s.rms = std::sqrt((a.sum_sq + b.sum_sq) / n);
  s.chamfer = s.mesh_to_ref_mean + s.ref_to_mesh_mean;
  s.normal_consistency = (a.normal_dot_sum + b.normal_dot_sum) / n;
  s.reference_diagonal = (ref_surface.hi - ref_surface.lo).norm();
  if (s.reference_diagonal > 0.0) {
    s.hausdorff_relative = s.hausdorff / s.reference_diagonal;
    s.mean_relative = s.mean / s.reference_diagonal;
    s.rms_relative = s.rms / s.reference_diagonal;
    s.chamfer_relative = s.chamfer / s.reference_diagonal;
  }
  return s;
}

double points_used_fraction(const TriangleMesh& mesh, const PointCloud& cloud) {
  validate(mesh, "points_used_fraction: mesh");
  validate(cloud, "points_used_fraction: cloud");
  if (cloud.empty()) return 0.0;
  std::vector<std::uint8_t> referenced(mesh.num_vertices(), 0);
  for (const Triangle& t : mesh.triangles) {
    for (VertexIndex v : t) referenced[v] = 1;
  }
  const auto n_ref = static_cast<Eigen::Index>(std::count(referenced.begin(), referenced.end(), 1));
  if (n_ref == 0) return 0.0;
  Eigen::Matrix3Xd used(3, n_ref);
  for (Eigen::Index v = 0, j = 0; v < mesh.vertices.cols(); ++v) {
    if (referenced[static_cast<std::size_t>(v)]) used.col(j++) = mesh.vertices.col(v);
  }
  const KnnIndex index(used);
  const double diagonal =
      (cloud.positions.rowwise().maxCoeff() - cloud.positions.rowwise().minCoeff()).norm();
  const double tol = 1e-9 * diagonal;
  const double tol_sq = tol * tol;
  std::atomic<std::size_t> hits{0};
  detail::with_threads(0, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, cloud.size(), 1024), [&](const auto& range) {
      std::vector<std::uint32_t> idx;
      std::vector<double> d2;
      std::size_t local = 0;
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        index.knn(cloud.positions.col(static_cast<Eigen::Index>(i)), 1, idx, d2);
        if (!d2.empty() && d2[0] <= tol_sq) ++local;
      }
      hits += local;  // an integer count: the total does not depend on the order
    });
  });
  return static_cast<double>(hits.load()) / static_cast<double>(cloud.size());
}

}  // namespace tessera
