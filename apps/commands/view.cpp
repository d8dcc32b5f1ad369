// `tessera view MESH -o view.html`: one self-contained HTML file with an orbit-controls
// WebGL viewer (three.js, inlined), shading with orange back faces, a wireframe toggle,
// boundary / non-manifold edges, attribute colouring and the `tessera stats` numbers.
//
// The page template and three.js live in the source tree's viewer/ folder (three.js is
// installed there from the npm registry by scripts/install-viewer-deps.sh). They are looked
// up at run time: --viewer-dir, $TESSERA_VIEWER_DIR, <exe>/../share/tessera/viewer, then the
// viewer/ folder of the source tree this file was compiled from.

#include <unistd.h>
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/render/render.hpp"

namespace tessera::cli {
namespace {

namespace fs = std::filesystem;

static_assert(std::endian::native == std::endian::little,
              "the viewer page decodes arrays as little-endian typed arrays");

struct ViewArgs {
  std::string input;
  std::string output;
  std::string viewer_dir;
};

constexpr const char* kThreeCore = "node_modules/three/build/three.core.js";
constexpr const char* kThreeModule = "node_modules/three/build/three.module.js";
constexpr const char* kOrbit = "node_modules/three/examples/jsm/controls/OrbitControls.js";

std::string base64(const void* data, std::size_t size) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  const auto* p = static_cast<const unsigned char*>(data);
  std::string out;
  out.reserve((size + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 3 <= size; i += 3) {
    const unsigned v = (unsigned(p[i]) << 16) | (unsigned(p[i + 1]) << 8) | p[i + 2];
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += kAlphabet[v & 63];
  }
  if (i + 1 == size) {
    const unsigned v = unsigned(p[i]) << 16;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == size) {
    const unsigned v = (unsigned(p[i]) << 16) | (unsigned(p[i + 1]) << 8);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

template <class T>
std::string base64(const std::vector<T>& values) {
  return base64(values.data(), values.size() * sizeof(T));
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kIo, path.string() + ": cannot read");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

bool is_viewer_dir(const fs::path& dir) {
  std::error_code ec;
  return fs::is_regular_file(dir / "template.html", ec) && fs::is_regular_file(dir / kThreeCore, ec) &&
         fs::is_regular_file(dir / kThreeModule, ec) && fs::is_regular_file(dir / kOrbit, ec);
}

fs::path find_viewer_dir(const std::string& requested) {
  std::vector<fs::path> candidates;
  if (!requested.empty()) {
    candidates.emplace_back(requested);
  } else {
    if (const char* env = std::getenv("TESSERA_VIEWER_DIR"); env != nullptr && *env != '\0')
      candidates.emplace_back(env);
    std::error_code ec;
    const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
    if (!ec) candidates.push_back(exe.parent_path().parent_path() / "share" / "tessera" / "viewer");
    // This file is apps/commands/view.cpp; the source tree's viewer/ is two levels up.
    candidates.push_back(fs::path(__FILE__).parent_path().parent_path().parent_path() / "viewer");
  }
  for (const auto& dir : candidates) {
    if (is_viewer_dir(dir)) return dir;
  }
  std::string looked;
  for (const auto& dir : candidates) looked += (looked.empty() ? "" : ", ") + dir.string();
  throw Error(ErrorCode::kIo,
              "view: three.js not found (looked in " + looked +
                  "); install it with scripts/install-viewer-deps.sh (npm), or point "
                  "--viewer-dir / TESSERA_VIEWER_DIR at a viewer/ folder that has node_modules/three");
}

void replace_once(std::string& text, const std::string& slot, const std::string& value) {
  const auto at = text.find(slot);
  if (at == std::string::npos) throw Error(ErrorCode::kInternal, "view: template has no slot " + slot);
  text.replace(at, slot.size(), value);
}


void write_text_atomically(const std::string& text, const fs::path& path) {
  fs::path tmp = path;
  tmp += ".tmp" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.close();
    if (!out) {
      std::error_code ec;
      fs::remove(tmp, ec);
      throw Error(ErrorCode::kIo, path.string() + ": cannot write");
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw Error(ErrorCode::kIo, path.string() + ": cannot write (" + ec.message() + ")");
  }
}

int run_view(const ViewArgs& args, const GlobalOptions& global) {
  // Find three.js before the (possibly long) read, so a missing install fails fast.
  const fs::path viewer_dir = find_viewer_dir(args.viewer_dir);
  Progress progress(global);
  ReadOptions read_options;
  read_options.progress = progress.callback();
  const TriangleMesh mesh = read_geometry(args.input, read_options);
  if (mesh.num_vertices() == 0) throw Error(ErrorCode::kDegenerate, args.input + ": no vertices to view");
  if (mesh.num_vertices() > std::numeric_limits<std::uint32_t>::max() / 3) {
    throw Error(ErrorCode::kInvalidArgument, args.input + ": too many vertices for the viewer");
  }

  progress.stage("stats", 0.0);
  const MeshStats stats = mesh_stats(mesh);
  const MeshEdges edges = mesh_edges(mesh, global.threads);
  progress.stage("stats", 1.0);

  progress.stage("page", 0.0);
  // Centre on the bounding box in double precision before narrowing to float, so large
  // coordinates (scans in millimetres far from the origin) keep their detail.
  const Eigen::Vector3d lo = mesh.vertices.rowwise().minCoeff(), hi = mesh.vertices.rowwise().maxCoeff();
  const Eigen::Vector3d centre = 0.5 * (lo + hi);
  std::vector<float> positions(3 * mesh.num_vertices());
  for (std::size_t v = 0; v < mesh.num_vertices(); ++v) {
    for (int k = 0; k < 3; ++k) {
      positions[3 * v + static_cast<std::size_t>(k)] =
          static_cast<float>(mesh.vertices(k, static_cast<Eigen::Index>(v)) - centre[k]);
    }
  }
  std::vector<std::uint32_t> indices;
  indices.reserve(3 * mesh.num_triangles());
  for (const Triangle& t : mesh.triangles) indices.insert(indices.end(), t.begin(), t.end());
  std::vector<std::uint32_t> boundary, nonmanifold;
  for (std::size_t e = 0; e < edges.edges.size(); ++e) {
    auto& list = edges.face_count[e] == 1 ? boundary : nonmanifold;
    if (edges.face_count[e] == 1 || edges.face_count[e] >= 3)
      list.insert(list.end(), edges.edges[e].begin(), edges.edges[e].end());
  }
  nlohmann::json attributes = nlohmann::json::object();
  for (const auto& [name, values] : mesh.vertex_attributes) {
    double amin = std::numeric_limits<double>::infinity(), amax = -amin;
    std::vector<float> narrowed(values.size());
    for (std::size_t i = 0; i < values.size(); ++i) {
      narrowed[i] = static_cast<float>(values[i]);
      if (std::isfinite(values[i])) {
        amin = std::min(amin, values[i]);
        amax = std::max(amax, values[i]);
      }
    }
    if (amin > amax) amin = amax = 0.0;
    attributes[name] = {{"min", amin}, {"max", amax}, {"values", base64(narrowed)}};
  }
  const nlohmann::json data = {
      {"name", fs::path(args.input).filename().string()},
      {"vertices", mesh.num_vertices()},
      {"faces", mesh.num_triangles()},
      {"positions", base64(positions)},
      {"indices", base64(indices)},
      {"boundary", base64(boundary)},
      {"boundary_count", boundary.size() / 2},
      {"nonmanifold", base64(nonmanifold)},
      {"nonmanifold_count", nonmanifold.size() / 2},
      {"attributes", attributes},
      {"stats", mesh_stats_json(stats)},
      {"centre", {centre.x(), centre.y(), centre.z()}},
  };
  // Inside <script> only "</" can end the element early; "<\/" means the same in JSON.
  std::string data_text = data.dump();
  for (std::size_t at = data_text.find("</"); at != std::string::npos; at = data_text.find("</", at + 3)) {
    data_text.replace(at, 2, "<\\/");
  }
  std::string page = read_text(viewer_dir / "template.html");
  const std::string core = read_text(viewer_dir / kThreeCore);
  const std::string module = read_text(viewer_dir / kThreeModule);
  const std::string orbit = read_text(viewer_dir / kOrbit);
  replace_once(page, "@TESSERA_DATA@", data_text);
  replace_once(page, "@TESSERA_THREE_CORE@", base64(core.data(), core.size()));
  replace_once(page, "@TESSERA_THREE_MODULE@", base64(module.data(), module.size()));
  replace_once(page, "@TESSERA_THREE_ORBIT@", base64(orbit.data(), orbit.size()));
  progress.stage("page", 1.0);
  progress.stage("write", 0.0);
  write_text_atomically(page, args.output);
  progress.stage("write", 1.0);

  if (!global.quiet && !global.json) {
    std::printf(
        "%s: %zu vertices, %zu faces, %zu boundary edges, %zu non-manifold edges (%.1f MB, open it in a "
        "browser)\n",
        args.output.c_str(), mesh.num_vertices(), mesh.num_triangles(), boundary.size() / 2,
        nonmanifold.size() / 2, static_cast<double>(page.size()) / 1e6);
  }
  emit_json(global, {
                        {"command", "view"},
                        {"input", args.input},
                        {"output", args.output},
                        {"parameters", {{"viewer_dir", viewer_dir.string()}}},
                        {"output_stats", {{"bytes", page.size()}, {"mesh", mesh_stats_json(stats)}}},
                        {"stage_times", progress.stage_times()},
                    });
  return 0;
}

TESSERA_REGISTER_COMMAND(
    {"view", "Write a self-contained interactive HTML viewer (three.js, no network needed)",
     [](CLI::App& sub) -> Runner {
       auto args = std::make_shared<ViewArgs>();
       sub.add_option("input", args->input, "Mesh or point cloud (ply, obj, off, xyz)")->required();
       sub.add_option("-o,--output", args->output, "Output HTML file")->required();
       sub.add_option("--viewer-dir", args->viewer_dir,
                      "Folder with template.html and node_modules/three (default: "
                      "$TESSERA_VIEWER_DIR, then next to the install or the source tree)");
       sub.footer(
           "The page has orbit controls (drag, right-drag, wheel), a wireframe toggle, boundary "
           "(red) and non-manifold (magenta) edges, back faces in orange, colouring by any "
           "vertex attribute, and the `tessera stats` numbers.\n"
           "three.js comes from the npm registry: run scripts/install-viewer-deps.sh once.\n"
           "Examples:\n"
           "  tessera view mesh.ply -o mesh.html\n"
           "  tessera view kernel.ply -o kernel.html   # then choose 'attribute: alpha'");
       return [args](const GlobalOptions& global) { return run_view(*args, global); };
     }});

}  // namespace
}  // namespace tessera::cli
