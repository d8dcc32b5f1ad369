// Real scans: share of estimated + oriented normals that agree with the reference mesh's
// outward vertex normals (issue 3; numbers go to BENCHMARKS.md). Skips without the data.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <limits>
#include <vector>
#include <cstdint>

#include "support/support.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/io/io.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {
namespace {

// Area-weighted vertex normals, turned outward by the sign of the mesh's signed volume
// (horse.ply, for one, is stored inward). Vertices in no face get a zero normal.
Eigen::Matrix3Xd outward_vertex_normals(const TriangleMesh& mesh) {
  Eigen::Matrix3Xd vn = Eigen::Matrix3Xd::Zero(3, mesh.vertices.cols());
  double volume6 = 0.0;
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
    const Eigen::Vector3d fn = (b - a).cross(c - a);  // |fn| = 2·area
    for (auto v : t) vn.col(v) += fn;
    volume6 += a.dot(b.cross(c));
  }
  if (volume6 < 0.0) vn = -vn;
  for (Eigen::Index j = 0; j < vn.cols(); ++j) {
    const double len = vn.col(j).norm();
    if (len > 0.0) vn.col(j) /= len;
  }
  return vn;
}

struct Share {
  std::size_t compared = 0, agree = 0;
  std::vector<std::int8_t> verdict;  ///< per point: 1 agrees, 0 disagrees, −1 not compared
  double share() const { return compared == 0 ? 0.0 : static_cast<double>(agree) / static_cast<double>(compared); }
  void add(std::size_t i, bool agrees) {
    ++compared;
    agree += agrees ? 1 : 0;
    verdict[i] = agrees ? 1 : 0;
  }
};

// Share of `ours` on the points where `judge` agrees with the reference (both compared).
double share_where_agrees(const Share& ours, const Share& judge, std::size_t& count) {
  std::size_t agree = 0;
  count = 0;
  for (std::size_t i = 0; i < ours.verdict.size(); ++i) {
    if (judge.verdict[i] != 1 || ours.verdict[i] < 0) continue;
    ++count;
    agree += ours.verdict[i] == 1 ? 1 : 0;
  }
  return count == 0 ? 0.0 : static_cast<double>(agree) / static_cast<double>(count);
}

// Points that are the mesh's own vertices (NAME.points.ply) are compared with that
// vertex's normal. Other clouds (scans) with the outward face normal at the exact closest
// point of the mesh, searched over the faces of the 8 nearest vertices: a nearest vertex
// alone can sit across a thin wall.
Share compare(const PointCloud& ours, const TriangleMesh& reference, const Eigen::Matrix3Xd& ref_normals,
              bool same_vertices) {
  Share s;
  s.verdict.assign(static_cast<std::size_t>(ours.positions.cols()), -1);
  if (same_vertices) {
    for (Eigen::Index i = 0; i < ours.positions.cols(); ++i) {
      const Eigen::Vector3d r = ref_normals.col(i);
      if (r.squaredNorm() == 0.0) continue;  // unreferenced vertex
      s.add(static_cast<std::size_t>(i), ours.normals.col(i).dot(r) > 0.0);
    }
    return s;
  }
  double volume6 = 0.0;
  for (const auto& t : reference.triangles) {
    volume6 += reference.vertices.col(t[0]).dot(reference.vertices.col(t[1]).cross(reference.vertices.col(t[2])));
  }
  const double outward = volume6 < 0.0 ? -1.0 : 1.0;
  const std::size_t nv = reference.num_vertices();
  std::vector<std::uint32_t> offset(nv + 1, 0), faces;
  for (const auto& t : reference.triangles)
    for (auto v : t) ++offset[v + 1];
  for (std::size_t v = 0; v < nv; ++v) offset[v + 1] += offset[v];
  faces.resize(offset[nv]);
  std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
  for (std::uint32_t f = 0; f < reference.triangles.size(); ++f)
    for (auto v : reference.triangles[f]) faces[fill[v]++] = f;
  const KnnIndex index(reference.vertices);
  std::vector<std::uint32_t> idx;
  std::vector<double> d2;
  for (Eigen::Index i = 0; i < ours.positions.cols(); ++i) {
    const Eigen::Vector3d p = ours.positions.col(i);
    index.knn(p, 8, idx, d2);
    double best = std::numeric_limits<double>::infinity();
    Eigen::Vector3d normal = Eigen::Vector3d::Zero();
    for (auto v : idx) {
      for (std::uint32_t a = offset[v]; a < offset[v + 1]; ++a) {
        const auto& t = reference.triangles[faces[a]];
        const Eigen::Vector3d A = reference.vertices.col(t[0]), B = reference.vertices.col(t[1]),
                              C = reference.vertices.col(t[2]);
        const double dd = closest_point_on_triangle(p, A, B, C).dist_sq;
        const Eigen::Vector3d fn = (B - A).cross(C - A);
        if (dd < best && fn.squaredNorm() > 0.0) {
          best = dd;
          normal = outward * fn.normalized();
        }
      }
    }
    if (normal.squaredNorm() == 0.0) continue;
    s.add(static_cast<std::size_t>(i), ours.normals.col(i).dot(normal) > 0.0);
  }
  return s;
}

