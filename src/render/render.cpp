// The headless rasterizer behind `tessera render` (issue 5). Pipeline per view:
//   project vertices (orthographic, framed) → snap to 1/256 pixel fixed point →
//   bin primitives into bands of scanlines → rasterize each band (exact integer edge
//   functions with a tie rule, so shared edges neither crack nor double-cover) into a
//   depth + primitive-id buffer → shade every pixel from its primitive (deferred) →
//   draw wireframe, boundary and non-manifold edges with a depth test → legend.
// Bands are independent and draw primitives in index order with a strict depth test, so the
// bytes do not depend on the thread count.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "core/parallel.hpp"
#include "render/render_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/render/render.hpp"

namespace tessera {

namespace {

using Eigen::Vector3d;

constexpr Rgb8 kBackground{250, 250, 250};
constexpr Rgb8 kTileSeparator{215, 215, 215};
constexpr Rgb8 kBoundaryRed{220, 20, 20};
constexpr Rgb8 kNonManifoldMagenta{225, 0, 225};
constexpr Rgb8 kWire{40, 40, 48};
constexpr Rgb8 kLegendText{30, 30, 30};
constexpr double kAmbient = 0.25;
const Vector3d kFrontColor(0.72, 0.76, 0.84);
const Vector3d kBackColor(0.96, 0.58, 0.18);
const Vector3d kNeutralGrey(0.78, 0.78, 0.78);
const Vector3d kBoundaryFaceColor(0.98, 0.62, 0.62);
const Vector3d kNonManifoldFaceColor(0.95, 0.55, 0.95);
const Vector3d kMissingValueColor(0.55, 0.55, 0.55);

constexpr std::uint32_t kNoPrimitive = 0xFFFFFFFFu;
constexpr std::uint32_t kBackBit = 0x80000000u;  // set in the id buffer for back faces
constexpr int kSubpixelBits = 8;
constexpr std::int64_t kSubpixel = 1 << kSubpixelBits;
constexpr int kBandRows = 16;

Rgb8 to_rgb8(const Vector3d& c) {
  Rgb8 out{};
  for (int k = 0; k < 3; ++k) {
    out[static_cast<std::size_t>(k)] =
        static_cast<std::uint8_t>(std::lround(std::clamp(c[k], 0.0, 1.0) * 255.0));
  }
  return out;
}

Vector3d to_unit(Rgb8 c) {
  return Vector3d(c[0], c[1], c[2]) / 255.0;
}

// floor(a / b) and ceil(a / b) for b > 0 and any sign of a.
std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}
std::int64_t ceil_div(std::int64_t a, std::int64_t b) {
  return -floor_div(-a, b);
}

// What is drawn: one mesh (triangles may be empty) or one cloud, seen through one interface.
struct Scene {
  const Eigen::Matrix3Xd* positions = nullptr;
  const Eigen::Matrix3Xd* normals = nullptr;         // per vertex/point, or nullptr
  const std::vector<Triangle>* triangles = nullptr;  // nullptr → points
  const std::vector<double>* attribute = nullptr;    // per vertex/point, or nullptr
  std::vector<std::uint8_t> face_flags;              // kBoundary mode: 1 boundary, 2 non-manifold
  std::vector<std::array<VertexIndex, 2>> boundary_edges, nonmanifold_edges, all_edges;
  double attribute_min = 0.0, attribute_max = 1.0;
};

struct Camera {
  Vector3d right, up, toward;  // toward = unit vector from the scene to the camera
};

Camera make_camera(const ViewAngles& view) {
  const double ce = std::cos(view.elevation_rad), se = std::sin(view.elevation_rad);
  const double ca = std::cos(view.azimuth_rad), sa = std::sin(view.azimuth_rad);
  Camera cam;
  cam.toward = Vector3d(ce * sa, se, ce * ca).normalized();
  // Y × toward, normalised, is (cos az, 0, −sin az) for every elevation, so the top and
  // bottom views need no special case: top (az 0) has +X right and −Z up on screen.
  cam.right = Vector3d(ca, 0.0, -sa);
  cam.up = cam.toward.cross(cam.right);
  return cam;
}

struct Viewport {
  int x0 = 0, y0 = 0, width = 0, height = 0;
};

// Per-view raster state.
struct Raster {
  int width = 0, height = 0;
  std::vector<float> depth;  // nearness (larger = closer); −inf where empty
  std::vector<std::uint32_t> id;
  std::vector<double> sx, sy;        // per vertex, viewport pixels (y down)
  std::vector<float> sz;             // per vertex nearness
  std::vector<std::int32_t> fx, fy;  // per vertex fixed point (1/256 px)
  double scale = 1.0;                // pixels per scene unit
  double depth_bias = 0.0;           // scene units a line may lie behind the surface
  std::size_t index(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x);
  }
};

