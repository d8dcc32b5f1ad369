// tessera sample SHAPE -n N [--seed S] [--noise SIGMA] [--distribution D] [--with-normals]
//                -o CLOUD [--truth MESH] [--truth-faces F]
// Samples one of the synthetic shapes (include/tessera/synth/shapes.hpp) and optionally
// writes its truth tessellation.

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera::cli {
namespace {

struct SampleCommandOptions {
  std::string shape;
  std::size_t n = 10000;
  std::uint64_t seed = 1;
  double noise = 0.0;
  std::string distribution = "blue-noise";
  bool with_normals = false;
  std::string output;
  std::string truth;
  std::size_t truth_faces = 200000;
};

std::string shape_list() {
  std::string s;
  for (Shape shape : all_shapes()) {
    if (!s.empty()) s += ", ";
    s += to_string(shape);
  }
  return s;
}

int run_sample(const SampleCommandOptions& opts, const GlobalOptions& global) {
  const auto shape = parse_shape(opts.shape);
  if (!shape)
    throw Error(ErrorCode::kInvalidArgument,
                "unknown shape '" + opts.shape + "' (valid: " + shape_list() + ")");
  const auto distribution = parse_distribution(opts.distribution);
  if (!distribution) {
    throw Error(ErrorCode::kInvalidArgument, "--distribution: unknown '" + opts.distribution +
                                                 "' (valid: uniform, blue-noise, curvature)");
  }
  // Fail on bad output names before the run.
  const FileFormat cloud_format = format_from_extension(opts.output);
  const FileFormat truth_format = opts.truth.empty() ? FileFormat::kAuto : format_from_extension(opts.truth);

  Progress progress(global);
  progress.stage("sample", 0.0);
  PointCloud cloud = sample_shape(
      *shape, {.n = opts.n, .seed = opts.seed, .noise = opts.noise, .distribution = *distribution});
  progress.stage("sample", 1.0);
  if (!opts.with_normals) cloud.normals.resize(3, 0);
  write_point_cloud(cloud, opts.output,
                    WriteOptions{.format = cloud_format, .progress = progress.callback()});

  const Eigen::AlignedBox3d bounds = shape_bounds(*shape);
  const ExpectedTopology topo = expected_topology(*shape);
  nlohmann::json summary = {
      {"command", "sample"},
      {"shape", to_string(*shape)},
      {"points", cloud.size()},
      {"seed", opts.seed},
      {"distribution", to_string(*distribution)},
      {"noise", opts.noise},
      {"noise_sigma", opts.noise * bounds.diagonal().norm()},
      {"with_normals", opts.with_normals},
      {"output", opts.output},
      {"bounds",
       {{"min", {bounds.min().x(), bounds.min().y(), bounds.min().z()}},
        {"max", {bounds.max().x(), bounds.max().y(), bounds.max().z()}}}},
      {"expected_topology",
       {{"components", topo.components},
        {"genus", topo.genus},
        {"boundary_loops", topo.boundary_loops},
        {"orientable", topo.orientable}}},
  };
  if (!opts.truth.empty()) {
    progress.stage("truth", 0.0);
    const TriangleMesh mesh = truth_mesh(*shape, {.target_faces = opts.truth_faces});
    progress.stage("truth", 1.0);
    write_mesh(mesh, opts.truth, WriteOptions{.format = truth_format, .progress = progress.callback()});
    summary["truth"] = {
        {"output", opts.truth}, {"vertices", mesh.num_vertices()}, {"faces", mesh.num_triangles()}};
  }
  summary["stage_times"] = progress.stage_times();

  if (!global.quiet && !global.json) {
    std::printf("%s: %zu points (%s, seed %llu, noise %g) -> %s%s\n", std::string(to_string(*shape)).c_str(),
                cloud.size(), std::string(to_string(*distribution)).c_str(),
                static_cast<unsigned long long>(opts.seed), opts.noise, opts.output.c_str(),
                opts.with_normals ? " (with normals)" : "");
    if (!opts.truth.empty()) {
      std::printf("truth mesh: %zu faces -> %s (expected: %d component%s, genus %d, %d boundary loop%s%s)\n",
                  summary["truth"]["faces"].get<std::size_t>(), opts.truth.c_str(), topo.components,
                  topo.components == 1 ? "" : "s", topo.genus, topo.boundary_loops,
                  topo.boundary_loops == 1 ? "" : "s", topo.orientable ? "" : ", non-orientable");
    }
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND({
    "sample",
    "Sample a synthetic surface with known topology (and write its truth mesh)",
    [](CLI::App& sub) -> Runner {
      auto opts = std::make_shared<SampleCommandOptions>();
      sub.add_option("shape", opts->shape, "Shape: " + shape_list())
          ->required()
          ->check(CLI::Validator(
              [](std::string& name) -> std::string {
                return parse_shape(name) ? std::string()
                                         : "unknown shape '" + name + "' (valid: " + shape_list() + ")";
              },
              "SHAPE"));
      sub.add_option("-n,--points", opts->n, "Number of points (default 10000)")
          ->check(CLI::Validator(
              [](std::string& s) -> std::string {
                try {
                  std::size_t used = 0;
                  const long long v = std::stoll(s, &used);
                  if (used == s.size() && v >= 1 && v <= (1LL << 31)) return {};
                } catch (const std::exception&) {
                }
                return "must be an integer in [1, 2^31], got '" + s + "'";
              },
              "N >= 1"));
      sub.add_option("--seed", opts->seed, "Random seed (default 1); same seed, same points");
      sub.add_option(
             "--noise", opts->noise,
             "Gaussian noise along the normal, sigma as a fraction of the bounding-box diagonal (default 0)")
          ->check(CLI::Validator(
              [](std::string& s) -> std::string {
                try {
                  std::size_t used = 0;
                  const double v = std::stod(s, &used);
                  if (used == s.size() && v >= 0.0 && std::isfinite(v)) return {};
                } catch (const std::exception&) {
                }
                return "must be a finite number >= 0, got '" + s + "'";
              },
              "SIGMA >= 0"));
      sub.add_option("--distribution", opts->distribution, "uniform, blue-noise (default) or curvature")
          ->check(CLI::Validator(
              [](std::string& s) -> std::string {
                return parse_distribution(s)
                           ? std::string()
                           : "unknown distribution '" + s + "' (valid: uniform, blue-noise, curvature)";
              },
              "DIST"));
      sub.add_flag("--with-normals", opts->with_normals, "Write the exact normals with the points");
      sub.add_option("-o,--output", opts->output, "Output cloud (.ply, .obj, .off, .xyz)")->required();
      sub.add_option("--truth", opts->truth, "Also write the truth tessellation to this mesh file");
      sub.add_option("--truth-faces", opts->truth_faces,
                     "Approximate face count of the truth mesh (default 200000)")
          ->check(CLI::Range(std::size_t{100}, std::size_t{50000000}));
      sub.footer(
          "Example: tessera sample knotted-torus -n 10000 --with-normals -o knot.ply --truth knot_truth.ply");
      return [opts](const GlobalOptions& global) { return run_sample(*opts, global); };
    },
});

}  // namespace
}  // namespace tessera::cli
