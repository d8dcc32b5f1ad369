// Pixel facts about the headless renderer: known meshes in known views, checked by what a
// person looking at the picture would check (background, surface, red boundary, orange back
// faces, colormap ends), plus PNG round trips decoded with libpng directly.

#include <gtest/gtest.h>
#include <png.h>
#include <Eigen/Geometry>

#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <random>

#include "support/support.hpp"
#include "tessera/core/error.hpp"
#include "tessera/render/render.hpp"

namespace tessera {
namespace {

constexpr Rgb8 kBackgroundPixel{250, 250, 250};

bool is_background(Rgb8 c) {
  return c == kBackgroundPixel;
}
// The palette's semantics: front faces are a cool grey (blue > red), back faces orange
// (red well above blue), boundary lines saturated red, non-manifold lines magenta.
bool is_front_surface(Rgb8 c) {
  return !is_background(c) && c[2] > c[0] + 10;
}
bool is_back_tint(Rgb8 c) {
  return c[0] > c[2] + 60 && c[1] > c[2] + 20;
}
bool is_red(Rgb8 c) {
  return c[0] > 180 && c[1] < 60 && c[2] < 60;
}
bool is_magenta(Rgb8 c) {
  return c[0] > 180 && c[1] < 60 && c[2] > 180;
}

template <class Pred>
int count_pixels(const Image& img, Pred pred) {
  int n = 0;
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) n += pred(img.at(x, y)) ? 1 : 0;
  }
  return n;
}

// Appends a triangle oriented so that its normal points away from `inside`.
void add_outward(TriangleMesh& mesh, Triangle t, const Eigen::Vector3d& inside) {
  const auto& v = mesh.vertices;
  const Eigen::Vector3d n = (v.col(t[1]) - v.col(t[0])).cross(v.col(t[2]) - v.col(t[0]));
  const Eigen::Vector3d c = (v.col(t[0]) + v.col(t[1]) + v.col(t[2])) / 3.0;
  if (n.dot(c - inside) < 0) std::swap(t[1], t[2]);
  mesh.triangles.push_back(t);
}

// The unit cube [0, 1]^3 as 12 outward, counter-clockwise triangles. `skip_face` drops the
// two triangles of one face (0..5: −X, +X, −Y, +Y, −Z, +Z) to open a square hole.
TriangleMesh unit_cube(int skip_face = -1) {
  TriangleMesh mesh;
  mesh.vertices.resize(3, 8);
  for (int i = 0; i < 8; ++i) mesh.vertices.col(i) = Eigen::Vector3d(i & 1, (i >> 1) & 1, (i >> 2) & 1);
  const Eigen::Vector3d centre(0.5, 0.5, 0.5);
  for (int axis = 0; axis < 3; ++axis) {
    for (int side = 0; side < 2; ++side) {
      if (axis * 2 + side == skip_face) continue;
      std::vector<VertexIndex> quad;  // the 4 corners with coordinate `axis` == side, in cyclic order
      const int a = (axis + 1) % 3, b = (axis + 2) % 3;
      const int uv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
      for (const auto& q : uv) {
        int idx = side << axis;
        idx |= q[0] << a;
        idx |= q[1] << b;
        quad.push_back(static_cast<VertexIndex>(idx));
      }
      add_outward(mesh, {quad[0], quad[1], quad[2]}, centre);
      add_outward(mesh, {quad[0], quad[2], quad[3]}, centre);
    }
  }
  return mesh;
}

RenderOptions front_options(int w = 160, int h = 120) {
  RenderOptions o;
  o.width = w;
  o.height = h;
  o.view = *parse_view("front");
  o.threads = 1;
  return o;
}

