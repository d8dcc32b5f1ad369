// truth_mesh: fine tessellations with the shapes' exact topology. Parametric shapes are
// tessellated as grids over their parameter domains with seams identified by vertex keys;
// round closed shapes use a subdivided octahedron; the double torus uses marching
// tetrahedra with vertices projected onto the implicit surface.

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <string>
#include <unordered_map>

#include "synth/synth_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace {

using Eigen::Vector3d;
using synth_detail::MeshBuilder;
using synth_detail::Patch;
using synth_detail::PatchEval;

int at_least(double x, int lo) {
  return std::max(lo, static_cast<int>(std::lround(x)));
}

enum class Seam : std::uint8_t { kNone, kPeriodicU, kPeriodicUV, kMobius };

// Grid over the patch's rectangle, nu × nv cells, two triangles per cell, oriented along
// the patch normal. Seams are closed by mapping the last row/column of keys onto the first
// (for the Möbius strip with the twist v → −v).
void add_grid(const Patch& patch, int nu, int nv, Seam seam, std::int64_t tag, MeshBuilder& builder) {
  const auto param = [&](int i, int j) {
    return std::pair{patch.u0 + (patch.u1 - patch.u0) * i / nu, patch.v0 + (patch.v1 - patch.v0) * j / nv};
  };
  const auto vertex = [&](int i, int j) {
    const auto [u, v] = param(i, j);
    int ki = i, kj = j;
    if (seam != Seam::kNone && i == nu) {
      ki = 0;
      if (seam == Seam::kMobius) kj = nv - j;
    }
    if (seam == Seam::kPeriodicUV && kj == nv) kj = 0;
    // The seam's vertex is evaluated at its canonical parameters, so both sides agree.
    const auto [cu, cv] = param(ki, kj);
    (void)u;
    (void)v;
    const PatchEval e = patch.eval(cu, cv);
    return builder.vertex({tag, ki, kj, 0}, e.p, e.n);
  };
  // Orientation: compare the grid's (u, v) order with the patch normal in the middle.
  const auto [um, vm] = param(nu / 2, nv / 2);
  const double du = 1e-6 * (patch.u1 - patch.u0), dv = 1e-6 * (patch.v1 - patch.v0);
  const PatchEval centre = patch.eval(um, vm);
  const Vector3d xu = patch.eval(um + du, vm).p - centre.p, xv = patch.eval(um, vm + dv).p - centre.p;
  const bool flip = xu.cross(xv).dot(centre.n) < 0.0;
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const VertexIndex a = vertex(i, j), b = vertex(i + 1, j), c = vertex(i + 1, j + 1),
                        d = vertex(i, j + 1);
      if (flip) {
        builder.triangle(a, c, b);
        builder.triangle(a, d, c);
      } else {
        builder.triangle(a, b, c);
        builder.triangle(a, c, d);
      }
    }
  }
}