void project(const Scene& scene, const Camera& cam, Raster& r) {
  const Eigen::Matrix3Xd& p = *scene.positions;
  const auto n = static_cast<std::size_t>(p.cols());
  std::vector<double> xv(n), yv(n);
  r.sz.resize(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t i = range.begin(); i != range.end(); ++i) {
                        const auto col = p.col(static_cast<Eigen::Index>(i));
                        xv[i] = col.dot(cam.right);
                        yv[i] = col.dot(cam.up);
                        r.sz[i] = static_cast<float>(col.dot(cam.toward));
                      }
                    });
  // Min/max are exact in any order, so a plain loop is as deterministic as it gets.
  double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo, y_lo = x_lo, y_hi = -x_lo;
  float z_lo = std::numeric_limits<float>::infinity(), z_hi = -z_lo;
  for (std::size_t i = 0; i < n; ++i) {
    x_lo = std::min(x_lo, xv[i]);
    x_hi = std::max(x_hi, xv[i]);
    y_lo = std::min(y_lo, yv[i]);
    y_hi = std::max(y_hi, yv[i]);
    z_lo = std::min(z_lo, r.sz[i]);
    z_hi = std::max(z_hi, r.sz[i]);
  }
  const double margin = 0.05 * std::min(r.width, r.height);
  const double ex = x_hi - x_lo, ey = y_hi - y_lo;
  const double avail_x = r.width - 2.0 * margin, avail_y = r.height - 2.0 * margin;
  double scale = 1.0;
  if (ex > 0.0 || ey > 0.0) {
    scale = std::min(ex > 0.0 ? avail_x / ex : std::numeric_limits<double>::infinity(),
                     ey > 0.0 ? avail_y / ey : std::numeric_limits<double>::infinity());
  }
  r.scale = scale;
  const double cx = 0.5 * (x_lo + x_hi), cy = 0.5 * (y_lo + y_hi);
  r.sx.resize(n);
  r.sy.resize(n);
  r.fx.resize(n);
  r.fy.resize(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t i = range.begin(); i != range.end(); ++i) {
                        r.sx[i] = 0.5 * r.width + (xv[i] - cx) * scale;
                        r.sy[i] = 0.5 * r.height - (yv[i] - cy) * scale;
                        r.fx[i] = static_cast<std::int32_t>(std::lround(r.sx[i] * kSubpixel));
                        r.fy[i] = static_cast<std::int32_t>(std::lround(r.sy[i] * kSubpixel));
                      }
                    });
  // A line on the surface may sit a little behind it at a pixel centre (the surface slopes
  // within a pixel): allow ~3 pixels of depth, or 0.5% of the depth range.
  r.depth_bias = std::max(3.0 / scale, 0.005 * static_cast<double>(z_hi - z_lo));
}

// Primitives binned into bands of kBandRows rows, in index order within each band.
struct Bins {
  std::vector<std::uint32_t> offsets;  // bands + 1
  std::vector<std::uint32_t> items;
};

template <class RowRange>
Bins bin_primitives(std::size_t count, int height, RowRange&& rows_of) {
  const int bands = (height + kBandRows - 1) / kBandRows;
  std::vector<std::int32_t> r0(count), r1(count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 8192),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t i = range.begin(); i != range.end(); ++i) rows_of(i, r0[i], r1[i]);
                    });
  Bins bins;
  bins.offsets.assign(static_cast<std::size_t>(bands) + 1, 0);
  for (std::size_t i = 0; i < count; ++i) {
    if (r0[i] > r1[i]) continue;
    for (int b = r0[i] / kBandRows; b <= r1[i] / kBandRows; ++b)
      ++bins.offsets[static_cast<std::size_t>(b) + 1];
  }
  for (int b = 0; b < bands; ++b)
    bins.offsets[static_cast<std::size_t>(b) + 1] += bins.offsets[static_cast<std::size_t>(b)];
  bins.items.resize(bins.offsets.back());
  std::vector<std::uint32_t> fill(bins.offsets.begin(), bins.offsets.end() - 1);
  for (std::size_t i = 0; i < count; ++i) {
    if (r0[i] > r1[i]) continue;
    for (int b = r0[i] / kBandRows; b <= r1[i] / kBandRows; ++b) {
      bins.items[fill[static_cast<std::size_t>(b)]++] = static_cast<std::uint32_t>(i);
    }
  }
  return bins;
}