TEST(Render, CubeFrontViewBackgroundCornersAndShadedCentre) {
  const RenderResult r = render_png(unit_cube(), front_options());
  const Image& img = r.image;
  ASSERT_EQ(img.width, 160);
  ASSERT_EQ(img.height, 120);
  EXPECT_TRUE(is_background(img.at(0, 0)));
  EXPECT_TRUE(is_background(img.at(159, 0)));
  EXPECT_TRUE(is_background(img.at(0, 119)));
  EXPECT_TRUE(is_background(img.at(159, 119)));
  const Rgb8 centre = img.at(80, 60);
  EXPECT_TRUE(is_front_surface(centre)) << int(centre[0]) << "," << int(centre[1]) << "," << int(centre[2]);
  // The +Z face looks straight at the camera: full headlight, brighter than the ambient floor.
  EXPECT_GT(centre[2], 180);
  // A closed cube has no boundary and no flipped face.
  EXPECT_EQ(count_pixels(img, is_red), 0);
  EXPECT_EQ(count_pixels(img, is_back_tint), 0);
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  // Front view of a cube: the square fills the framed area (5% margin of the short side).
  const int covered = count_pixels(img, [](Rgb8 c) { return !is_background(c); });
  EXPECT_NEAR(covered, 108 * 108, 2 * 108 + 4);
}

TEST(Render, SquareIsCoveredWithoutCracks) {
  // A finely triangulated square (many shared edges at arbitrary sub-pixel positions) must
  // cover every pixel centre inside its outline: the integer edge functions and the tie rule
  // leave no cracks between neighbours.
  TriangleMesh mesh;
  const int n = 37;
  mesh.vertices.resize(3, (n + 1) * (n + 1));
  std::mt19937_64 rng(5);  // seed 5: jitter of the interior grid points
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) {
      double x = i, y = j;
      if (i > 0 && i < n && j > 0 && j < n) {
        x += jitter(rng);
        y += jitter(rng);
      }
      mesh.vertices.col(j * (n + 1) + i) = Eigen::Vector3d(x / n, y / n, 0.0);
    }
  }
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const VertexIndex a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      mesh.triangles.push_back({a, b, d});
      mesh.triangles.push_back({a, d, c});
    }
  }
  RenderOptions o = front_options(203, 203);
  o.draw_boundary = false;
  const Image img = render_png(mesh, o).image;
  // Margin 0.05 · 203 = 10.15 px: the square spans x, y in [10.15, 192.85].
  int holes = 0;
  for (int y = 12; y <= 190; ++y) {
    for (int x = 12; x <= 190; ++x) holes += is_background(img.at(x, y)) ? 1 : 0;
  }
  EXPECT_EQ(holes, 0);
  EXPECT_EQ(count_pixels(img, is_back_tint), 0);
}

TEST(Render, OpenCubeShowsRedBoundaryAndInsideInBackTint) {
  const RenderResult r = render_png(unit_cube(/*skip_face=*/5), front_options());  // no +Z face
  EXPECT_EQ(r.boundary_edges, 4u);
  EXPECT_GT(count_pixels(r.image, is_red), 4 * 80);  // four sides of a ~108 px square, 2 px thick
  // Through the hole we see the inside of the −Z face: a back face.
  EXPECT_TRUE(is_back_tint(r.image.at(80, 60)));

  RenderOptions no_lines = front_options();
  no_lines.draw_boundary = false;
  EXPECT_EQ(count_pixels(render_png(unit_cube(5), no_lines).image, is_red), 0);
}

TEST(Render, FlippedFaceShowsBackTint) {
  TriangleMesh mesh = unit_cube();
  // Reverse the two triangles of the +Z face (the one facing the front camera).
  int flipped = 0;
  for (Triangle& t : mesh.triangles) {
    const bool on_plus_z =
        mesh.vertices(2, t[0]) == 1 && mesh.vertices(2, t[1]) == 1 && mesh.vertices(2, t[2]) == 1;
    if (on_plus_z) {
      std::swap(t[1], t[2]);
      ++flipped;
    }
  }
  ASSERT_EQ(flipped, 2);
  const Image img = render_png(mesh, front_options()).image;
  EXPECT_TRUE(is_back_tint(img.at(80, 60)));
  EXPECT_FALSE(is_front_surface(img.at(80, 60)));
  EXPECT_EQ(count_pixels(img, is_red), 0);  // flipping keeps every edge with two faces
}