// Octahedron with every face split into N² triangles; lattice points (i, j, k) with
// |i| + |j| + |k| = N are the keys. `upper_only` keeps the faces with z ≥ 0.
void add_octahedron_sphere(int big_n, bool upper_only, const Vector3d& axes, MeshBuilder& builder) {
  const auto vertex = [&](int i, int j, int k) {
    const Vector3d s = Vector3d(i, j, k).normalized();
    const Vector3d g(s.x() / axes.x(), s.y() / axes.y(), s.z() / axes.z());
    return builder.vertex({0, i, j, k}, s.cwiseProduct(axes), g.normalized());
  };
  for (int sz : {1, -1}) {
    if (upper_only && sz < 0) continue;
    for (int sy : {1, -1}) {
      for (int sx : {1, -1}) {
        const auto v = [&](int i, int j) { return vertex(sx * i, sy * j, sz * (big_n - i - j)); };
        const auto tri = [&](VertexIndex a, VertexIndex b, VertexIndex c) {
          // Convex and centred: outward iff the face normal points away from the origin.
          const Vector3d pa = builder.position(a), pb = builder.position(b), pc = builder.position(c);
          if ((pb - pa).cross(pc - pa).dot(pa + pb + pc) >= 0.0) {
            builder.triangle(a, b, c);
          } else {
            builder.triangle(a, c, b);
          }
        };
        for (int i = 0; i < big_n; ++i) {
          for (int j = 0; i + j < big_n; ++j) {
            tri(v(i, j), v(i + 1, j), v(i, j + 1));
            if (i + j + 2 <= big_n) tri(v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
          }
        }
      }
    }
  }
}

// Adds triangle (a, b, c) with its normal along +z.
void add_up_triangle(MeshBuilder& builder, VertexIndex a, VertexIndex b, VertexIndex c) {
  const Vector3d pa = builder.position(a), pb = builder.position(b), pc = builder.position(c);
  if ((pb - pa).cross(pc - pa).z() >= 0.0) {
    builder.triangle(a, b, c);
  } else {
    builder.triangle(a, c, b);
  }
}

// Unit disc in z = 0 as concentric rings: ring k (radius k/N) has 6k vertices, so the
// triangles are close to equilateral; the outer ring lies exactly on the unit circle.
void add_disc(int rings, MeshBuilder& builder) {
  const auto vertex = [&](int k, int i) {
    const int count = std::max(1, 6 * k);
    i %= count;
    const double r = static_cast<double>(k) / rings, a = synth_detail::kTwoPi * i / count;
    return builder.vertex({0, k, i, 0}, Vector3d(r * std::cos(a), r * std::sin(a), 0.0), Vector3d::UnitZ());
  };
  for (int k = 1; k <= rings; ++k) {
    // Zip ring k − 1 (6(k − 1) vertices) with ring k (6k) by angle: advance on whichever
    // ring's next vertex comes first.
    const int inner = std::max(1, 6 * (k - 1)), outer = 6 * k;
    int i = 0, j = 0;
    while (i < (k == 1 ? 0 : inner) || j < outer) {
      const double next_inner = k == 1 ? 2.0 : static_cast<double>(i + 1) / inner;
      const double next_outer = static_cast<double>(j + 1) / outer;
      if (j < outer && (next_outer <= next_inner || i >= inner)) {
        add_up_triangle(builder, vertex(k - 1, i), vertex(k, j), vertex(k, j + 1));
        ++j;
      } else {
        add_up_triangle(builder, vertex(k - 1, i), vertex(k, j), vertex(k - 1, i + 1));
        ++i;
      }
    }
  }
}

// The square [-1, 1]² as four unit cells on a lattice of spacing 1/m. Three cells carry a
// round hole: their annulus is the straight blend between the hole circle and the cell's
// square outline, whose vertices are shared lattice points.
void add_plane_with_holes(int m, MeshBuilder& builder) {
  struct Hole {
    double cx, cy, r;
  };
  constexpr Hole kHoles[3] = {{-0.5, -0.5, 0.3}, {0.5, -0.5, 0.2}, {-0.5, 0.5, 0.25}};
  const auto lattice = [&](int gx, int gy) {
    return builder.vertex(
        {-1, gx, gy, 0},
        Vector3d(-1.0 + static_cast<double>(gx) / m, -1.0 + static_cast<double>(gy) / m, 0.0),
        Vector3d::UnitZ());
  };
  // The hole-free cell [0, 1]².
  for (int i = m; i < 2 * m; ++i) {
    for (int j = m; j < 2 * m; ++j) {
      const VertexIndex a = lattice(i, j), b = lattice(i + 1, j), c = lattice(i + 1, j + 1),
                        d = lattice(i, j + 1);
      add_up_triangle(builder, a, b, c);
      add_up_triangle(builder, a, c, d);
    }
  }
  for (int h = 0; h < 3; ++h) {
    const Hole hole = kHoles[h];
    // Lattice coordinates of the cell's lower-left corner.
    const int gx0 = static_cast<int>(std::lround((hole.cx - 0.5 + 1.0) * m));
    const int gy0 = static_cast<int>(std::lround((hole.cy - 0.5 + 1.0) * m));
    const int ring = 4 * m;
    // Counter-clockwise outline position k ∈ [0, 4m) → lattice point.
    const auto outline = [&](int k) {
      k %= ring;
      if (k < m) return std::pair{gx0 + k, gy0};
      if (k < 2 * m) return std::pair{gx0 + m, gy0 + (k - m)};
      if (k < 3 * m) return std::pair{gx0 + m - (k - 2 * m), gy0 + m};
      return std::pair{gx0, gy0 + m - (k - 3 * m)};
    };
    const int layers = std::max(2, static_cast<int>(std::ceil(m * (0.6 - hole.r))));
    const Vector3d c(hole.cx, hole.cy, 0.0);
    const auto vertex = [&](int k, int l) {
      const auto [gx, gy] = outline(k);
      if (l == layers) return lattice(gx, gy);
      const Vector3d q(-1.0 + static_cast<double>(gx) / m, -1.0 + static_cast<double>(gy) / m, 0.0);
      const Vector3d on_circle = c + hole.r * (q - c).normalized();
      const double s = static_cast<double>(l) / layers;
      return builder.vertex({h + 1, k % ring, l, 0}, on_circle + s * (q - on_circle), Vector3d::UnitZ());
    };
    for (int k = 0; k < ring; ++k) {
      for (int l = 0; l < layers; ++l) {
        const VertexIndex a = vertex(k, l), b = vertex(k + 1, l), cc = vertex(k + 1, l + 1),
                          d = vertex(k, l + 1);
        add_up_triangle(builder, a, b, cc);
        add_up_triangle(builder, a, cc, d);
      }
    }
  }
}

// The cube [-h, h]³: each face an m × m grid on the lattice {0..m}³ of the cube's surface.
void add_cube(int m, MeshBuilder& builder) {
  constexpr double kHalf = 0.8;
  for (int axis = 0; axis < 3; ++axis) {
    for (int side : {0, 1}) {
      Vector3d normal = Vector3d::Zero();
      normal[axis] = side == 1 ? 1.0 : -1.0;
      const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
      const auto vertex = [&](int i, int j) {
        std::array<int, 3> idx{};
        idx[static_cast<std::size_t>(axis)] = side * m;
        idx[static_cast<std::size_t>(a1)] = i;
        idx[static_cast<std::size_t>(a2)] = j;
        const Vector3d p(-kHalf + 2.0 * kHalf * idx[0] / m, -kHalf + 2.0 * kHalf * idx[1] / m,
                         -kHalf + 2.0 * kHalf * idx[2] / m);
        // A vertex on an edge or corner gets the normal of the first face that made it.
        return builder.vertex({0, idx[0], idx[1], idx[2]}, p, normal);
      };
      for (int i = 0; i < m; ++i) {
        for (int j = 0; j < m; ++j) {
          const VertexIndex a = vertex(i, j), b = vertex(i + 1, j), c = vertex(i + 1, j + 1),
                            d = vertex(i, j + 1);
          const Vector3d pa = builder.position(a), pb = builder.position(b), pc = builder.position(c);
          if ((pb - pa).cross(pc - pa).dot(normal) >= 0.0) {
            builder.triangle(a, b, c);
            builder.triangle(a, c, d);
          } else {
            builder.triangle(a, c, b);
            builder.triangle(a, d, c);
          }
        }
      }
    }
  }
}

double knot_length() {
  double len = 0.0;
  constexpr int kSteps = 4096;
  for (int i = 0; i < kSteps; ++i) {
    len += (synth_detail::knot_curve(synth_detail::kTwoPi * (i + 1) / kSteps) -
            synth_detail::knot_curve(synth_detail::kTwoPi * i / kSteps))
               .norm();
  }
  return len;
}

// Grid dimensions nu × nv with 2·nu·nv ≈ faces and cells roughly square for lengths
// len_u × len_v.
std::pair<int, int> grid_dims(double faces, double len_u, double len_v, int min_u, int min_v) {
  const int nu = at_least(std::sqrt(0.5 * faces * len_u / len_v), min_u);
  const int nv = at_least(0.5 * faces / nu, min_v);
  return {nu, nv};
}

}  // namespace

