// tessera stats MESH [--points CLOUD] [--ref REF_MESH] [--samples N] [--seed S]
// Topology and quality of a mesh (mesh_stats), optionally the share of a cloud's points
// that are mesh vertices and two-sided surface distances to a reference mesh. A file
// without faces is reported as a point cloud.

#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"

namespace tessera::cli {
namespace {

struct StatsOptions {
  std::string input;
  std::string points;
  std::string reference;
  std::size_t samples = 200000;
  std::uint64_t seed = 1;
};

constexpr std::size_t kComponentsShown = 10;  // in the text report; JSON lists all

const char* yes_no(bool b) {
  return b ? "yes" : "no";
}


nlohmann::json distance_json(const DistanceStats& d) {
  return {{"hausdorff", d.hausdorff},
          {"mean", d.mean},
          {"rms", d.rms},
          {"chamfer", d.chamfer},
          {"mesh_to_ref_max", d.mesh_to_ref_max},
          {"ref_to_mesh_max", d.ref_to_mesh_max},
          {"mesh_to_ref_mean", d.mesh_to_ref_mean},
          {"ref_to_mesh_mean", d.ref_to_mesh_mean},
          {"reference_diagonal", d.reference_diagonal},
          {"hausdorff_relative", d.hausdorff_relative},
          {"mean_relative", d.mean_relative},
          {"rms_relative", d.rms_relative},
          {"chamfer_relative", d.chamfer_relative},
          {"normal_consistency", d.normal_consistency},
          {"mesh_samples", d.mesh_samples},
          {"reference_samples", d.reference_samples}};
}

void print_mesh_report(const std::string& name, const MeshStats& s) {
  std::printf("%s: triangle mesh\n", name.c_str());
  std::printf("  vertices               %zu (%zu isolated)\n", s.vertices, s.isolated_vertices);
  std::printf("  faces                  %zu (%zu degenerate, %zu duplicate)\n", s.faces, s.degenerate_faces,
              s.duplicate_faces);
  std::printf("  edges                  %zu (%zu boundary, %zu non-manifold)\n", s.edges, s.boundary_edges,
              s.nonmanifold_edges);
  std::printf("  non-manifold vertices  %zu\n", s.nonmanifold_vertices);
  std::printf("  manifold               %s\n", yes_no(s.manifold));
  std::printf("  consistently oriented  %s (orientable: %s)\n", yes_no(s.consistently_oriented),
              yes_no(s.orientable));
  std::printf("  components             %zu\n", s.components);
  std::printf("  boundary loops         %zu\n", s.boundary_loops);
  std::printf("  euler characteristic   %ld\n", s.euler_characteristic);
  std::printf("  genus                  %ld\n", s.genus);
  std::printf("  min angle              %.3f deg (1st percentile %.3f deg, %.3f%% of faces under 10 deg)\n",
              s.min_angle_deg, s.min_angle_p01_deg, 100.0 * s.share_min_angle_under_10deg);
  if (s.per_component.size() > 1) {
    std::printf("  per component (largest first):\n");
    std::printf("    %4s %10s %10s %10s %6s %6s %6s %s\n", "#", "faces", "vertices", "edges", "chi", "loops",
                "genus", "orientable");
    const std::size_t shown = std::min(kComponentsShown, s.per_component.size());
    for (std::size_t i = 0; i < shown; ++i) {
      const ComponentStats& c = s.per_component[i];
      std::printf("    %4zu %10zu %10zu %10zu %6ld %6zu %6ld %s\n", i, c.faces, c.vertices, c.edges,
                  c.euler_characteristic, c.boundary_loops, c.genus, yes_no(c.orientable));
    }
    if (shown < s.per_component.size()) {
      std::printf("    ... %zu more (see --json)\n", s.per_component.size() - shown);
    }
  }
}

void print_distance_report(const std::string& reference, const DistanceStats& d, std::uint64_t seed) {
  std::printf("distance to %s (%zu + %zu area-uniform samples, seed %llu):\n", reference.c_str(),
              d.mesh_samples, d.reference_samples, static_cast<unsigned long long>(seed));
  auto row = [&](const char* label, double abs, double rel) {
    std::printf("  %-20s %.6g (%.4f%% of the reference diagonal)\n", label, abs, 100.0 * rel);
  };
  row("hausdorff", d.hausdorff, d.hausdorff_relative);
  row("mean", d.mean, d.mean_relative);
  row("rms", d.rms, d.rms_relative);
  row("chamfer", d.chamfer, d.chamfer_relative);
  std::printf("  %-20s %.6g / %.6g (max), %.6g / %.6g (mean)\n", "mesh->ref / ref->mesh", d.mesh_to_ref_max,
              d.ref_to_mesh_max, d.mesh_to_ref_mean, d.ref_to_mesh_mean);
  std::printf("  %-20s %.6g\n", "reference diagonal", d.reference_diagonal);
  std::printf("  %-20s %.6f\n", "normal consistency", d.normal_consistency);
}

int run_stats(const StatsOptions& opts, const GlobalOptions& global) {
  Progress progress(global);
  const bool text = !global.quiet && !global.json;
  const TriangleMesh mesh = read_geometry(opts.input, ReadOptions{.progress = progress.callback()});
  nlohmann::json summary = {{"command", "stats"}, {"input", opts.input}};

  if (mesh.triangles.empty()) {
    // A point cloud: say so instead of reporting an empty mesh.
    if (!opts.points.empty() || !opts.reference.empty()) {
      throw Error(ErrorCode::kInvalidArgument,
                  opts.input + ": is a point cloud (no faces); --points and --ref need a mesh");
    }
    summary["kind"] = "point_cloud";
    summary["vertices"] = mesh.num_vertices();
    summary["normals"] = mesh.has_normals();
    nlohmann::json attributes = nlohmann::json::array();
    for (const auto& [name, values] : mesh.vertex_attributes) attributes.push_back(name);
    summary["attributes"] = attributes;
    if (mesh.num_vertices() > 0) {
      const Eigen::Vector3d lo = mesh.vertices.rowwise().minCoeff(), hi = mesh.vertices.rowwise().maxCoeff();
      summary["bbox_min"] = {lo.x(), lo.y(), lo.z()};
      summary["bbox_max"] = {hi.x(), hi.y(), hi.z()};
      summary["bbox_diagonal"] = (hi - lo).norm();
    }
    summary["stage_times"] = progress.stage_times();
    if (text) {
      std::printf("%s: point cloud (vertices only, no faces): %zu points, normals %s, %zu attributes\n",
                  opts.input.c_str(), mesh.num_vertices(), yes_no(mesh.has_normals()),
                  mesh.vertex_attributes.size());
      if (summary.contains("bbox_diagonal")) {
        std::printf("  bounding-box diagonal  %.6g\n", summary["bbox_diagonal"].get<double>());
      }
    }
    emit_json(global, summary);
    return 0;
  }

  progress.stage("topology", 0.0);
  const MeshStats stats = mesh_stats(mesh, {.threads = global.threads});
  progress.stage("topology", 1.0);
  summary["kind"] = "mesh";
  summary.update(mesh_stats_json(stats));

  double used_fraction = 0.0;
  std::size_t cloud_size = 0;
  if (!opts.points.empty()) {
    const PointCloud cloud = read_point_cloud(opts.points, ReadOptions{.progress = progress.callback()});
    progress.stage("points", 0.0);
    used_fraction = points_used_fraction(mesh, cloud);
    progress.stage("points", 1.0);
    cloud_size = cloud.size();
    summary["points"] = {{"file", opts.points}, {"count", cloud_size}, {"used_fraction", used_fraction}};
  }

  DistanceStats distance;
  if (!opts.reference.empty()) {
    const TriangleMesh reference = read_mesh(opts.reference, ReadOptions{.progress = progress.callback()});
    DistanceOptions dopts{.samples = opts.samples, .seed = opts.seed, .threads = global.threads};
    dopts.progress = progress.callback();
    distance = surface_distance(mesh, reference, dopts);
    summary["distance"] = distance_json(distance);
    summary["distance"]["reference"] = opts.reference;
    summary["distance"]["seed"] = opts.seed;
  }
  summary["stage_times"] = progress.stage_times();

  if (text) {
    print_mesh_report(opts.input, stats);
    if (!opts.points.empty()) {
      std::printf("points: %.4f%% of the %zu points of %s are mesh vertices\n", 100.0 * used_fraction,
                  cloud_size, opts.points.c_str());
    }
    if (!opts.reference.empty()) print_distance_report(opts.reference, distance, opts.seed);
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND({
    "stats",
    "Topology, triangle quality and (with --ref) surface distances of a mesh",
    [](CLI::App& sub) -> Runner {
      auto opts = std::make_shared<StatsOptions>();
      sub.add_option("mesh", opts->input, "Mesh (or point cloud) file: .ply, .obj, .off, .xyz")->required();
      sub.add_option("--points", opts->points,
                     "Input cloud: report the share of its points that are mesh vertices");
      sub.add_option("--ref", opts->reference,
                     "Reference mesh: two-sided Hausdorff, mean, RMS, Chamfer distances");
      sub.add_option("--samples", opts->samples, "Area-uniform samples per surface for --ref")
          ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 32));
      sub.add_option("--seed", opts->seed, "Seed of the distance samples");
      sub.footer(
          "Examples:\n"
          "  tessera stats torus_truth.ply\n"
          "  tessera stats recon.ply --points cloud.ply --ref truth.ply --json");
      return [opts](const GlobalOptions& global) { return run_stats(*opts, global); };
    },
});

}  // namespace
}  // namespace tessera::cli