// Rows whose pixel centres (256·y + 128 in fixed point) lie in [lo, hi], clamped to the image.
void center_rows(std::int64_t lo, std::int64_t hi, int height, std::int32_t& first, std::int32_t& last) {
  first = static_cast<std::int32_t>(std::max<std::int64_t>(0, ceil_div(lo - kSubpixel / 2, kSubpixel)));
  last =
      static_cast<std::int32_t>(std::min<std::int64_t>(height - 1, floor_div(hi - kSubpixel / 2, kSubpixel)));
}

void rasterize_triangles(const Scene& scene, Raster& r) {
  const std::vector<Triangle>& tris = *scene.triangles;
  const Bins bins =
      bin_primitives(tris.size(), r.height, [&](std::size_t f, std::int32_t& first, std::int32_t& last) {
        const Triangle& t = tris[f];
        const std::int64_t y0 = r.fy[t[0]], y1 = r.fy[t[1]], y2 = r.fy[t[2]];
        center_rows(std::min({y0, y1, y2}), std::max({y0, y1, y2}), r.height, first, last);
      });
  const int bands = static_cast<int>(bins.offsets.size()) - 1;
  tbb::parallel_for(tbb::blocked_range<int>(0, bands, 1), [&](const tbb::blocked_range<int>& band_range) {
    for (int band = band_range.begin(); band != band_range.end(); ++band) {
      const int band_lo = band * kBandRows, band_hi = std::min(r.height - 1, band_lo + kBandRows - 1);
      for (std::uint32_t k = bins.offsets[static_cast<std::size_t>(band)];
           k < bins.offsets[static_cast<std::size_t>(band) + 1]; ++k) {
        const std::uint32_t f = bins.items[k];
        const Triangle& t = tris[f];
        std::int64_t x[3], y[3];
        float z[3];
        for (int i = 0; i < 3; ++i) {
          x[i] = r.fx[t[static_cast<std::size_t>(i)]];
          y[i] = r.fy[t[static_cast<std::size_t>(i)]];
          z[i] = r.sz[t[static_cast<std::size_t>(i)]];
        }
        std::int64_t area = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
        if (area == 0) continue;  // edge-on or degenerate: covers no area
        // Screen y points down, so a face that is counter-clockwise seen from the camera
        // (a front face, by the outward-CCW convention) has negative area here.
        const bool back = area > 0;
        if (!back) {
          std::swap(x[1], x[2]);
          std::swap(y[1], y[2]);
          std::swap(z[1], z[2]);
          area = -area;
        }
        // Edge i is opposite vertex i: e_i(p) = (b − a) × (p − a) for (a, b) = (v_{i+1}, v_{i+2}).
        // Tie rule: a pixel centre exactly on an edge belongs to the triangle for which the
        // edge runs upward (dy < 0) or, when horizontal, to the right; the neighbour across the
        // edge runs it the other way, so exactly one of them owns the centre.
        std::int64_t ex[3], ey[3], bias[3];
        for (int i = 0; i < 3; ++i) {
          const int a = (i + 1) % 3, b = (i + 2) % 3;
          ex[i] = x[b] - x[a];
          ey[i] = y[b] - y[a];
          const bool owned = ey[i] < 0 || (ey[i] == 0 && ex[i] > 0);
          bias[i] = owned ? 0 : -1;
        }
        std::int32_t row_first, row_last;
        center_rows(std::min({y[0], y[1], y[2]}), std::max({y[0], y[1], y[2]}), r.height, row_first,
                    row_last);
        row_first = std::max(row_first, band_lo);
        row_last = std::min(row_last, band_hi);
        std::int32_t col_first, col_last;
        center_rows(std::min({x[0], x[1], x[2]}), std::max({x[0], x[1], x[2]}), r.width, col_first, col_last);
        if (row_first > row_last || col_first > col_last) continue;
        const double inv_area = 1.0 / static_cast<double>(area);
        const std::uint32_t stored = f | (back ? kBackBit : 0u);
        const std::int64_t px0 = static_cast<std::int64_t>(col_first) * kSubpixel + kSubpixel / 2;
        for (std::int32_t row = row_first; row <= row_last; ++row) {
          const std::int64_t py = static_cast<std::int64_t>(row) * kSubpixel + kSubpixel / 2;
          std::int64_t w[3];
          for (int i = 0; i < 3; ++i) {
            const int a = (i + 1) % 3;
            w[i] = ex[i] * (py - y[a]) - ey[i] * (px0 - x[a]) + bias[i];
          }
          const std::size_t row_base = static_cast<std::size_t>(row) * static_cast<std::size_t>(r.width);
          for (std::int32_t col = col_first; col <= col_last; ++col) {
            if ((w[0] | w[1] | w[2]) >= 0) {
              const float depth = static_cast<float>((static_cast<double>(w[0] - bias[0]) * z[0] +
                                                      static_cast<double>(w[1] - bias[1]) * z[1] +
                                                      static_cast<double>(w[2] - bias[2]) * z[2]) *
                                                     inv_area);
              const std::size_t pix = row_base + static_cast<std::size_t>(col);
              if (depth > r.depth[pix]) {
                r.depth[pix] = depth;
                r.id[pix] = stored;
              }
            }
            for (int i = 0; i < 3; ++i) w[i] -= ey[i] * kSubpixel;
          }
        }
      }
    }
  });
}