TEST(Render, NonManifoldEdgeIsMagenta) {
  // Three triangles on one edge (a "book" with three pages), seen from the front.
  TriangleMesh mesh;
  mesh.vertices.resize(3, 5);
  mesh.vertices << 0, 0, 1, -1, 0.2,  //
      0, 1, 0.5, 0.5, 0.5,            //
      0, 0, 0, 0, -1;
  mesh.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 1, 4}};
  const RenderResult r = render_png(mesh, front_options());
  EXPECT_EQ(r.nonmanifold_edges, 1u);
  EXPECT_EQ(r.boundary_edges, 6u);
  EXPECT_GT(count_pixels(r.image, is_magenta), 50);
  EXPECT_GT(count_pixels(r.image, is_red), 50);
}

TEST(Render, CameraConventionPutsAxesWhereDocumented) {
  // A small triangle near +X and one near −Z (in a cloud of context points so framing is fixed).
  TriangleMesh mesh;
  mesh.vertices.resize(3, 8);
  mesh.vertices << 0.9, 1.0, 0.9, -0.05, 0.05, 0.0, -1, 1,  //
      -0.05, 0.0, 0.05, 0.0, 0.0, 0.0, -1, 1,               //
      0.0, 0.0, 0.0, -0.9, -0.9, -1.0, -1, 1;
  mesh.triangles = {{0, 1, 2}, {3, 4, 5}};
  RenderOptions o = front_options(101, 101);
  o.draw_boundary = false;
  // Front: +X is to the right of the centre.
  Image img = render_png(mesh, o).image;
  int right = 0, left = 0;
  for (int y = 0; y < 101; ++y) {
    for (int x = 0; x < 101; ++x) {
      if (!is_background(img.at(x, y))) (x > 60 ? right : left)++;
    }
  }
  EXPECT_GT(right, 0);
  EXPECT_EQ(left, 0);  // the −Z triangle is edge-on from the front
  // Top: −Z is up on screen (smaller y); the −Z triangle is vertical-on in front view but flat here.
  o.view = *parse_view("top");
  img = render_png(mesh, o).image;
  int top_half = 0, bottom_half = 0;
  for (int y = 0; y < 101; ++y) {
    for (int x = 30; x < 70; ++x) {
      if (!is_background(img.at(x, y))) (y < 50 ? top_half : bottom_half)++;
    }
  }
  EXPECT_GT(top_half, 0);
  EXPECT_EQ(bottom_half, 0);
}

TEST(Render, ParseViewAndColorMode) {
  EXPECT_DOUBLE_EQ(parse_view("side")->azimuth_rad, std::numbers::pi / 2);
  EXPECT_DOUBLE_EQ(parse_view("top")->elevation_rad, std::numbers::pi / 2);
  const auto v = parse_view("30,-20");
  ASSERT_TRUE(v);
  EXPECT_NEAR(v->azimuth_rad, 30 * std::numbers::pi / 180, 1e-12);
  EXPECT_NEAR(v->elevation_rad, -20 * std::numbers::pi / 180, 1e-12);
  EXPECT_FALSE(parse_view("sideways"));
  EXPECT_FALSE(parse_view("10,100"));
  EXPECT_FALSE(parse_view("10,2x"));
  std::string attr;
  EXPECT_EQ(parse_color_mode("attribute:alpha", attr), ColorMode::kAttribute);
  EXPECT_EQ(attr, "alpha");
  EXPECT_EQ(parse_color_mode("normals", attr), ColorMode::kNormals);
  EXPECT_FALSE(parse_color_mode("attribute:", attr));
  EXPECT_FALSE(parse_color_mode("rainbow", attr));
}

