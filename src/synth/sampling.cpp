// sample_shape: area-uniform candidates by rejection on each parametrisation's area
// element, optionally thinned by curvature (rejection) or by weighted sample elimination
// (blue noise), then displaced along the normal for noise.

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <string>

#include "synth/synth_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace {

using Eigen::Vector3d;
using synth_detail::Patch;
using synth_detail::PatchEval;
using synth_detail::Rng;

struct SurfaceSample {
  Vector3d p;
  Vector3d n;
};

constexpr double kCurvatureScale = 0.5;  // w = 1 + (kCurvatureScale κ)²
constexpr double kCurvatureCap = 100.0;  // density ratio cap
constexpr std::size_t kBlueNoiseOversampling = 4;

double curvature_weight(double curvature_sq) {
  return std::min(1.0 + kCurvatureScale * kCurvatureScale * curvature_sq, kCurvatureCap);
}

// Draws area-uniform points of one shape and, on request, their curvature weights.
class UniformSampler {
 public:
  explicit UniformSampler(Shape shape) : shape_(shape), patches_(synth_detail::shape_patches(shape)) {
    if (shape_ == Shape::kDoubleTorus) {
      const TriangleMesh& mesh = synth_detail::double_torus_sampling_mesh();
      cumulative_.reserve(mesh.triangles.size());
      double total = 0.0;
      for (const Triangle& t : mesh.triangles) {
        const Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
        total += 0.5 * (b - a).cross(c - a).norm();
        cumulative_.push_back(total);
      }
      area_ = total;
    } else {
      double total = 0.0;
      for (const Patch& patch : patches_) {
        total += patch.weight;
        cumulative_.push_back(total);
      }
      // Area by the midpoint rule on each patch (used only for the blue-noise radius).
      area_ = 0.0;
      constexpr int kGrid = 256;
      for (const Patch& patch : patches_) {
        const double du = (patch.u1 - patch.u0) / kGrid, dv = (patch.v1 - patch.v0) / kGrid;
        double sum = 0.0;
        for (int i = 0; i < kGrid; ++i) {
          for (int j = 0; j < kGrid; ++j) {
            const double u = patch.u0 + (i + 0.5) * du, v = patch.v0 + (j + 0.5) * dv;
            if (patch.keep && !patch.keep(u, v)) continue;
            sum += patch.eval(u, v).area_element;
          }
        }
        area_ += sum * du * dv;
      }
    }
  }

  double area() const { return area_; }

  /// One area-uniform point; `curvature_sq` receives κ₁² + κ₂² when non-null.
  SurfaceSample draw(Rng& rng, double* curvature_sq) const {
    if (shape_ == Shape::kDoubleTorus) return draw_double_torus(rng, curvature_sq);
    const Patch& patch = patches_[pick(rng.uniform())];
    for (;;) {
      const double u = rng.uniform(patch.u0, patch.u1);
      const double v = rng.uniform(patch.v0, patch.v1);
      const double accept = rng.uniform() * patch.area_element_max;
      if (patch.keep && !patch.keep(u, v)) continue;
      const PatchEval e = patch.eval(u, v);
      if (accept >= e.area_element) continue;
      if (curvature_sq != nullptr) {
        *curvature_sq = patch.curvature_sq ? patch.curvature_sq(u, v, e.p)
                                           : synth_detail::finite_difference_curvature_sq(patch, u, v);
      }
      return {e.p, e.n};
    }
  }

  /// Upper bound of the curvature weight over the shape (sampled on a grid, 5% margin).
  double max_curvature_weight() const {
    double best = 1.0;
    if (shape_ == Shape::kDoubleTorus) {
      const TriangleMesh& mesh = synth_detail::double_torus_sampling_mesh();
      for (Eigen::Index i = 0; i < mesh.vertices.cols(); ++i) {
        best =
            std::max(best, curvature_weight(synth_detail::double_torus_curvature_sq(mesh.vertices.col(i))));
      }
    } else {
      constexpr int kGrid = 200;
      for (const Patch& patch : patches_) {
        for (int i = 0; i <= kGrid; ++i) {
          for (int j = 0; j <= kGrid; ++j) {
            const double u = patch.u0 + (patch.u1 - patch.u0) * i / kGrid;
            const double v = patch.v0 + (patch.v1 - patch.v0) * j / kGrid;
            const PatchEval e = patch.eval(u, v);
            const double curvature_sq = patch.curvature_sq
                                            ? patch.curvature_sq(u, v, e.p)
                                            : synth_detail::finite_difference_curvature_sq(patch, u, v);
            best = std::max(best, curvature_weight(curvature_sq));
          }
        }
      }
    }
    return std::min(1.05 * best, kCurvatureCap);
  }

