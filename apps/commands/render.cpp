// `tessera render MESH_OR_CLOUD -o OUT.png`: headless CPU render of a mesh or point cloud
// (include/tessera/render/render.hpp).

#include <cmath>
#include <cstdio>
#include <memory>
#include <numbers>
#include <string>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"
#include "tessera/render/render.hpp"

namespace tessera::cli {
namespace {

struct RenderArgs {
  std::string input;
  std::string output;
  std::string size = "1280x960";
  std::string view = "iso";
  int views = 1;
  std::string color = "shaded";
  bool wireframe = false;
  bool points = false;
  double point_radius = 0.0;
  bool no_boundary = false;
  bool no_legend = false;
};

void parse_size(const std::string& text, int& width, int& height) {
  const auto x = text.find('x');
  bool ok = x != std::string::npos && x > 0 && x + 1 < text.size();
  if (ok) {
    try {
      std::size_t used_w = 0, used_h = 0;
      width = std::stoi(text.substr(0, x), &used_w);
      height = std::stoi(text.substr(x + 1), &used_h);
      ok = used_w == x && used_h == text.size() - x - 1;
    } catch (const std::exception&) {
      ok = false;
    }
  }
  if (!ok)
    throw Error(ErrorCode::kInvalidArgument,
                "--size: expected WIDTHxHEIGHT (e.g. 1280x960), got '" + text + "'");
}

double to_deg(double rad) {
  return rad * 180.0 / std::numbers::pi;
}

int run_render(const RenderArgs& args, const GlobalOptions& global) {
  RenderOptions options;
  parse_size(args.size, options.width, options.height);
  const auto view = parse_view(args.view);
  if (!view) {
    throw Error(
        ErrorCode::kInvalidArgument,
        "--view: expected iso, front, side, top or AZIMUTH,ELEVATION in degrees, got '" + args.view + "'");
  }
  options.view = *view;
  const auto color = parse_color_mode(args.color, options.attribute);
  if (!color) {
    throw Error(ErrorCode::kInvalidArgument,
                "--color: expected shaded, normals, boundary or attribute:NAME, got '" + args.color + "'");
  }
  options.color = *color;
  options.views = args.views;
  options.wireframe = args.wireframe;
  options.points = args.points;
  options.point_radius_px = args.point_radius;
  options.draw_boundary = !args.no_boundary;
  options.legend = !args.no_legend;
  options.threads = global.threads;

  Progress progress(global);
  options.progress = progress.callback();
  ReadOptions read_options;
  read_options.progress = progress.callback();
  const TriangleMesh geometry = read_geometry(args.input, read_options);
  const RenderResult result = render_png(geometry, options);
  progress.stage("write", 0.0);
  write_png(result.image, args.output);
  progress.stage("write", 1.0);

  if (!global.quiet && !global.json) {
    std::printf("%s: %dx%d, %zu %s, %s", args.output.c_str(), options.width, options.height,
                result.rendered_points ? geometry.num_vertices() : geometry.num_triangles(),
                result.rendered_points ? "points" : "faces", args.color.c_str());
    if (!result.rendered_points) {
      std::printf(", %zu boundary edges, %zu non-manifold edges", result.boundary_edges,
                  result.nonmanifold_edges);
    }
    if (options.color == ColorMode::kAttribute) {
      std::printf(", %s in [%g, %g]", options.attribute.c_str(), result.attribute_min, result.attribute_max);
    }
    std::printf("\n");
  }
  nlohmann::json summary = {
      {"command", "render"},
      {"input", args.input},
      {"output", args.output},
      {"parameters",
       {{"width", options.width},
        {"height", options.height},
        {"view", args.view},
        {"azimuth_deg", to_deg(options.view.azimuth_rad)},
        {"elevation_deg", to_deg(options.view.elevation_rad)},
        {"views", options.views},
        {"color", args.color},
        {"wireframe", options.wireframe},
        {"points", result.rendered_points},
        {"point_radius_px", result.point_radius_px},
        {"draw_boundary", options.draw_boundary},
        {"threads", global.threads}}},
      {"input_stats", {{"vertices", geometry.num_vertices()}, {"faces", geometry.num_triangles()}}},
      {"output_stats",
       {{"boundary_edges", result.boundary_edges},
        {"nonmanifold_edges", result.nonmanifold_edges},
        {"primitives_visible", result.primitives_drawn}}},
      {"stage_times", progress.stage_times()},
  };
  if (options.color == ColorMode::kAttribute) {
    summary["parameters"]["attribute"] = options.attribute;
    summary["output_stats"]["attribute_min"] = result.attribute_min;
    summary["output_stats"]["attribute_max"] = result.attribute_max;
  }
  emit_json(global, summary);
  return 0;
}

TESSERA_REGISTER_COMMAND(
    {"render", "Render a mesh or point cloud to a PNG on the CPU (no GPU or display)",
     [](CLI::App& sub) -> Runner {
       auto args = std::make_shared<RenderArgs>();
       sub.add_option("input", args->input, "Mesh or point cloud (ply, obj, off, xyz)")->required();
       sub.add_option("-o,--output", args->output, "Output PNG")->required();
       sub.add_option("--size", args->size, "Image size WIDTHxHEIGHT")->capture_default_str();
       sub.add_option("--view", args->view,
                      "iso | front | side | top | AZIMUTH,ELEVATION (degrees; Y up, "
                      "azimuth 0 = camera on +Z)")
           ->capture_default_str();
       sub.add_option("--views", args->views, "1, or 4 to tile front, side, top and --view in a 2x2 grid")
           ->check(CLI::IsMember({1, 4}))
           ->capture_default_str();
       sub.add_option("--color", args->color,
                      "shaded | normals | boundary | attribute:NAME (viridis + legend)")
           ->capture_default_str();
       sub.add_flag("--wireframe", args->wireframe, "Draw every edge");
       sub.add_flag("--points", args->points, "Splat the vertices instead of the faces (always for clouds)");
       sub.add_option("--point-radius", args->point_radius, "Splat radius in pixels (0 = automatic)")
           ->check(CLI::Range(0.0, 256.0));
       sub.add_flag("--no-boundary", args->no_boundary,
                    "Do not draw boundary (red) and non-manifold (magenta) edges");
       sub.add_flag("--no-legend", args->no_legend, "No legend bar in attribute mode");
       sub.footer(
           "Front faces are grey-blue, back faces orange (flipped triangles show), boundary "
           "edges red, non-manifold edges magenta.\n"
           "Examples:\n"
           "  tessera render mesh.ply -o mesh.png\n"
           "  tessera render mesh.ply -o four.png --views 4 --size 1600x1200\n"
           "  tessera render kernel.ply -o alpha.png --color attribute:alpha --view 30,20\n"
           "  tessera render cloud.ply -o cloud.png --view front --point-radius 2");
       return [args](const GlobalOptions& global) { return run_render(*args, global); };
     }});

}  // namespace
}  // namespace tessera::cli