TEST(Render, ViridisEndsAndMonotoneGreen) {
  EXPECT_EQ(viridis(0.0), (Rgb8{68, 1, 84}));
  EXPECT_EQ(viridis(1.0), (Rgb8{253, 231, 37}));
  EXPECT_EQ(viridis(-3.0), viridis(0.0));
  EXPECT_EQ(viridis(7.0), viridis(1.0));
  EXPECT_EQ(viridis(std::nan("")), viridis(0.0));
  // Viridis brightens monotonically; its green channel rises from end to end.
  for (int i = 1; i <= 100; ++i) EXPECT_GE(viridis(i / 100.0)[1], viridis((i - 1) / 100.0)[1]);
}

TEST(Render, AttributeColouringUsesColormapEnds) {
  // A square facing the camera with attribute = x: left edge near viridis(0), right edge
  // near viridis(1); the legend bar holds both ends exactly.
  TriangleMesh mesh;
  mesh.vertices.resize(3, 4);
  mesh.vertices << 0, 1, 1, 0,  //
      0, 0, 1, 1,               //
      0, 0, 0, 0;
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  mesh.vertex_attributes["alpha"] = {-2.0, 6.0, 6.0, -2.0};
  RenderOptions o = front_options(200, 120);
  o.color = ColorMode::kAttribute;
  o.attribute = "alpha";
  o.draw_boundary = false;
  const RenderResult r = render_png(mesh, o);
  EXPECT_EQ(r.attribute_min, -2.0);
  EXPECT_EQ(r.attribute_max, 6.0);
  const Image& img = r.image;
  const int legend_x0 = 200 - 48;
  int first = -1, last = -1;
  for (int x = 0; x < legend_x0; ++x) {
    if (!is_background(img.at(x, 60))) {
      if (first < 0) first = x;
      last = x;
    }
  }
  ASSERT_GE(first, 0);
  auto near = [](Rgb8 a, Rgb8 b, int tol) {
    for (int k = 0; k < 3; ++k) {
      if (std::abs(int(a[k]) - int(b[k])) > tol) return false;
    }
    return true;
  };
  EXPECT_TRUE(near(img.at(first, 60), viridis(0.0), 6));
  EXPECT_TRUE(near(img.at(last, 60), viridis(1.0), 6));
  int exact_low = 0, exact_high = 0;
  for (int y = 0; y < img.height; ++y) {
    for (int x = legend_x0; x < img.width; ++x) {
      exact_low += img.at(x, y) == viridis(0.0) ? 1 : 0;
      exact_high += img.at(x, y) == viridis(1.0) ? 1 : 0;
    }
  }
  EXPECT_GT(exact_low, 0);
  EXPECT_GT(exact_high, 0);

  o.attribute = "missing";
  EXPECT_THROW(render_png(mesh, o), Error);
}

TEST(Render, PointCloudSplatsShowBackFacingNormals) {
  PointCloud cloud;
  const int n = 400;
  cloud.positions.resize(3, n);
  cloud.normals.resize(3, n);
  for (int i = 0; i < n; ++i) {
    const double x = (i % 20) / 19.0, y = (i / 20) / 19.0;
    cloud.positions.col(i) = Eigen::Vector3d(x, y, 0);
    // Left half faces the camera, right half faces away (a flipped normal patch).
    cloud.normals.col(i) = Eigen::Vector3d(0, 0, x < 0.5 ? 1.0 : -1.0);
  }
  RenderOptions o = front_options(120, 120);
  const RenderResult r = render_png(cloud, o);
  EXPECT_TRUE(r.rendered_points);
  EXPECT_GT(r.point_radius_px, 0.0);
  EXPECT_EQ(r.primitives_drawn, static_cast<std::size_t>(n));
  EXPECT_GT(count_pixels(r.image, is_front_surface), 100);
  EXPECT_GT(count_pixels(r.image, is_back_tint), 100);
  EXPECT_TRUE(is_background(r.image.at(0, 0)));
  // Without normals a cloud still renders (depth-shaded).
  cloud.normals.resize(3, 0);
  EXPECT_GT(count_pixels(render_png(cloud, o).image, [](Rgb8 c) { return !is_background(c); }), 400);
}