void rasterize_points(const Scene& scene, double radius, Raster& r) {
  const std::size_t n = static_cast<std::size_t>(scene.positions->cols());
  const std::int64_t rad_fixed = static_cast<std::int64_t>(std::ceil(radius * kSubpixel));
  const Bins bins = bin_primitives(n, r.height, [&](std::size_t i, std::int32_t& first, std::int32_t& last) {
    center_rows(r.fy[i] - rad_fixed, r.fy[i] + rad_fixed, r.height, first, last);
  });
  const double radius_sq = radius * radius;
  const int bands = static_cast<int>(bins.offsets.size()) - 1;
  tbb::parallel_for(tbb::blocked_range<int>(0, bands, 1), [&](const tbb::blocked_range<int>& band_range) {
    for (int band = band_range.begin(); band != band_range.end(); ++band) {
      const int band_lo = band * kBandRows, band_hi = std::min(r.height - 1, band_lo + kBandRows - 1);
      for (std::uint32_t k = bins.offsets[static_cast<std::size_t>(band)];
           k < bins.offsets[static_cast<std::size_t>(band) + 1]; ++k) {
        const std::uint32_t i = bins.items[k];
        const double cx = r.sx[i], cy = r.sy[i];
        const int row_first = std::max(band_lo, static_cast<int>(std::ceil(cy - radius - 0.5)));
        const int row_last = std::min(band_hi, static_cast<int>(std::floor(cy + radius - 0.5)));
        const int col_first = std::max(0, static_cast<int>(std::ceil(cx - radius - 0.5)));
        const int col_last = std::min(r.width - 1, static_cast<int>(std::floor(cx + radius - 0.5)));
        const float depth = r.sz[i];
        for (int row = row_first; row <= row_last; ++row) {
          const double dy = row + 0.5 - cy;
          for (int col = col_first; col <= col_last; ++col) {
            const double dx = col + 0.5 - cx;
            if (dx * dx + dy * dy > radius_sq) continue;
            const std::size_t pix = r.index(col, row);
            if (depth > r.depth[pix]) {
              r.depth[pix] = depth;
              r.id[pix] = i;
            }
          }
        }
      }
    }
  });
}

double attribute_t(const Scene& scene, double value) {
  if (scene.attribute_max > scene.attribute_min) {
    return (value - scene.attribute_min) / (scene.attribute_max - scene.attribute_min);
  }
  return 0.5;
}

Vector3d attribute_color(const Scene& scene, double value) {
  if (!std::isfinite(value)) return kMissingValueColor;
  return to_unit(viridis(attribute_t(scene, value)));
}