namespace synth_detail {

TriangleMesh double_torus_mesh(double h) {
  // Box containing the surface with a margin of ≥ one cell (f > 0 on its boundary).
  const Vector3d lo(-1.2, -0.7, -0.32), hi(1.2, 0.7, 0.32);
  const Eigen::Vector3i dims = ((hi - lo) / h).array().ceil().cast<int>();
  const int nx = dims.x() + 1, ny = dims.y() + 1, nz = dims.z() + 1;  // grid points
  const auto gid = [&](int i, int j, int k) {
    return static_cast<std::int64_t>((static_cast<std::int64_t>(k) * ny + j) * nx + i);
  };
  const auto gpos = [&](int i, int j, int k) { return Vector3d(lo + h * Vector3d(i, j, k)); };
  std::vector<double> value(static_cast<std::size_t>(nx) * ny * nz);
  for (int k = 0; k < nz; ++k) {
    for (int j = 0; j < ny; ++j) {
      for (int i = 0; i < nx; ++i) {
        const double f = double_torus_f(gpos(i, j, k), nullptr);
        // Zero counts as outside, so every edge crossing has one strictly negative end.
        value[static_cast<std::size_t>(gid(i, j, k))] = f;
      }
    }
  }
  std::vector<Vector3d> positions;
  std::unordered_map<std::int64_t, VertexIndex> edge_vertex;
  std::vector<Triangle> triangles;
  const std::int64_t total = static_cast<std::int64_t>(nx) * ny * nz;
  const auto edge_point = [&](std::int64_t a, std::int64_t b, const Vector3d& pa, const Vector3d& pb) {
    const std::int64_t key = std::min(a, b) * total + std::max(a, b);
    auto [it, inserted] = edge_vertex.try_emplace(key, static_cast<VertexIndex>(positions.size()));
    if (inserted) {
      const double fa = value[static_cast<std::size_t>(a)], fb = value[static_cast<std::size_t>(b)];
      const double t = fa / (fa - fb);
      positions.push_back(pa + t * (pb - pa));
    }
    return it->second;
  };
  // Kuhn triangulation: 6 tetrahedra along the cube diagonal 0 → 7, the same in every cube
  // so neighbouring cubes share faces. Corner bit 1 = +x, 2 = +y, 4 = +z.
  constexpr int kTets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7},
                               {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
  for (int k = 0; k + 1 < nz; ++k) {
    for (int j = 0; j + 1 < ny; ++j) {
      for (int i = 0; i + 1 < nx; ++i) {
        std::int64_t corner_id[8];
        Vector3d corner_pos[8];
        Eigen::Vector3i corner_off[8];
        bool any_in = false, any_out = false;
        for (int c = 0; c < 8; ++c) {
          const int di = c & 1, dj = (c >> 1) & 1, dk = (c >> 2) & 1;
          corner_id[c] = gid(i + di, j + dj, k + dk);
          corner_pos[c] = gpos(i + di, j + dj, k + dk);
          corner_off[c] = Eigen::Vector3i(di, dj, dk);
          (value[static_cast<std::size_t>(corner_id[c])] < 0.0 ? any_in : any_out) = true;
        }
        if (!any_in || !any_out) continue;
        for (const auto& tet : kTets) {
          int in[4], out[4], n_in = 0, n_out = 0;
          for (int t = 0; t < 4; ++t) {
            (value[static_cast<std::size_t>(corner_id[tet[t]])] < 0.0 ? in[n_in++] : out[n_out++]) = tet[t];
          }
          if (n_in == 0 || n_out == 0) continue;
          const auto ep = [&](int a, int b) {
            return edge_point(corner_id[a], corner_id[b], corner_pos[a], corner_pos[b]);
          };
          // Orientation from exact integer offsets: the surface normal must point from the
          // inside corners to the outside ones.
          const auto orient = [&](const Eigen::Vector3d& q0, const Eigen::Vector3d& q1,
                                  const Eigen::Vector3d& q2, const Eigen::Vector3d& dir) {
            return (q1 - q0).cross(q2 - q0).dot(dir) > 0.0;
          };
          const auto off = [&](int c) { return corner_off[c].cast<double>(); };
          const auto mid = [&](int a, int b) { return Vector3d(0.5 * (off(a) + off(b))); };
          if (n_in == 1 || n_out == 1) {
            const bool single_in = n_in == 1;
            const int apex = single_in ? in[0] : out[0];
            const int* others = single_in ? out : in;
            const Vector3d q0 = mid(apex, others[0]), q1 = mid(apex, others[1]), q2 = mid(apex, others[2]);
            const Vector3d centre_others = (off(others[0]) + off(others[1]) + off(others[2])) / 3.0;
            const Vector3d dir =
                single_in ? Vector3d(centre_others - off(apex)) : Vector3d(off(apex) - centre_others);
            const VertexIndex a = ep(apex, others[0]), b = ep(apex, others[1]), c = ep(apex, others[2]);
            if (orient(q0, q1, q2, dir)) {
              triangles.push_back({a, b, c});
            } else {
              triangles.push_back({a, c, b});
            }
          } else {
            // Two in, two out: the quad (i0o0, i0o1, i1o1, i1o0) is a cycle of tet edges.
            const Vector3d q0 = mid(in[0], out[0]), q1 = mid(in[0], out[1]), q2 = mid(in[1], out[1]),
                           q3 = mid(in[1], out[0]);
            const Vector3d dir = off(out[0]) + off(out[1]) - off(in[0]) - off(in[1]);
            VertexIndex quad[4] = {ep(in[0], out[0]), ep(in[0], out[1]), ep(in[1], out[1]),
                                   ep(in[1], out[0])};
            if (!orient(q0, q1, q2, dir)) std::swap(quad[1], quad[3]);
            (void)q3;
            triangles.push_back({quad[0], quad[1], quad[2]});
            triangles.push_back({quad[0], quad[2], quad[3]});
          }
        }
      }
    }
  }
  // Marching tetrahedra leave slivers where the surface passes near grid points. A few
  // rounds of umbrella smoothing, each followed by projection onto f = 0, even them out
  // without changing the connectivity (hence the topology).
  std::vector<std::vector<VertexIndex>> ring(positions.size());
  for (const Triangle& t : triangles) {
    for (int e = 0; e < 3; ++e) {
      ring[t[static_cast<std::size_t>(e)]].push_back(t[static_cast<std::size_t>((e + 1) % 3)]);
      ring[t[static_cast<std::size_t>(e)]].push_back(t[static_cast<std::size_t>((e + 2) % 3)]);
    }
  }
  for (auto& r : ring) {
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
  }
  for (Vector3d& p : positions) p = project_double_torus(p);
  std::vector<Vector3d> next(positions.size());
  for (int round = 0; round < 4; ++round) {
    for (std::size_t v = 0; v < positions.size(); ++v) {
      Vector3d centroid = Vector3d::Zero();
      for (VertexIndex w : ring[v]) centroid += positions[w];
      centroid /= static_cast<double>(ring[v].size());
      // Move only tangentially, then project: keeps the vertex on the surface.
      const Vector3d n = double_torus_normal(positions[v]);
      const Vector3d step = centroid - positions[v];
      next[v] = project_double_torus(positions[v] + step - step.dot(n) * n);
    }
    positions.swap(next);
  }
  TriangleMesh mesh;
  mesh.vertices.resize(3, static_cast<Eigen::Index>(positions.size()));
  mesh.normals.resize(3, static_cast<Eigen::Index>(positions.size()));
  for (std::size_t v = 0; v < positions.size(); ++v) {
    const Vector3d p = positions[v];
    mesh.vertices.col(static_cast<Eigen::Index>(v)) = p;
    mesh.normals.col(static_cast<Eigen::Index>(v)) = double_torus_normal(p);
  }
  mesh.triangles = std::move(triangles);
  return mesh;
}

const TriangleMesh& double_torus_sampling_mesh() {
  static const TriangleMesh mesh = double_torus_mesh(0.0125);
  return mesh;
}

}  // namespace synth_detail