// A closed UV sphere (one vertex per pole): enough triangles that bands and threads matter.
TriangleMesh uv_sphere(int rings, int segments) {
  TriangleMesh mesh;
  const int ring_vertices = (rings - 1) * segments;
  mesh.vertices.resize(3, ring_vertices + 2);
  for (int i = 1; i < rings; ++i) {
    const double th = std::numbers::pi * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double ph = 2 * std::numbers::pi * j / segments;
      mesh.vertices.col((i - 1) * segments + j) =
          Eigen::Vector3d(std::sin(th) * std::cos(ph), std::cos(th), std::sin(th) * std::sin(ph));
    }
  }
  const auto north = static_cast<VertexIndex>(ring_vertices), south = north + 1;
  mesh.vertices.col(north) = Eigen::Vector3d(0, 1, 0);
  mesh.vertices.col(south) = Eigen::Vector3d(0, -1, 0);
  auto ring = [&](int i, int j) { return static_cast<VertexIndex>((i - 1) * segments + (j % segments)); };
  const Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (int j = 0; j < segments; ++j) {
    add_outward(mesh, {north, ring(1, j), ring(1, j + 1)}, centre);
    add_outward(mesh, {south, ring(rings - 1, j), ring(rings - 1, j + 1)}, centre);
    for (int i = 1; i + 1 < rings; ++i) {
      add_outward(mesh, {ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)}, centre);
      add_outward(mesh, {ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)}, centre);
    }
  }
  mesh.vertex_attributes["height"].resize(mesh.num_vertices());
  for (std::size_t v = 0; v < mesh.num_vertices(); ++v)
    mesh.vertex_attributes["height"][v] = mesh.vertices(1, v);
  return mesh;
}

TEST(Render, SameBytesForAnyThreadCount) {
  const TriangleMesh mesh = uv_sphere(90, 180);  // 32,040 triangles
  for (const std::string color : {"shaded", "attribute:height"}) {
    RenderOptions o;
    o.width = 320;
    o.height = 240;
    o.views = 4;
    o.wireframe = true;
    std::string attr;
    o.color = *parse_color_mode(color, attr);
    o.attribute = attr;
    o.threads = 1;
    const Image one = render_png(mesh, o).image;
    o.threads = 2;
    const Image two = render_png(mesh, o).image;
    o.threads = 4;
    const Image four = render_png(mesh, o).image;
    EXPECT_EQ(one.rgb, two.rgb) << color;
    EXPECT_EQ(one.rgb, four.rgb) << color;
  }
  EXPECT_EQ(mesh_edges(mesh).edges.size(), 3 * mesh.num_triangles() / 2);
  {
    // Splats too: overlapping discs at equal depth keep the lower index in any band split.
    RenderOptions o;
    o.width = 300;
    o.height = 200;
    o.points = true;
    o.point_radius_px = 3.0;
    o.threads = 1;
    const Image one = render_png(mesh, o).image;
    o.threads = 2;
    EXPECT_EQ(one.rgb, render_png(mesh, o).image.rgb);
  }
  // A closed sphere shows no boundary and no back face in any of the four views.
  RenderOptions o;
  o.width = 320;
  o.height = 240;
  o.views = 4;
  const Image img = render_png(mesh, o).image;
  EXPECT_EQ(count_pixels(img, is_red), 0);
  EXPECT_EQ(count_pixels(img, is_back_tint), 0);
  EXPECT_TRUE(is_front_surface(img.at(80, 60)));    // front tile centre
  EXPECT_TRUE(is_front_surface(img.at(240, 180)));  // iso tile centre
}

