// tessera reconstruct IN -o OUT [--method ldt|kernel] [--normals auto|input|estimate] ...
// LDT (dissertation ch. 4) is the default method; --method kernel hands over to
// reconstruct_kernel.cpp. The input gets oriented normals first (LDT needs them).

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli.hpp"
#include "commands/reconstruct_kernel.hpp"
#include "tessera/core/error.hpp"
#include "tessera/core/heap.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/filter/outliers.hpp"
#include "tessera/io/io.hpp"
#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera::cli {

namespace {

struct ReconstructOptions {
  std::string input;
  std::string output;
  std::string method = "ldt";
  std::string normals = "auto";
  std::size_t normals_k = 15;
  std::string metric = "anisotropic";
  std::string spacing = "median";
  std::size_t spacing_neighbors = 6;
  double multiplier = 0.0;
  bool angle_pruning = false;
  bool no_repair = false;
  std::size_t max_hole_edges = 40;
  std::size_t max_candidates = 32;
  int smooth = 0;
  bool smooth_positions = false;
  bool remove_outliers = false;
  double outlier_ratio = 3.0;
  std::shared_ptr<KernelCliOptions> kernel;
};

nlohmann::json ldt_summary(const LdtResult& r, const LdtOptions& o) {
  const LdtStats& s = r.stats;
  nlohmann::json status = {{"interior", s.interior}, {"boundary", s.boundary}, {"isolated", s.isolated},
                           {"duplicate", s.duplicates}, {"degenerate", s.degenerate}};
  nlohmann::json triangles = {{"seen_by_3", s.triangles_seen_by_3}, {"seen_by_2", s.triangles_seen_by_2},
                              {"seen_by_1", s.triangles_seen_by_1}, {"added_back", s.added_back},
                              {"three_edge_holes", s.three_edge_holes}, {"holes_filled", s.holes_filled},
                              {"hole_triangles", s.hole_triangles}, {"removed_nonmanifold", s.removed_nonmanifold}};
  nlohmann::json params = {{"metric", to_string(o.metric)},
                           {"spacing", to_string(o.spacing)},
                           {"spacing_neighbors", o.spacing_neighbors},
                           {"multiplier", r.multiplier},
                           {"normal_angle_pruning", o.normal_angle_pruning},
                           {"max_candidates", o.max_candidates},
                           {"repair", o.repair},
                           {"max_hole_edges", o.max_hole_edges},
                           {"smoothing_iterations", o.smoothing_iterations},
                           {"output_smoothed_positions", o.output_smoothed_positions}};
  nlohmann::json times = nlohmann::json::object();
  for (const auto& [name, sec] : r.stage_seconds) times[name] = sec;
  return {{"status", status},
          {"triangles", triangles},
          {"open_cells", s.open_cells},
          {"candidates", s.candidates},
          {"truncated_candidates", s.truncated_candidates},
          {"parameters", params},
          {"ldt_stage_seconds", times}};
}

int run_reconstruct(const ReconstructOptions& opts, const GlobalOptions& global) {
  tune_heap_for_large_clouds();  // freed stage arrays leave RSS; small ones are reused (heap.hpp)
  const FileFormat out_format = format_from_extension(opts.output);  // fail early on a bad name
  const auto policy = parse_normals_policy(opts.normals);
  if (!policy) throw Error(ErrorCode::kInvalidArgument, "--normals: unknown policy '" + opts.normals + "'");

  Progress progress(global);
  PointCloud input = read_point_cloud(opts.input, ReadOptions{.progress = progress.callback()});
  nlohmann::json summary = {{"command", "reconstruct"}, {"input", opts.input}, {"output", opts.output},
                            {"method", opts.method}, {"points", input.size()}};
  if (opts.remove_outliers) {
    progress.stage("outliers", 0.0);
    OutlierResult found;
    try {
      found = find_statistical_outliers(input.positions, {.ratio = opts.outlier_ratio, .threads = global.threads});
    } catch (const Error& e) {
      throw Error(e.code(), opts.input + ": " + e.what());  // say which file
    }
    progress.stage("outliers", 1.0);
    summary["outliers"] = {{"removed", found.removed}, {"candidates", found.candidates},
                           {"median_mean_distance", found.median}, {"threshold", found.threshold}};
    if (!global.quiet && !global.json) {
      std::printf("%s: removed %zu stray point%s of %zu (mean neighbour distance above %.4g, median %.4g)\n",
                  opts.input.c_str(), found.removed, found.removed == 1 ? "" : "s", input.size(), found.threshold,
                  found.median);
    }
    if (found.removed > 0) input = remove_outliers(input, found);
  }
  const std::size_t input_points = input.size();  // after outlier removal: the cloud meshed
  TriangleMesh mesh;
  std::size_t merged_duplicates = 0;  // LDT: samples that are a vertex's duplicates, not vertices
  if (opts.method == "kernel") {
    if (!opts.kernel) throw Error(ErrorCode::kUnsupported, "--method kernel: the kernel method is not part of this build");
    MethodOutput out = run_kernel_method(*opts.kernel, input, global, progress);
    mesh = std::move(out.mesh);
    summary["kernel"] = std::move(out.summary);
  } else {
    LdtOptions o;
    o.metric = opts.metric == "euclidean" ? LdtMetric::kEuclidean : LdtMetric::kAnisotropic;
    o.spacing = opts.spacing == "nearest" ? SpacingRule::kNearest : SpacingRule::kMedian;
    o.spacing_neighbors = opts.spacing_neighbors;
    o.multiplier = opts.multiplier;
    o.normal_angle_pruning = opts.angle_pruning;
    o.repair = !opts.no_repair;
    o.max_hole_edges = opts.max_hole_edges;
    o.max_candidates = opts.max_candidates;
    o.smoothing_iterations = opts.smooth;
    if (opts.smooth_positions && opts.smooth == 0) {
      throw Error(ErrorCode::kInvalidArgument, "--smooth-positions needs --smooth N with N > 0");
    }
    o.output_smoothed_positions = opts.smooth_positions;
    o.threads = global.threads;
    o.progress = progress.callback();
    LdtPipelineResult run;
    try {
      // Handed over: the pipeline releases it once sorted (one copy of the cloud fewer at
      // every stage; nothing below reads it).
      run = reconstruct_ldt_from_points(std::move(input), {.normals = *policy, .normals_k = opts.normals_k, .ldt = o});
    } catch (const Error& e) {
      throw Error(e.code(), opts.input + ": " + e.what());  // say which file
    }
    summary["normals"] = {{"source", run.normals_estimated ? "estimated" : "input"},
                          {"orientable", run.normals_orientable}};
    LdtResult& r = run.ldt;
    if (r.mesh.triangles.empty()) {
      // Nothing to write: a user must hear why rather than get an empty file.
      const auto& s = r.stats;
      throw Error(ErrorCode::kDegenerate,
                  opts.input + ": no surface could be reconstructed from its " + std::to_string(s.points) +
                      " points (" + std::to_string(s.duplicates) + " duplicates, " + std::to_string(s.degenerate) +
                      " with a degenerate neighbourhood, " + std::to_string(s.isolated) +
                      " in no triangle): are they coincident, on a line, or too few?");
    }
    summary["ldt"] = ldt_summary(r, o);
    merged_duplicates = r.stats.duplicates;
    mesh = std::move(r.mesh);
  }
  progress.stage("stats", 0.0);
  const MeshStats ms = mesh_stats(mesh, {.threads = global.threads});
  progress.stage("stats", 1.0);
  write_mesh(mesh, opts.output, WriteOptions{.format = out_format, .progress = progress.callback()});

  // Overlapping or noisy scans, and unevenly sampled meshes' vertices, leave the pure pipeline
  // with many small pieces and cracks, which the scale-space pass mends (fandisk 13 pieces → 1,
  // dragon 18 → 2); clean samples stay below one piece or loop per 2,500 points (docs/ldt.md).
  if (opts.method != "kernel" && opts.smooth == 0 && (ms.components + ms.boundary_loops) * 1000 > input_points) {
    const std::string hint = std::to_string(ms.components) + " pieces and " + std::to_string(ms.boundary_loops) +
                             " boundary loops for " + std::to_string(input_points) +
                             " points: the sampling looks noisy, overlapping or uneven; try --smooth 2" +
                             (opts.remove_outliers ? std::string() : std::string(", and --remove-outliers for stray points"));
    summary["hint"] = hint;
    if (!global.quiet) std::fprintf(stderr, "tessera: note: %s\n", hint.c_str());
  }
  summary["faces"] = ms.faces;
  // LDT interpolates: its vertices are the samples, and the share used means something. The
  // kernel surface is a level set whose vertices are new points: report them as vertices.
  const bool interpolating = opts.method != "kernel";
  if (interpolating) {
    summary["vertices_used"] = ms.vertices - ms.isolated_vertices;
    summary["points_used_fraction"] =
        input_points == 0 ? 0.0 : static_cast<double>(ms.vertices - ms.isolated_vertices) / static_cast<double>(input_points);
  } else {
    summary["vertices"] = ms.vertices;
  }
  summary["components"] = ms.components;
  summary["boundary_loops"] = ms.boundary_loops;
  summary["genus"] = ms.genus;
  summary["manifold"] = ms.manifold;
  summary["nonmanifold_edges"] = ms.nonmanifold_edges;
  summary["nonmanifold_vertices"] = ms.nonmanifold_vertices;
  summary["consistently_oriented"] = ms.consistently_oriented;
  summary["orientable"] = ms.orientable;
  summary["stage_times"] = progress.stage_times();
  summary["peak_memory_bytes"] = peak_memory_bytes();
  if (!global.quiet && !global.json) {
    // Duplicates are merged into one vertex: said, so that a low share of used points on a
    // cloud full of them (depth scans: half of pcl_room_scan2) does not read as lost samples.
    const std::string merged = merged_duplicates == 0 ? std::string()
                                                      : " (" + std::to_string(merged_duplicates) + " duplicates merged)";
    const std::string used = interpolating ? std::to_string(ms.vertices - ms.isolated_vertices) + " of the points used" + merged
                                           : std::to_string(ms.vertices) + " vertices";
    std::printf("%s -> %s (%s): %zu points, %zu faces, %s, %zu component%s, genus %ld, "
                "%zu boundary loop%s, %s, %s\n",
                opts.input.c_str(), opts.output.c_str(), opts.method.c_str(), input_points, ms.faces,
                used.c_str(), ms.components, ms.components == 1 ? "" : "s", ms.genus,
                ms.boundary_loops, ms.boundary_loops == 1 ? "" : "s", ms.manifold ? "manifold" : "NOT manifold",
                ms.consistently_oriented ? "oriented" : (ms.orientable ? "NOT oriented" : "non-orientable"));
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND({
    "reconstruct",
    "Reconstruct a triangle mesh from a point cloud (LDT by default, or the kernel miniball)",
    [](CLI::App& sub) -> Runner {
      auto opts = std::make_shared<ReconstructOptions>();
      sub.add_option("input", opts->input, "Input point cloud (.ply, .obj, .off, .xyz, .pts, .txt)")->required();
      sub.add_option("-o,--output", opts->output, "Output mesh (.ply, .obj, .off)")->required();
      sub.add_option("--method", opts->method, "ldt (Localized Delaunay Triangulation, default) or kernel")
          ->check(CLI::IsMember({"ldt", "kernel"}));
      sub.add_option("--normals", opts->normals,
                     "LDT normals: auto (input's when present, else estimate), input, estimate")
          ->check(CLI::IsMember({"auto", "input", "estimate"}));
      sub.add_option("--normals-k", opts->normals_k, "Neighbours for normal estimation (default 15)")
          ->check(CLI::Range(2, 1000));
      sub.add_option("--metric", opts->metric, "LDT candidate distance: anisotropic (default, uses normals) or euclidean")
          ->check(CLI::IsMember({"anisotropic", "euclidean"}));
      sub.add_option("--spacing", opts->spacing, "LDT spacing L_p: median (default) of the nearest few, or nearest")
          ->check(CLI::IsMember({"median", "nearest"}));
      sub.add_option("--spacing-neighbors", opts->spacing_neighbors, "s for --spacing median (default 6)")
          ->check(CLI::Range(1, 64));
      sub.add_option("--multiplier", opts->multiplier, "LDT candidate multiplier m (0 = default 2.5; paper: 2)")
          ->check(CLI::Range(0.0, 10.0));
      sub.add_flag("--angle-pruning", opts->angle_pruning, "LDT: eq. 6.23 pruning by the normal angle");
      sub.add_flag("--no-repair", opts->no_repair, "LDT: only the three-vertex rule (no add-back, no hole filling)");
      sub.add_option("--max-hole-edges", opts->max_hole_edges, "LDT: fill holes up to this many edges (default 40)")
          ->check(CLI::Range(3, 1000));
      sub.add_option("--max-candidates", opts->max_candidates, "LDT: cap on candidates per point (default 32)")
          ->check(CLI::Range(2, 1024));
      sub.add_option("--smooth", opts->smooth,
                     "LDT scale-space pass: PCA-projection iterations before meshing, original positions kept "
                     "(for overlapping noisy scans; default 0)")
          ->check(CLI::Range(0, 100));
      sub.add_flag("--remove-outliers", opts->remove_outliers,
                   "Drop stray points first: mean distance to 16 neighbours above the median + "
                   "--outlier-ratio robust deviations (at least 2.5x the median), in groups under 1% of the cloud");
      sub.add_option("--outlier-ratio", opts->outlier_ratio, "With --remove-outliers: deviations above the median (default 3)")
          ->check(CLI::Range(0.01, 1000.0));
      sub.add_flag("--smooth-positions", opts->smooth_positions,
                   "LDT with --smooth: write the smoothed positions (a cleaner, approximating surface) "
                   "instead of the input samples");
      opts->kernel = add_kernel_options(sub);
      sub.footer("Example: tessera reconstruct bunny.points.ply -o bunny.ply --threads 2 --json");
      return [opts](const GlobalOptions& global) { return run_reconstruct(*opts, global); };
    },
});

}  // namespace
}  // namespace tessera::cli
