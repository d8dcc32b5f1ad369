// tessera normals IN -o OUT [--k 15] [--normals auto|input|estimate]
// Estimates (PCA) and orients (Hoppe MST) per-point normals, or normalises the input's own,
// and writes the cloud with normals (+ "confidence" and "normal_status" when estimated).

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera::cli {
namespace {

struct NormalsCommandOptions {
  std::string input;
  std::string output;
  std::size_t k = 15;
  std::string policy = "auto";
};

int run_normals(const NormalsCommandOptions& opts, const GlobalOptions& global) {
  const auto policy = parse_normals_policy(opts.policy);
  if (!policy) throw Error(ErrorCode::kInvalidArgument, "--normals: unknown policy '" + opts.policy + "'");
  if (opts.k < 2) throw Error(ErrorCode::kInvalidArgument, "--k: must be at least 2, got " + std::to_string(opts.k));
  // Fail on a bad output name before the (possibly long) run.
  const FileFormat out_format = format_from_extension(opts.output);

  Progress progress(global);
  const PointCloud cloud = read_point_cloud(opts.input, ReadOptions{.progress = progress.callback()});
  // Estimated on a spatially sorted copy, as `tessera reconstruct` does (cache-friendly, and
  // the same normals reconstruct would compute), then written in the input's order.
  progress.stage("sort", 0.0);
  const std::vector<std::uint32_t> order = spatial_order(cloud.positions, global.threads);
  std::vector<std::uint32_t> rank(order.size());
  for (std::size_t s = 0; s < order.size(); ++s) rank[order[s]] = static_cast<std::uint32_t>(s);
  progress.stage("sort", 1.0);
  OrientedNormals result = compute_oriented_normals(
      select_points(cloud, order), {.policy = *policy, .k = opts.k, .threads = global.threads, .progress = progress.callback()});
  result.cloud = select_points(result.cloud, rank);
  write_point_cloud(result.cloud, opts.output, WriteOptions{.format = out_format, .progress = progress.callback()});

  nlohmann::json summary = {
      {"command", "normals"},
      {"input", opts.input},
      {"output", opts.output},
      {"points", cloud.size()},
      {"policy", to_string(*policy)},
      {"source", result.estimated ? "estimated" : "input"},
      {"stage_times", progress.stage_times()},
  };
  if (result.estimated) {
    const NormalResult& e = result.estimate;
    const OrientResult& o = result.orientation;
    summary["k"] = opts.k;
    summary["flagged"] = {{"total", e.flagged}, {"coincident", e.coincident}, {"collinear", e.collinear},
                          {"outlier", e.outliers}};
    summary["components"] = o.components;
    summary["bridges"] = o.bridges;
    summary["flipped"] = o.flipped;
    summary["orientable"] = o.orientable;
    summary["inconsistent_edges"] = o.inconsistent_edges;
    summary["non_orientable_components"] = o.non_orientable_components;
  }
  if (!global.quiet && !global.json) {
    if (result.estimated) {
      const NormalResult& e = result.estimate;
      const OrientResult& o = result.orientation;
      std::printf("%s -> %s: %zu points, normals estimated (k = %zu), %zu component%s, %zu flagged "
                  "(%zu coincident, %zu collinear, %zu outlier)\n",
                  opts.input.c_str(), opts.output.c_str(), cloud.size(), opts.k, o.components,
                  o.components == 1 ? "" : "s", e.flagged, e.coincident, e.collinear, e.outliers);
      if (!o.orientable) {
        std::printf("warning: %zu component%s not orientable (e.g. a Möbius strip); %zu inconsistent edges\n",
                    o.non_orientable_components.size(), o.non_orientable_components.size() == 1 ? " is" : "s are",
                    o.inconsistent_edges);
      }
    } else {
      std::printf("%s -> %s: %zu points, input normals used (normalised)\n", opts.input.c_str(), opts.output.c_str(),
                  cloud.size());
    }
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND({
    "normals",
    "Estimate and orient per-point normals (PCA + minimum-spanning-tree orientation)",
    [](CLI::App& sub) -> Runner {
      auto opts = std::make_shared<NormalsCommandOptions>();
      sub.add_option("input", opts->input, "Input point cloud (.ply, .obj, .off, .xyz, .pts, .txt)")->required();
      sub.add_option("-o,--output", opts->output, "Output cloud; PLY keeps confidence and normal_status")->required();
      sub.add_option("--k", opts->k, "Neighbours per point besides itself (default 15)")->check(CLI::Range(2, 1000));
      sub.add_option("--normals", opts->policy,
                     "auto: use the input's normals when present; input: require them; estimate: always estimate")
          ->check(CLI::IsMember({"auto", "input", "estimate"}));
      sub.footer("Example: tessera normals scan.ply -o scan_normals.ply --k 15 --threads 2 --json");
      return [opts](const GlobalOptions& global) { return run_normals(*opts, global); };
    },
});

}  // namespace
}  // namespace tessera::cli