// Decodes a PNG with plain libpng (independent of tessera's reader).
bool decode_with_libpng(const std::filesystem::path& path, int& w, int& h, std::vector<std::uint8_t>& rgb) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) return false;
  image.format = PNG_FORMAT_RGB;
  w = static_cast<int>(image.width);
  h = static_cast<int>(image.height);
  rgb.resize(PNG_IMAGE_SIZE(image));
  const bool ok = png_image_finish_read(&image, nullptr, rgb.data(), 0, nullptr) != 0;
  png_image_free(&image);
  return ok;
}

TEST(Render, PngRoundTripDecodesWithLibpng) {
  test::ScratchDir dir("tessera-render");
  RenderOptions o = front_options(97, 61);  // odd sizes catch stride bugs
  o.view = iso_view();
  const Image img = render_png(unit_cube(3), o).image;
  const auto path = dir / "cube.png";
  write_png(img, path);
  int w = 0, h = 0;
  std::vector<std::uint8_t> rgb;
  ASSERT_TRUE(decode_with_libpng(path, w, h, rgb));
  EXPECT_EQ(w, 97);
  EXPECT_EQ(h, 61);
  EXPECT_EQ(rgb, img.rgb);
  const Image back = read_png(path);
  EXPECT_EQ(back.width, 97);
  EXPECT_EQ(back.rgb, img.rgb);
  // No temporary file is left next to the output.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir.path()))
    files += entry.is_regular_file() ? 1 : 0;
  EXPECT_EQ(files, 1);
  // Errors: an unwritable folder, a file that is not a PNG.
  EXPECT_THROW(write_png(img, dir / "no-such-dir" / "x.png"), Error);
  test::write_file(dir / "bad.png", "not a png at all");
  EXPECT_THROW(read_png(dir / "bad.png"), Error);
}

TEST(Render, RejectsBadOptions) {
  const TriangleMesh cube = unit_cube();
  RenderOptions o = front_options();
  o.width = 8;
  EXPECT_THROW(render_png(cube, o), Error);
  o = front_options();
  o.views = 3;
  EXPECT_THROW(render_png(cube, o), Error);
  TriangleMesh broken = cube;
  broken.triangles.push_back({0, 1, 99});
  EXPECT_THROW(render_png(broken, front_options()), Error);
  EXPECT_THROW(render_png(TriangleMesh{}, front_options()), Error);
}

TEST(MeshEdges, MatchesBruteForceCounts) {
  std::mt19937_64 rng(11);  // seed 11: random triangle soup over 3000 vertices
  std::uniform_int_distribution<VertexIndex> pick(0, 2999);
  TriangleMesh mesh;
  mesh.vertices = Eigen::Matrix3Xd::Zero(3, 3000);
  for (int f = 0; f < 50000; ++f) mesh.triangles.push_back({pick(rng), pick(rng), pick(rng)});
  std::map<std::pair<VertexIndex, VertexIndex>, std::uint32_t> brute;
  for (const Triangle& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const VertexIndex a = t[k], b = t[(k + 1) % 3];
      if (a != b) ++brute[{std::min(a, b), std::max(a, b)}];
    }
  }
  const MeshEdges e = mesh_edges(mesh);
  ASSERT_EQ(e.edges.size(), brute.size());
  std::size_t i = 0;
  for (const auto& [key, count] : brute) {
    EXPECT_EQ(e.edges[i][0], key.first);
    EXPECT_EQ(e.edges[i][1], key.second);
    EXPECT_EQ(e.face_count[i], count);
    ++i;
  }
  // Any thread count gives the same lists (threads scatter in any order; buckets are sorted).
  const MeshEdges one = mesh_edges(mesh, 1), two = mesh_edges(mesh, 2), four = mesh_edges(mesh, 4);
  EXPECT_EQ(one.edges, two.edges);
  EXPECT_EQ(one.edges, four.edges);
  EXPECT_EQ(one.face_count, four.face_count);
  const MeshEdges cube = mesh_edges(unit_cube());
  EXPECT_EQ(cube.edges.size(), 18u);
  for (auto c : cube.face_count) EXPECT_EQ(c, 2u);
}

}  // namespace
}  // namespace tessera