 private:
  std::size_t pick(double x) const {
    const double target = x * cumulative_.back();
    const auto it = std::upper_bound(cumulative_.begin(), cumulative_.end(), target);
    return std::min(static_cast<std::size_t>(it - cumulative_.begin()), cumulative_.size() - 1);
  }

  // A point of a fine tessellation chosen by area, projected onto f = 0 (its density is
  // area-uniform up to the O(h²) area distortion of the projection).
  SurfaceSample draw_double_torus(Rng& rng, double* curvature_sq) const {
    const TriangleMesh& mesh = synth_detail::double_torus_sampling_mesh();
    const Triangle& t = mesh.triangles[pick(rng.uniform())];
    double s = rng.uniform(), r = rng.uniform();
    if (s + r > 1.0) {
      s = 1.0 - s;
      r = 1.0 - r;
    }
    const Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
    const Vector3d p = synth_detail::project_double_torus(a + s * (b - a) + r * (c - a));
    if (curvature_sq != nullptr) *curvature_sq = synth_detail::double_torus_curvature_sq(p);
    return {p, synth_detail::double_torus_normal(p)};
  }

  Shape shape_;
  std::vector<Patch> patches_;
  std::vector<double> cumulative_;
  double area_ = 0.0;
};

// An indexed binary max-heap over weights, ties broken by the lower index first.
class WeightHeap {
 public:
  explicit WeightHeap(const std::vector<double>& weights) : w_(weights) {
    heap_.resize(w_.size());
    pos_.resize(w_.size());
    for (std::size_t i = 0; i < w_.size(); ++i) heap_[i] = static_cast<std::uint32_t>(i);
    for (std::size_t i = 0; i < heap_.size(); ++i) pos_[heap_[i]] = i;
    for (std::size_t i = heap_.size() / 2; i-- > 0;) sift_down(i);
  }
  std::uint32_t pop() {
    const std::uint32_t top = heap_[0];
    move(heap_.size() - 1, 0);
    heap_.pop_back();
    if (!heap_.empty()) sift_down(0);
    return top;
  }
  void decrease(std::uint32_t item, double weight) {
    w_[item] = weight;
    sift_down(pos_[item]);
  }
  double weight(std::uint32_t item) const { return w_[item]; }

 private:
  bool above(std::uint32_t a, std::uint32_t b) const { return w_[a] > w_[b] || (w_[a] == w_[b] && a < b); }
  void move(std::size_t from, std::size_t to) {
    heap_[to] = heap_[from];
    pos_[heap_[to]] = to;
  }
  void sift_down(std::size_t i) {
    const std::uint32_t item = heap_[i];
    for (;;) {
      std::size_t best = i;
      std::uint32_t best_item = item;
      for (std::size_t c = 2 * i + 1; c <= 2 * i + 2 && c < heap_.size(); ++c) {
        if (above(heap_[c], best_item)) {
          best = c;
          best_item = heap_[c];
        }
      }
      if (best == i) break;
      move(best, i);
      i = best;
    }
    heap_[i] = item;
    pos_[item] = i;
  }
  std::vector<double> w_;
  std::vector<std::uint32_t> heap_;
  std::vector<std::size_t> pos_;
};