// Colour of one covered pixel (deferred shading; headlight, so Lambert is |n · toward|).
Vector3d shade_face(const Scene& scene, const RenderOptions& options, const Camera& cam, const Raster& r,
                    std::uint32_t stored, int col, int row) {
  const bool back = (stored & kBackBit) != 0;
  const std::uint32_t f = stored & ~kBackBit;
  const Triangle& t = (*scene.triangles)[f];
  const Eigen::Matrix3Xd& p = *scene.positions;
  Vector3d n = (p.col(t[1]) - p.col(t[0])).cross(p.col(t[2]) - p.col(t[0]));
  const double len = n.norm();
  n = len > 0.0 ? Vector3d(n / len) : cam.toward;
  const double lambert = std::abs(n.dot(cam.toward));
  const double shade = kAmbient + (1.0 - kAmbient) * lambert;
  switch (options.color) {
    case ColorMode::kNormals:
      return 0.5 * (n + Vector3d::Ones());
    case ColorMode::kBoundary: {
      const std::uint8_t flag = scene.face_flags.empty() ? 0 : scene.face_flags[f];
      const Vector3d& base = flag == 2   ? kNonManifoldFaceColor
                             : flag == 1 ? kBoundaryFaceColor
                             : back      ? kBackColor
                                         : kNeutralGrey;
      return shade * base;
    }
    case ColorMode::kAttribute: {
      // Barycentric weights at the pixel centre from the screen positions.
      const std::vector<double>& a = *scene.attribute;
      const double px = col + 0.5, py = row + 0.5;
      const double x0 = r.sx[t[0]], y0 = r.sy[t[0]], x1 = r.sx[t[1]], y1 = r.sy[t[1]], x2 = r.sx[t[2]],
                   y2 = r.sy[t[2]];
      const double area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0);
      double l1 = 1.0 / 3.0, l2 = 1.0 / 3.0;
      if (area != 0.0) {
        l1 = std::clamp(((px - x0) * (y2 - y0) - (py - y0) * (x2 - x0)) / area, 0.0, 1.0);
        l2 = std::clamp(((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)) / area, 0.0, 1.0 - l1);
      }
      const double value = (1.0 - l1 - l2) * a[t[0]] + l1 * a[t[1]] + l2 * a[t[2]];
      return (back ? 0.55 : 1.0) * shade * attribute_color(scene, value);
    }
    case ColorMode::kShaded:
      break;
  }
  return shade * (back ? kBackColor : kFrontColor);
}

Vector3d shade_point(const Scene& scene, const RenderOptions& options, const Camera& cam, const Raster& r,
                     float z_lo, float z_hi, std::uint32_t i) {
  double shade = 1.0;
  bool back = false;
  Vector3d n = Vector3d::Zero();
  if (scene.normals != nullptr) {
    n = scene.normals->col(i);
    const double len = n.norm();
    if (len > 0.0) n /= len;
    const double c = n.dot(cam.toward);
    back = c < 0.0;
    shade = kAmbient + (1.0 - kAmbient) * std::abs(c);
  } else if (z_hi > z_lo) {
    // No normals: a depth cue (nearer is brighter) keeps the shape readable.
    shade = 0.45 + 0.55 * (r.sz[i] - z_lo) / (z_hi - z_lo);
  }
  switch (options.color) {
    case ColorMode::kNormals:
      return scene.normals != nullptr ? Vector3d(0.5 * (n + Vector3d::Ones()))
                                      : Vector3d(shade * kFrontColor);
    case ColorMode::kAttribute:
      return (back ? 0.55 : 1.0) * shade * attribute_color(scene, (*scene.attribute)[i]);
    case ColorMode::kShaded:
    case ColorMode::kBoundary:
      break;
  }
  return shade * (back ? kBackColor : kFrontColor);
}

// Draws a segment between two projected vertices, visible where nothing is nearer than
// the segment by more than the depth bias. `thickness` × `thickness` pixel stamp.
void draw_segment(const Raster& r, const Viewport& vp, VertexIndex a, VertexIndex b, Rgb8 color,
                  int thickness, Image& image) {
  const double x0 = r.sx[a], y0 = r.sy[a], x1 = r.sx[b], y1 = r.sy[b];
  const double z0 = r.sz[a], z1 = r.sz[b];
  const double len = std::max(std::abs(x1 - x0), std::abs(y1 - y0));
  const int steps = std::max(1, static_cast<int>(std::ceil(len)));
  const int half = (thickness - 1) / 2;
  for (int s = 0; s <= steps; ++s) {
    const double u = static_cast<double>(s) / steps;
    const int cx = static_cast<int>(std::floor(x0 + u * (x1 - x0)));
    const int cy = static_cast<int>(std::floor(y0 + u * (y1 - y0)));
    if (cx < 0 || cy < 0 || cx >= r.width || cy >= r.height) continue;
    const std::size_t centre = r.index(cx, cy);
    const double z = z0 + u * (z1 - z0);
    if (r.id[centre] != kNoPrimitive && z < r.depth[centre] - r.depth_bias) continue;
    for (int dy = -half; dy < thickness - half; ++dy) {
      for (int dx = -half; dx < thickness - half; ++dx) {
        const int px = cx + dx, py = cy + dy;
        if (px < 0 || py < 0 || px >= r.width || py >= r.height) continue;
        const std::size_t pix = r.index(px, py);
        if (r.id[pix] != kNoPrimitive && z < r.depth[pix] - r.depth_bias) continue;
        image.set(vp.x0 + px, vp.y0 + py, color);
      }
    }
  }
}