TriangleMesh truth_mesh(Shape shape, const TruthOptions& options) {
  if (options.target_faces < 100) {
    throw Error(ErrorCode::kInvalidArgument, "truth_mesh: target_faces must be at least 100 (got " +
                                                 std::to_string(options.target_faces) + ")");
  }
  const double faces = static_cast<double>(options.target_faces);
  MeshBuilder builder;
  const std::vector<Patch> patches = synth_detail::shape_patches(shape);
  switch (shape) {
    case Shape::kSphere:
      add_octahedron_sphere(at_least(std::sqrt(faces / 8.0), 2), false, Vector3d(1, 1, 1), builder);
      break;
    case Shape::kEllipsoid:
      add_octahedron_sphere(at_least(std::sqrt(faces / 8.0), 2), false, Vector3d(1, 0.7, 0.5), builder);
      break;
    case Shape::kHemisphere:
      add_octahedron_sphere(at_least(std::sqrt(faces / 4.0), 2), true, Vector3d(1, 1, 1), builder);
      break;
    case Shape::kTorus: {
      const auto [nu, nv] = grid_dims(faces, 0.7, 0.3, 6, 3);
      add_grid(patches.front(), nu, nv, Seam::kPeriodicUV, 0, builder);
      break;
    }
    case Shape::kThreeRings: {
      const auto [nu, nv] = grid_dims(faces / 3.0, 0.4, 0.08, 6, 3);
      for (std::size_t r = 0; r < patches.size(); ++r) {
        add_grid(patches[r], nu, nv, Seam::kPeriodicUV, static_cast<std::int64_t>(r), builder);
      }
      break;
    }
    case Shape::kKnottedTorus: {
      const auto [nu, nv] =
          grid_dims(faces, knot_length(), synth_detail::kTwoPi * synth_detail::kKnotTube, 12, 3);
      add_grid(patches.front(), nu, nv, Seam::kPeriodicUV, 0, builder);
      break;
    }
    case Shape::kOpenCylinder: {
      const auto [nu, nv] = grid_dims(faces, synth_detail::kPi, 2.0, 3, 1);
      add_grid(patches.front(), nu, nv, Seam::kPeriodicU, 0, builder);
      break;
    }
    case Shape::kMobius: {
      const auto [nu, nv] = grid_dims(faces, synth_detail::kTwoPi * 0.7, 0.6, 6, 1);
      add_grid(patches.front(), nu, nv, Seam::kMobius, 0, builder);
      break;
    }
    case Shape::kDisc:
      add_disc(at_least(std::sqrt(faces / 6.0), 2), builder);
      break;
    case Shape::kPlaneWithHoles:
      // 2m² faces in the open cell and 8m·⌈m(0.6 − r)⌉ in each holed cell: ≈ 10.4 m².
      add_plane_with_holes(at_least(std::sqrt(faces / 10.4), 4), builder);
      break;
    case Shape::kCube:
      add_cube(at_least(std::sqrt(faces / 12.0), 1), builder);
      break;
    case Shape::kDoubleTorus: {
      // Marching tetrahedra give about 8.6 triangles per h² per unit of the area ≈ 6 (measured).
      const double h = std::sqrt(8.6 * 6.0 / faces);
      return synth_detail::double_torus_mesh(std::clamp(h, 0.002, 0.2));
    }
  }
  return builder.finish();
}

}  // namespace tessera