// Weighted sample elimination (Yuksel 2015, "Sample Elimination for Generating Poisson Disk
// Sample Sets", §3–4): each candidate carries w_i = Σ_j (1 − d̂_ij / 2r_max)^8 over
// neighbours closer than 2r_max; the heaviest is removed until n remain. r_max is the
// densest-packing radius for the surface area (2-D: √(A / (2√3 n))); distances below
// r_min = r_max (1 − (n/M)^1.5) · 0.65 are clamped ("weight limiting", §4.1).
std::vector<std::size_t> eliminate(const std::vector<SurfaceSample>& candidates, std::size_t n, double area) {
  const std::size_t m = candidates.size();
  const double r_max = std::sqrt(area / (2.0 * std::sqrt(3.0) * static_cast<double>(n)));
  const double r_min = r_max * (1.0 - std::pow(static_cast<double>(n) / static_cast<double>(m), 1.5)) * 0.65;
  const double radius = 2.0 * r_max;
  const double radius_sq = radius * radius;

  // Cells of edge 2r_max, keyed x-fastest; candidates are renumbered in key order so that a
  // cell and its x-neighbours are contiguous in memory.
  Eigen::AlignedBox3d box;
  for (const auto& c : candidates) box.extend(c.p);
  const Vector3d extent = box.sizes();
  const auto cells = [&](int axis) {
    return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::floor(extent[axis] / radius)) + 1);
  };
  const std::int64_t nx = cells(0), ny = cells(1), nz = cells(2);
  const auto cell_of = [&](const Vector3d& p, int axis, std::int64_t count) {
    const auto c = static_cast<std::int64_t>(std::floor((p[axis] - box.min()[axis]) / radius));
    return std::clamp<std::int64_t>(c, 0, count - 1);
  };
  const auto key_of = [&](std::int64_t ix, std::int64_t iy, std::int64_t iz) {
    return (iz * ny + iy) * nx + ix;
  };

  std::vector<std::int64_t> key(m);
  for (std::size_t i = 0; i < m; ++i) {
    const Vector3d& p = candidates[i].p;
    key[i] = key_of(cell_of(p, 0, nx), cell_of(p, 1, ny), cell_of(p, 2, nz));
  }
  std::vector<std::uint32_t> order(m);
  for (std::size_t i = 0; i < m; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::sort(order.begin(), order.end(),
            [&](std::uint32_t a, std::uint32_t b) { return key[a] != key[b] ? key[a] < key[b] : a < b; });
  std::vector<Vector3d> pos(m);
  std::vector<std::uint32_t> cell_index(m);  // sorted candidate → its cell
  std::vector<std::int64_t> cell_key;
  std::vector<std::uint32_t> cell_begin;
  for (std::size_t s = 0; s < m; ++s) {
    pos[s] = candidates[order[s]].p;
    const std::int64_t k = key[order[s]];
    if (cell_key.empty() || cell_key.back() != k) {
      cell_key.push_back(k);
      cell_begin.push_back(static_cast<std::uint32_t>(s));
    }
    cell_index[s] = static_cast<std::uint32_t>(cell_key.size() - 1);
  }
  cell_begin.push_back(static_cast<std::uint32_t>(m));
  // Per occupied cell, the 9 contiguous sorted ranges that cover its 27 neighbour cells.
  std::vector<std::array<std::uint32_t, 2>> ranges(cell_key.size() * 9);
  for (std::size_t c = 0; c < cell_key.size(); ++c) {
    const std::int64_t k = cell_key[c];
    const std::int64_t ix = k % nx, iy = (k / nx) % ny, iz = k / (nx * ny);
    std::size_t r = 0;
    for (std::int64_t dz = -1; dz <= 1; ++dz) {
      for (std::int64_t dy = -1; dy <= 1; ++dy, ++r) {
        const std::int64_t y = iy + dy, z = iz + dz;
        auto& range = ranges[c * 9 + r];
        range = {0, 0};
        if (y < 0 || y >= ny || z < 0 || z >= nz) continue;
        const std::int64_t lo = key_of(std::max<std::int64_t>(ix - 1, 0), y, z);
        const std::int64_t hi = key_of(std::min(ix + 1, nx - 1), y, z);
        const auto first = std::lower_bound(cell_key.begin(), cell_key.end(), lo) - cell_key.begin();
        const auto last = std::upper_bound(cell_key.begin(), cell_key.end(), hi) - cell_key.begin();
        range = {cell_begin[static_cast<std::size_t>(first)], cell_begin[static_cast<std::size_t>(last)]};
      }
    }
  }

  const auto weight_of_distance_sq = [&](double d_sq) {
    if (d_sq >= radius_sq) return 0.0;
    const double x = 1.0 - std::max(std::sqrt(d_sq), r_min) / radius;
    const double x2 = x * x, x4 = x2 * x2;
    return x4 * x4;
  };
  const auto for_neighbours = [&](std::size_t s, auto&& body) {
    const Vector3d p = pos[s];
    const std::size_t c = cell_index[s];
    for (std::size_t r = 0; r < 9; ++r) {
      const auto [b, e] = ranges[c * 9 + r];
      for (std::uint32_t t = b; t < e; ++t) {
        if (t == s) continue;
        const double d_sq = (pos[t] - p).squaredNorm();
        if (d_sq < radius_sq) body(t, d_sq);
      }
    }
  };

  // Neighbour lists (CSR) once: the removals then touch only true neighbours.
  std::vector<double> weights(m, 0.0);
  std::vector<std::size_t> offset(m + 1, 0);
  std::vector<std::uint32_t> neighbours;
  neighbours.reserve(m * 16);
  for (std::size_t s = 0; s < m; ++s) {
    double w = 0.0;
    for_neighbours(s, [&](std::uint32_t t, double d_sq) {
      neighbours.push_back(t);
      w += weight_of_distance_sq(d_sq);
    });
    weights[s] = w;
    offset[s + 1] = neighbours.size();
  }
  WeightHeap heap(weights);
  std::vector<char> removed(m, 0);
  for (std::size_t alive = m; alive > n; --alive) {
    const std::uint32_t s = heap.pop();
    removed[s] = 1;
    for (std::size_t k = offset[s]; k < offset[s + 1]; ++k) {
      const std::uint32_t t = neighbours[k];
      if (!removed[t])
        heap.decrease(t, heap.weight(t) - weight_of_distance_sq((pos[t] - pos[s]).squaredNorm()));
    }
  }
  std::vector<std::size_t> kept;
  kept.reserve(n);
  for (std::size_t s = 0; s < m; ++s) {
    if (!removed[s]) kept.push_back(order[s]);
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

}  // namespace

Eigen::AlignedBox3d shape_bounds(Shape shape) {
  using Box = Eigen::AlignedBox3d;
  switch (shape) {
    case Shape::kSphere:
      return Box(Vector3d(-1, -1, -1), Vector3d(1, 1, 1));
    case Shape::kEllipsoid:
      return Box(Vector3d(-1, -0.7, -0.5), Vector3d(1, 0.7, 0.5));
    case Shape::kTorus:
      return Box(Vector3d(-1, -1, -0.3), Vector3d(1, 1, 0.3));
    case Shape::kHemisphere:
      return Box(Vector3d(-1, -1, 0), Vector3d(1, 1, 1));
    case Shape::kOpenCylinder:
      return Box(Vector3d(-0.5, -0.5, -1), Vector3d(0.5, 0.5, 1));
    case Shape::kDisc:
    case Shape::kPlaneWithHoles:
      return Box(Vector3d(-1, -1, 0), Vector3d(1, 1, 0));
    case Shape::kCube:
      return Box(Vector3d(-0.8, -0.8, -0.8), Vector3d(0.8, 0.8, 0.8));
    case Shape::kThreeRings:
      // Outer rings: x ∈ ±(0.55 + 0.48), y ∈ ±0.48, z ∈ ±0.08; middle ring: z ∈ ±0.48.
      return Box(Vector3d(-1.03, -0.48, -0.48), Vector3d(1.03, 0.48, 0.48));
    case Shape::kMobius: {
      // x, y ≤ R + w; z = v sin(u/2) ∈ [-w, w]; min x = -(R + w cos(π/2)) … measured below.
      Box box;
      const Patch patch = synth_detail::shape_patches(shape).front();
      for (int i = 0; i <= 720; ++i) {
        for (int j = 0; j <= 8; ++j) {
          const double u = patch.u0 + (patch.u1 - patch.u0) * i / 720.0;
          const double v = patch.v0 + (patch.v1 - patch.v0) * j / 8.0;
          box.extend(patch.eval(u, v).p);
        }
      }
      return box;
    }
    case Shape::kKnottedTorus: {
      // The tube's extreme along axis a at parameter t is c_a(t) + r·√(1 − T_a²) (the
      // cross-section circle lies in the plane normal to the tangent T).
      static const Box cached = [] {
        Box b;
        constexpr int kSteps = 20000;
        for (int i = 0; i < kSteps; ++i) {
          const double t = synth_detail::kTwoPi * i / kSteps;
          const Vector3d c = synth_detail::knot_curve(t);
          const Vector3d tangent =
              (synth_detail::knot_curve(t + 1e-6) - synth_detail::knot_curve(t - 1e-6)).normalized();
          Vector3d reach;
          for (int a = 0; a < 3; ++a)
            reach[a] = synth_detail::kKnotTube * std::sqrt(std::max(0.0, 1.0 - tangent[a] * tangent[a]));
          b.extend(Vector3d(c + reach));
          b.extend(Vector3d(c - reach));
        }
        return b;
      }();
      return cached;
    }
    case Shape::kDoubleTorus: {
      // Measured on the fine sampling tessellation (its vertices lie on the surface).
      static const Box cached = [] {
        Box b;
        const TriangleMesh& mesh = synth_detail::double_torus_sampling_mesh();
        for (Eigen::Index i = 0; i < mesh.vertices.cols(); ++i) b.extend(Vector3d(mesh.vertices.col(i)));
        return b;
      }();
      return cached;
    }
  }
  return Box(Vector3d(-1, -1, -1), Vector3d(1, 1, 1));
}

PointCloud sample_shape(Shape shape, const SampleOptions& options) {
  if (options.n == 0) throw Error(ErrorCode::kInvalidArgument, "sample_shape: n must be at least 1");
  if (options.n > (std::size_t{1} << 31)) {
    throw Error(ErrorCode::kInvalidArgument,
                "sample_shape: n = " + std::to_string(options.n) + " exceeds 2^31");
  }
  if (!(options.noise >= 0.0) || !std::isfinite(options.noise)) {
    throw Error(ErrorCode::kInvalidArgument,
                "sample_shape: noise must be finite and >= 0 (got " + std::to_string(options.noise) + ")");
  }
  const UniformSampler sampler(shape);
  Rng rng(options.seed);
  std::vector<SurfaceSample> samples;
  const std::size_t n = options.n;

  switch (options.distribution) {
    case Distribution::kUniform:
      samples.reserve(n);
      for (std::size_t i = 0; i < n; ++i) samples.push_back(sampler.draw(rng, nullptr));
      break;
    case Distribution::kCurvature: {
      // Rejection against the curvature weight: density ∝ min(1 + (sκ)², cap).
      const double w_max = sampler.max_curvature_weight();
      samples.reserve(n);
      while (samples.size() < n) {
        double curvature_sq = 0.0;
        const SurfaceSample s = sampler.draw(rng, &curvature_sq);
        if (rng.uniform() * w_max < curvature_weight(curvature_sq)) samples.push_back(s);
      }
      break;
    }
    case Distribution::kBlueNoise: {
      std::vector<SurfaceSample> candidates;
      const std::size_t m = kBlueNoiseOversampling * n;
      candidates.reserve(m);
      for (std::size_t i = 0; i < m; ++i) candidates.push_back(sampler.draw(rng, nullptr));
      if (n == 1) {
        samples.push_back(candidates.front());
        break;
      }
      const std::vector<std::size_t> kept = eliminate(candidates, n, sampler.area());
      samples.reserve(n);
      for (std::size_t i : kept) samples.push_back(candidates[i]);
      break;
    }
  }

  PointCloud cloud;
  cloud.positions.resize(3, static_cast<Eigen::Index>(n));
  cloud.normals.resize(3, static_cast<Eigen::Index>(n));
  const double sigma = options.noise > 0.0 ? options.noise * shape_bounds(shape).diagonal().norm() : 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto col = static_cast<Eigen::Index>(i);
    const SurfaceSample& s = samples[i];
    cloud.positions.col(col) = sigma > 0.0 ? Vector3d(s.p + sigma * rng.normal() * s.n) : s.p;
    cloud.normals.col(col) = s.n;
  }
  return cloud;
}

}  // namespace tessera