std::size_t render_view(const Scene& scene, const RenderOptions& options, const ViewAngles& view,
                        const Viewport& vp, bool as_points, double& point_radius, Image& image) {
  const Camera cam = make_camera(view);
  Raster r;
  r.width = vp.width;
  r.height = vp.height;
  const std::size_t pixels = static_cast<std::size_t>(r.width) * static_cast<std::size_t>(r.height);
  r.depth.assign(pixels, -std::numeric_limits<float>::infinity());
  r.id.assign(pixels, kNoPrimitive);
  project(scene, cam, r);
  const std::size_t n = static_cast<std::size_t>(scene.positions->cols());
  if (as_points) {
    point_radius = options.point_radius_px;
    if (point_radius <= 0.0) {
      // About 0.7 of the expected on-screen spacing of the visible half of the points.
      point_radius =
          std::clamp(0.7 * std::sqrt(static_cast<double>(pixels) / static_cast<double>(n)), 0.75, 8.0);
    }
    rasterize_points(scene, point_radius, r);
  } else {
    rasterize_triangles(scene, r);
  }
  float z_lo = std::numeric_limits<float>::infinity(), z_hi = -z_lo;
  for (float z : r.sz) {
    z_lo = std::min(z_lo, z);
    z_hi = std::max(z_hi, z);
  }
  tbb::parallel_for(tbb::blocked_range<int>(0, r.height, 8), [&](const tbb::blocked_range<int>& rows) {
    for (int row = rows.begin(); row != rows.end(); ++row) {
      for (int col = 0; col < r.width; ++col) {
        const std::uint32_t stored = r.id[r.index(col, row)];
        if (stored == kNoPrimitive) continue;
        const Vector3d c = as_points ? shade_point(scene, options, cam, r, z_lo, z_hi, stored)
                                     : shade_face(scene, options, cam, r, stored, col, row);
        image.set(vp.x0 + col, vp.y0 + row, to_rgb8(c));
      }
    }
  });
  if (!as_points) {
    // Segments are few next to pixels and drawn in a fixed order: sequential is deterministic.
    const int min_side = std::min(r.width, r.height);
    const int thick = std::max(2, min_side / 400);
    if (options.wireframe) {
      for (const auto& e : scene.all_edges) draw_segment(r, vp, e[0], e[1], kWire, 1, image);
    }
    for (const auto& e : scene.boundary_edges) draw_segment(r, vp, e[0], e[1], kBoundaryRed, thick, image);
    for (const auto& e : scene.nonmanifold_edges)
      draw_segment(r, vp, e[0], e[1], kNonManifoldMagenta, thick, image);
  }
  // Visible primitives: those that own at least one pixel.
  std::vector<std::uint8_t> seen(as_points ? n : scene.triangles->size(), 0);
  std::size_t visible = 0;
  for (std::uint32_t stored : r.id) {
    if (stored == kNoPrimitive) continue;
    const std::uint32_t i = as_points ? stored : (stored & ~kBackBit);
    if (!seen[i]) {
      seen[i] = 1;
      ++visible;
    }
  }
  return visible;
}

