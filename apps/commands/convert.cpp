// tessera convert IN OUT [--format ply|ply-ascii|obj|off|xyz]
// Reads any supported cloud or mesh and writes it in another format, keeping faces,
// normals and attributes where the output format can hold them.

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"

namespace tessera::cli {
namespace {

struct ConvertOptions {
  std::string input;
  std::string output;
  std::string format;  // empty: from OUT's extension
};

int run_convert(const ConvertOptions& opts, const GlobalOptions& global) {
  Progress progress(global);
  WriteOptions write_options{.format = FileFormat::kAuto, .progress = progress.callback()};
  if (!opts.format.empty()) {
    const auto f = parse_file_format(opts.format);
    if (!f) throw Error(ErrorCode::kInvalidArgument, "--format: unknown format '" + opts.format + "'");
    write_options.format = *f;
  } else {
    write_options.format = format_from_extension(opts.output);  // fails before reading a large input
  }
  const TriangleMesh mesh = read_geometry(opts.input, ReadOptions{.progress = progress.callback()});
  write_mesh(mesh, opts.output, write_options);

  // What the output format could not hold.
  const FileFormat out_format = write_options.format;
  const bool is_ply = out_format == FileFormat::kPlyBinary || out_format == FileFormat::kPlyAscii;
  std::vector<std::string> dropped;
  if (out_format == FileFormat::kXyz && !mesh.triangles.empty()) dropped.push_back("faces");
  if (!is_ply && !mesh.vertex_attributes.empty()) dropped.push_back("attributes");

  nlohmann::json attributes = nlohmann::json::array();
  for (const auto& [name, values] : mesh.vertex_attributes) attributes.push_back(name);
  nlohmann::json summary = {
      {"command", "convert"},
      {"input", opts.input},
      {"output", opts.output},
      {"format", to_string(out_format)},
      {"vertices", mesh.num_vertices()},
      {"triangles", mesh.num_triangles()},
      {"normals", mesh.has_normals()},
      {"attributes", attributes},
      {"dropped", dropped},
      {"stage_times", progress.stage_times()},
  };
  if (!global.quiet && !global.json) {
    std::printf("%s -> %s (%s): %zu vertices, %zu triangles, normals %s, %zu attributes\n", opts.input.c_str(),
                opts.output.c_str(), to_string(out_format), mesh.num_vertices(), mesh.num_triangles(),
                mesh.has_normals() ? "yes" : "no", mesh.vertex_attributes.size());
    for (const auto& d : dropped) std::printf("note: %s dropped (%s cannot hold them)\n", d.c_str(), to_string(out_format));
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND({
    "convert",
    "Convert a point cloud or mesh between PLY (binary/ascii), OBJ, OFF and XYZ",
    [](CLI::App& sub) -> Runner {
      auto opts = std::make_shared<ConvertOptions>();
      sub.add_option("input", opts->input, "Input file (.ply, .obj, .off, .xyz, .pts, .txt)")->required();
      sub.add_option("output", opts->output, "Output file; format from its extension unless --format")->required();
      sub.add_option("--format", opts->format, "Output format")
          ->check(CLI::IsMember({"ply", "ply-ascii", "obj", "off", "xyz"}));
      sub.footer("Example: tessera convert scan.ply scan.obj\n"
                 "Faces are kept (not by xyz); attributes survive only in PLY.");
      return [opts](const GlobalOptions& global) { return run_convert(*opts, global); };
    },
});

}  // namespace
}  // namespace tessera::cli
