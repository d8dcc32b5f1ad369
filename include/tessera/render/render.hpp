#pragma once
// Headless CPU rendering of meshes and point clouds (`tessera render`): an orthographic,
// z-buffered rasterizer with a headlight (Lambert + ambient), so a reconstruction can be
// judged without a GPU or a display.
//
// What the picture shows (issue 5):
//  - front faces in a cool grey, back faces in orange: a flipped triangle, or a surface
//    seen from inside, is visible at a glance;
//  - boundary edges (one face) in red, non-manifold edges (three or more faces) in magenta,
//    drawn over the surface with a depth test;
//  - optional wireframe; point splats for clouds (or for a mesh's vertices with `points`);
//  - per-vertex attributes (e.g. `alpha` from the kernel method, `status` from LDT) through
//    a viridis colormap with a legend bar labelled with the value range.
//
// Camera convention (Y up): a view is given by azimuth (around +Y, 0 = camera on +Z,
// 90° = camera on +X) and elevation (above the XZ plane, 90° = camera on +Y looking down,
// screen-up = −Z). front = (0°, 0°), side = (90°, 0°), top = (0°, 90°),
// iso = (45°, 35.264°), i.e. looking along −(1, 1, 1). The projection is orthographic and
// frames the geometry's projected bounding box with a small margin.
//
// Determinism: the image is a pure function of the input and the options. Work is split
// into horizontal bands of scanlines; within a band primitives are drawn in index order with
// a strict depth test, so ties go to the lower index and any thread count gives the same bytes.

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

using Rgb8 = std::array<std::uint8_t, 3>;

/// An 8-bit RGB image.
struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  ///< 3 · width · height bytes, row-major, top row first

  /// Pixel (x, y), x to the right, y down; 0 ≤ x < width, 0 ≤ y < height (asserted).
  Rgb8 at(int x, int y) const;
  void set(int x, int y, Rgb8 color);
};

/// A viewing direction (see the camera convention above).
struct ViewAngles {
  double azimuth_rad = 0.0;
  double elevation_rad = 0.0;
};

/// "iso", "front", "side", "top", or "AZ,EL" in degrees (e.g. "30,20"); nullopt otherwise.
std::optional<ViewAngles> parse_view(std::string_view text);
/// The default iso view.
ViewAngles iso_view();

enum class ColorMode : std::uint8_t {
  kShaded,     ///< headlight Lambert + ambient, back faces orange
  kNormals,    ///< RGB = (n + 1) / 2 of the face (or point) normal, world frame
  kBoundary,   ///< neutral grey; faces touching a boundary edge red, a non-manifold edge magenta
  kAttribute,  ///< RenderOptions::attribute through viridis, shaded, with a legend bar
};

/// "shaded", "normals", "boundary", "attribute:NAME" → mode (+ NAME in `attribute`).
std::optional<ColorMode> parse_color_mode(std::string_view text, std::string& attribute);

struct RenderOptions {
  int width = 1280;  ///< pixels, in [16, 16384]
  int height = 960;  ///< pixels, in [16, 16384]
  ViewAngles view = iso_view();
  /// 1: one view; 4: a 2 × 2 tiling of front, side, top and `view` (each tile width/2 ×
  /// height/2). Other values throw Error(kInvalidArgument).
  int views = 1;
  ColorMode color = ColorMode::kShaded;
  std::string attribute;   ///< vertex (point) attribute for kAttribute; must exist
  bool wireframe = false;  ///< dark lines along every edge
  bool points = false;     ///< splat the vertices instead of the faces (forced for a mesh without faces)
  double point_radius_px = 0.0;  ///< splat radius; 0 = automatic from image size and point count
  bool draw_boundary = true;     ///< red boundary edges, magenta non-manifold edges (meshes)
  bool legend = true;            ///< legend bar in kAttribute mode
  int threads = 0;               ///< 0 = all cores
  ProgressCallback progress;     ///< stage "render"
};

struct RenderResult {
  Image image;
  bool rendered_points = false;  ///< splats were drawn (a cloud, `points`, or a mesh without faces)
  double point_radius_px = 0.0;  ///< the splat radius used
  double attribute_min = 0.0;    ///< colormap range used in kAttribute mode (finite values)
  double attribute_max = 0.0;
  std::size_t boundary_edges = 0;     ///< edges with one face
  std::size_t nonmanifold_edges = 0;  ///< edges with three or more faces
  std::size_t primitives_drawn = 0;  ///< faces (or points) that covered at least one pixel, summed over views
};

/// Renders a mesh. Throws Error(kInvalidArgument) for an invalid mesh (see validate()),
/// an image size out of range, `views` not 1 or 4, or a missing attribute; and
/// Error(kDegenerate) for a mesh with no vertices.
RenderResult render_png(const TriangleMesh& mesh, const RenderOptions& options = {});
/// Renders a point cloud as splats (shaded by its normals when it has them, else by depth).
RenderResult render_png(const PointCloud& cloud, const RenderOptions& options = {});

/// Writes an 8-bit RGB PNG through a temporary file in the same folder renamed over `path`
/// on success. Throws Error(kIo) when the file cannot be written, Error(kInvalidArgument)
/// for an empty or inconsistent image.
void write_png(const Image& image, const std::filesystem::path& path);
/// Reads an 8-bit PNG (gray, gray+alpha, RGB or RGBA; alpha dropped, no compositing) into RGB.
/// Throws Error(kIo) or Error(kParse).
Image read_png(const std::filesystem::path& path);

/// viridis(t) for t in [0, 1] (clamped; NaN → t = 0): a piecewise-linear fit through ten
/// evenly spaced samples of matplotlib's viridis, so viridis(0) = (68, 1, 84) and
/// viridis(1) = (253, 231, 37) exactly.
Rgb8 viridis(double t);

/// Every undirected edge of a mesh with the number of faces using it (a face's edges with
/// equal ends are skipped). Sorted by (lo, hi), lo < hi.
struct MeshEdges {
  std::vector<std::array<VertexIndex, 2>> edges;
  std::vector<std::uint32_t> face_count;  ///< one per edge: 1 = boundary, ≥ 3 = non-manifold
};
/// Same result for any `threads` (0 = all cores). Throws Error(kInvalidArgument) on an
/// out-of-range index.
MeshEdges mesh_edges(const TriangleMesh& mesh, int threads = 0);

}  // namespace tessera