void check_options(const RenderOptions& options) {
  if (options.width < 16 || options.width > 16384 || options.height < 16 || options.height > 16384) {
    throw Error(ErrorCode::kInvalidArgument, "render: image size " + std::to_string(options.width) + "x" +
                                                 std::to_string(options.height) +
                                                 " out of range (each side in [16, 16384])");
  }
  if (options.views != 1 && options.views != 4) {
    throw Error(ErrorCode::kInvalidArgument,
                "render: views must be 1 or 4, got " + std::to_string(options.views));
  }
  if (!std::isfinite(options.view.azimuth_rad) || !std::isfinite(options.view.elevation_rad)) {
    throw Error(ErrorCode::kInvalidArgument, "render: view angles must be finite");
  }
  if (!(options.point_radius_px >= 0.0) || options.point_radius_px > 256.0) {
    throw Error(ErrorCode::kInvalidArgument, "render: point radius must be in [0, 256] pixels");
  }
}

const std::vector<double>* find_attribute(const Attributes& attributes, const RenderOptions& options) {
  if (options.color != ColorMode::kAttribute) return nullptr;
  const auto it = attributes.find(options.attribute);
  if (it == attributes.end()) {
    std::string names;
    for (const auto& [name, values] : attributes) names += (names.empty() ? "" : ", ") + name;
    throw Error(ErrorCode::kInvalidArgument,
                "render: attribute '" + options.attribute +
                    "' not found (available: " + (names.empty() ? std::string("none") : names) + ")");
  }
  return &it->second;
}

RenderResult render_scene(Scene& scene, const RenderOptions& options, bool as_points) {
  report(options.progress, "render", 0.0);
  RenderResult result;
  result.rendered_points = as_points;
  if (scene.attribute != nullptr) {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (double v : *scene.attribute) {
      if (!std::isfinite(v)) continue;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    if (lo > hi) lo = hi = 0.0;  // no finite value: everything is drawn as missing
    scene.attribute_min = lo;
    scene.attribute_max = hi;
    result.attribute_min = lo;
    result.attribute_max = hi;
  }
  Image& image = result.image;
  image.width = options.width;
  image.height = options.height;
  image.rgb.resize(3 * static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height));
  for (std::size_t i = 0; i < image.rgb.size(); i += 3) {
    image.rgb[i] = kBackground[0];
    image.rgb[i + 1] = kBackground[1];
    image.rgb[i + 2] = kBackground[2];
  }
  const bool legend = options.legend && scene.attribute != nullptr;
  const int legend_width = legend ? std::max(48, options.width / 8) : 0;
  const int scene_width = options.width - legend_width;

  detail::with_threads(options.threads, [&] {
    if (options.views == 1) {
      result.primitives_drawn = render_view(scene, options, options.view, {0, 0, scene_width, options.height},
                                            as_points, result.point_radius_px, image);
    } else {
      const ViewAngles tiles[4] = {*parse_view("front"), *parse_view("side"), *parse_view("top"),
                                   options.view};
      const int half_w = scene_width / 2, half_h = options.height / 2;
      for (int k = 0; k < 4; ++k) {
        const Viewport vp{(k % 2) * half_w, (k / 2) * half_h, k % 2 == 0 ? half_w : scene_width - half_w,
                          k / 2 == 0 ? half_h : options.height - half_h};
        result.primitives_drawn +=
            render_view(scene, options, tiles[k], vp, as_points, result.point_radius_px, image);
        report(options.progress, "render", 0.2 * (k + 1));
      }
      for (int y = 0; y < options.height; ++y) image.set(half_w, y, kTileSeparator);
      for (int x = 0; x < scene_width; ++x) image.set(x, half_h, kTileSeparator);
    }
  });
  if (legend) {
    detail::draw_legend(image, scene_width, legend_width, scene.attribute_min, scene.attribute_max,
                        kLegendText);
  }
  report(options.progress, "render", 1.0);
  return result;
}

}  // namespace

ViewAngles iso_view() {
  // Looking along −(1, 1, 1): azimuth 45°, elevation atan(1/√2) ≈ 35.264°.
  return {std::numbers::pi / 4.0, std::atan(1.0 / std::sqrt(2.0))};
}