struct Case {
  const char* points;
  const char* mesh;
  double min_share;  ///< asserted lower bound (the issue's target is 0.999 on bunny and SRB)
};

TEST(NormalsRealData, OrientationShareAgainstReferenceMeshes) {
  if (!test::data_dir()) GTEST_SKIP() << "no data folder: set TESSERA_DATA_DIR or provide ../shared/data";
  const Case cases[] = {
      {"bunny.points.ply", "bunny.ply", 0.999},
      {"srb_anchor.points.ply", "srb_anchor.ply", 0.999},
      {"srb_daratech.points.ply", "srb_daratech.ply", 0.999},
      {"srb_dc.points.ply", "srb_dc.ply", 0.999},
      {"srb_lord_quas.points.ply", "srb_lord_quas.ply", 0.999},
      {"srb_anchor_scan.points.ply", "srb_anchor.ply", 0.999},
      {"srb_dc_scan.points.ply", "srb_dc.ply", 0.999},
      {"igea.points.ply", "igea.ply", 0.999},
      {"armadillo.points.ply", "armadillo.ply", 0.999},
  };
  for (const Case& c : cases) {
    const auto pts = test::data_file(c.points);
    const auto mesh_path = test::data_file(c.mesh);
    if (!pts || !mesh_path) {  // absent in this data snapshot
      std::printf("[normals] %s: missing, skipped\n", c.points);
      continue;
    }
    PointCloud cloud = read_point_cloud(*pts);
    const TriangleMesh mesh = read_mesh(*mesh_path);
    const Eigen::Matrix3Xd ref = outward_vertex_normals(mesh);
    const bool had_normals = cloud.has_normals();
    const PointCloud as_read = cloud;
    cloud.normals.resize(3, 0);  // always estimate: this measures our pipeline
    const auto t0 = std::chrono::steady_clock::now();
    const auto out = compute_oriented_normals(cloud, {.policy = NormalsPolicy::kEstimate, .k = 15, .threads = 0, .progress = {}});
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const bool same_vertices = cloud.positions.cols() == mesh.vertices.cols() &&
                               cloud.positions.cast<float>() == mesh.vertices.cast<float>();
    const Share s = compare(out.cloud, mesh, ref, same_vertices);
    std::printf("[normals] %-28s %7zu points: %.5f correctly oriented (%zu of %zu), %zu components, "
                "%zu bridges, orientable %d, flagged %zu, %.2f s%s\n",
                c.points, cloud.size(), s.share(), s.agree, s.compared, out.orientation.components,
                out.orientation.bridges, out.orientation.orientable ? 1 : 0, out.estimate.flagged, secs,
                had_normals ? " (input normals ignored)" : "");
    if (had_normals) {
      // A scan that comes with the scanner's own normals: where those and the ground-truth
      // mesh disagree, the scan and its reference do not describe the same surface there
      // (registration error across a thin part; srb_dc_scan: 0.32% of the points), and no
      // orientation can be judged by the mesh. The target then holds on the points where the
      // two judges agree, and the share against the mesh alone must not fall below the
      // scanner's own.
      const Share own = compare(as_read, mesh, ref, same_vertices);
      std::size_t trusted = 0;
      const double on_trusted = share_where_agrees(s, own, trusted);
      std::printf("[normals] %-28s the file's own normals: %.5f agree with the reference; ours %.5f on the "
                  "%zu points where those agree\n",
                  c.points, own.share(), on_trusted, trusted);
      EXPECT_GE(s.share(), std::min(c.min_share, own.share())) << c.points;
      EXPECT_GE(on_trusted, c.min_share) << c.points;
    } else {
      EXPECT_GE(s.share(), c.min_share) << c.points;
    }
    // Every one of these scans is an orientable surface: a reported seam is a false alarm.
    EXPECT_TRUE(out.orientation.orientable) << c.points << ": seam of " << out.orientation.largest_seam << " points";
  }
}

}  // namespace
}  // namespace tessera