std::optional<ViewAngles> parse_view(std::string_view text) {
  constexpr double kDeg = std::numbers::pi / 180.0;
  if (text == "iso") return iso_view();
  if (text == "front") return ViewAngles{0.0, 0.0};
  if (text == "side") return ViewAngles{90.0 * kDeg, 0.0};
  if (text == "top") return ViewAngles{0.0, 90.0 * kDeg};
  const auto comma = text.find(',');
  if (comma == std::string_view::npos) return std::nullopt;
  const std::string az_text(text.substr(0, comma)), el_text(text.substr(comma + 1));
  try {
    std::size_t used_az = 0, used_el = 0;
    const double az = std::stod(az_text, &used_az);
    const double el = std::stod(el_text, &used_el);
    if (used_az != az_text.size() || used_el != el_text.size() || !std::isfinite(az) || !std::isfinite(el) ||
        el < -90.0 || el > 90.0) {
      return std::nullopt;
    }
    return ViewAngles{az * kDeg, el * kDeg};
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

std::optional<ColorMode> parse_color_mode(std::string_view text, std::string& attribute) {
  if (text == "shaded") return ColorMode::kShaded;
  if (text == "normals") return ColorMode::kNormals;
  if (text == "boundary") return ColorMode::kBoundary;
  constexpr std::string_view kPrefix = "attribute:";
  if (text.size() > kPrefix.size() && text.substr(0, kPrefix.size()) == kPrefix) {
    attribute = std::string(text.substr(kPrefix.size()));
    return ColorMode::kAttribute;
  }
  return std::nullopt;
}

RenderResult render_png(const TriangleMesh& mesh, const RenderOptions& options) {
  check_options(options);
  validate(mesh, "render: mesh");
  if (mesh.num_vertices() == 0) throw Error(ErrorCode::kDegenerate, "render: mesh has no vertices");
  if (mesh.num_triangles() >= kBackBit || mesh.num_vertices() >= kNoPrimitive) {
    throw Error(ErrorCode::kInvalidArgument, "render: too many triangles or vertices");
  }
  Scene scene;
  scene.positions = &mesh.vertices;
  scene.normals = mesh.has_normals() ? &mesh.normals : nullptr;
  scene.attribute = find_attribute(mesh.vertex_attributes, options);
  const bool as_points = options.points || mesh.triangles.empty();
  RenderResult result;
  if (!as_points) {
    scene.triangles = &mesh.triangles;
    MeshEdges edges = mesh_edges(mesh, options.threads);
    for (std::size_t e = 0; e < edges.edges.size(); ++e) {
      if (edges.face_count[e] == 1) scene.boundary_edges.push_back(edges.edges[e]);
      if (edges.face_count[e] >= 3) scene.nonmanifold_edges.push_back(edges.edges[e]);
    }
    if (!options.draw_boundary) {
      scene.boundary_edges.clear();
      scene.nonmanifold_edges.clear();
    }
    if (options.color == ColorMode::kBoundary) {
      // Flag the faces that touch a boundary (1) or non-manifold (2) edge; vertex-pair
      // lookups go through the sorted edge list.
      scene.face_flags.assign(mesh.triangles.size(), 0);
      for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
        const Triangle& t = mesh.triangles[f];
        for (int k = 0; k < 3; ++k) {
          const VertexIndex a = t[static_cast<std::size_t>(k)], b = t[static_cast<std::size_t>((k + 1) % 3)];
          if (a == b) continue;
          const std::array<VertexIndex, 2> key{std::min(a, b), std::max(a, b)};
          const auto it = std::lower_bound(edges.edges.begin(), edges.edges.end(), key);
          const std::uint32_t count = edges.face_count[static_cast<std::size_t>(it - edges.edges.begin())];
          if (count >= 3)
            scene.face_flags[f] = 2;
          else if (count == 1 && scene.face_flags[f] == 0)
            scene.face_flags[f] = 1;
        }
      }
    }
    if (options.wireframe) scene.all_edges = std::move(edges.edges);
    result = render_scene(scene, options, false);
    result.boundary_edges = 0;
    result.nonmanifold_edges = 0;
    for (std::uint32_t c : edges.face_count) {
      result.boundary_edges += c == 1 ? 1 : 0;
      result.nonmanifold_edges += c >= 3 ? 1 : 0;
    }
    return result;
  }
  return render_scene(scene, options, true);
}

RenderResult render_png(const PointCloud& cloud, const RenderOptions& options) {
  check_options(options);
  validate(cloud, "render: point cloud");
  if (cloud.empty()) throw Error(ErrorCode::kDegenerate, "render: point cloud is empty");
  if (cloud.size() >= kNoPrimitive) throw Error(ErrorCode::kInvalidArgument, "render: too many points");
  Scene scene;
  scene.positions = &cloud.positions;
  scene.normals = cloud.has_normals() ? &cloud.normals : nullptr;
  scene.attribute = find_attribute(cloud.attributes, options);
  return render_scene(scene, options, true);
}

}  // namespace tessera
