// reconstruct_kernel: SVDD fit + sparse narrow-band marching cubes of R²(x) − R_SV²
// (DESIGN.md §3; CCCG 2004 §3 "the surface is the preimage of the ball's boundary").

#include "tessera/kernel/reconstruct_kernel.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <string>
#include <unordered_map>

#include <Eigen/Geometry>

#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

#include <tbb/parallel_for.h>

#include "core/parallel.hpp"
#include "kernel/pocket_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

constexpr int kBlockCells = 8;
// Initial band half-width in σ. The meshed level lies within about σ·sqrt(2ε) of the samples
// on flat parts; wherever the inside region reaches the band's edge the band grows anyway.
constexpr double kBandSigmas = 1.0;
// Default cell size in σ. Measured (docs/kernel.md): the 20k torus keeps its topology and
// Hausdorff distance up to 0.67σ cells with ε = 0.05; 0.5σ leaves a margin.
constexpr double kCellSigmas = 0.5;
// Automatic KKT tolerance × n (see KernelOptions::kkt_tolerance): 1e-6 up to 100k points;
// 1e-7 at 1M kept the torus in one genus-1 piece (fixed 1e-6 did not), at half the time of 3.6e-8.
constexpr double kKktPerPoint = 0.1;
// Largest lattice (points) on which pockets are looked for: the dense distance transform
// holds 8 bytes per point (2^25 points ≈ 270 MB). Larger grids skip the step (reported).
constexpr std::size_t kPocketMaxLattice = std::size_t{1} << 25;

std::string fmt_g(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// Sets flush-to-zero / denormals-are-zero for the evaluator's float sums and restores the
// caller's mode: products of three tails of the Gaussian and a small α can fall below
// FLT_MIN, and subnormal arithmetic is ~100× slower. Flushing is itself deterministic, so
// a lattice point shared by two blocks still gets the same value bit for bit.
class FlushDenormals {
 public:
#if defined(__SSE2__)
  FlushDenormals() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | 0x8040u); }
  ~FlushDenormals() { _mm_setcsr(saved_); }

 private:
  unsigned saved_;
#endif
};

// f(x) = R²(x) − R_SV² on lattice boxes (the narrow band of CCCG 2004 §3's meshing, with the
// "fast summation of Gaussians" the paper names as the cost to attack).
//
// Separable: exp(−γ‖x−y‖²) = e_x · e_y · e_z, so a box costs 3·(side) exponentials per
// support vector instead of side³, and the rest is an outer-product accumulation
// acc[a, b, c] += (α e_x[a]) · (e_y[b] e_z[c]) that vectorises without branches.
// Truncation is per axis (box): a factor is 0 where that axis's distance exceeds the cut-off
// r_c, so every dropped term has some |x_d − y_d| > r_c, hence k < kernel_tolerance, and the
// sum changes by less than kernel_tolerance · Σα = kernel_tolerance (R² by twice that),
// the solver's own bound. (Terms the solver's spherical cut drops but the box keeps are
// computed exactly: the box is closer to the untruncated sum.)
// Accumulation in float: relative error ≤ m·2⁻²⁴ for m support vectors near a block
// (~1e-4 for m ≈ 1,500), against a level offset 2ε·ρ̄ of 10% of the sum and a KKT tolerance
// that is 0.5% of it at the default settings. Every lattice point gets the terms of the
// support vectors whose box contains it, added in one global order (the binned numbering below; terms outside
// the box are exact zeros and are skipped, which leaves a float sum unchanged), so a point
// shared by two blocks gets the same value bit for bit.
class Evaluator {
 public:
  Evaluator(const KernelModel& model, const GridSpec& grid, double iso_r_sq) : grid_(grid) {
    gamma_ = model.gamma();
    cut_ = model.cutoff_radius();
    cut_sq_ = cut_ * cut_;
    offset_ = 1.0 + model.objective() - iso_r_sq;
    // Sums are kept scaled by 1/max α so the float terms are ≤ 1.
    double amax = 0.0;
    for (double a : model.support_alpha()) amax = std::max(amax, a);
    scale_ = amax > 0.0 ? 1.0 / amax : 1.0;
    build_bins(model);
  }

  void operator()(const LatticeIndex& first, const LatticeIndex& count, std::span<double> values) const {
    const FlushDenormals ftz;
    const auto nx = static_cast<std::size_t>(count[0]), ny = static_cast<std::size_t>(count[1]),
               nz = static_cast<std::size_t>(count[2]);
    // Rows of the accumulator padded to a multiple of 4 floats (one SSE register each).
    const std::size_t stride = (nx + 3) & ~std::size_t{3};
    std::array<std::vector<double>, 3> pos;
    Eigen::Vector3d lo, hi;
    for (int d = 0; d < 3; ++d) {
      pos[d].resize(static_cast<std::size_t>(count[d]));
      for (int a = 0; a < count[d]; ++a) pos[d][a] = grid_.origin[d] + grid_.cell_size * static_cast<double>(first[d] + a);
      lo[d] = pos[d].front() - cut_;
      hi[d] = pos[d].back() + cut_;
    }
    std::vector<std::uint32_t> near;
    gather(lo, hi, near);
    std::vector<float> acc(stride * ny * nz, 0.0f);
    std::vector<float> ex(stride, 0.0f), ey(ny), ez(nz);
    std::array<std::size_t, 3> lo_i{}, hi_i{};  // nonzero index range [lo_i, hi_i) per axis
    for (std::uint32_t k : near) {
      bool empty = false;
      for (int d = 0; d < 3 && !empty; ++d) {
        const double c = xyz_[3 * k + static_cast<std::size_t>(d)];
        std::size_t a0 = pos[d].size(), a1 = 0;
        for (std::size_t a = 0; a < pos[d].size(); ++a) {
          const double t = pos[d][a] - c;
          if (t * t <= cut_sq_) a0 = std::min(a0, a), a1 = a + 1;
        }
        empty = a0 >= a1;
        lo_i[d] = a0;
        hi_i[d] = a1;
      }
      if (empty) continue;
      const double ak = alpha_[k] * scale_;
      std::fill(ex.begin(), ex.end(), 0.0f);
      for (std::size_t a = lo_i[0]; a < hi_i[0]; ++a) {
        const double t = pos[0][a] - xyz_[3 * k + 0];
        ex[a] = static_cast<float>(ak * std::exp(-gamma_ * t * t));
      }
      for (std::size_t b = lo_i[1]; b < hi_i[1]; ++b) {
        const double t = pos[1][b] - xyz_[3 * k + 1];
        ey[b] = static_cast<float>(std::exp(-gamma_ * t * t));
      }
      for (std::size_t c = lo_i[2]; c < hi_i[2]; ++c) {
        const double t = pos[2][c] - xyz_[3 * k + 2];
        ez[c] = static_cast<float>(std::exp(-gamma_ * t * t));
      }
      for (std::size_t c = lo_i[2]; c < hi_i[2]; ++c)
        for (std::size_t b = lo_i[1]; b < hi_i[1]; ++b) {
          const float w = ey[b] * ez[c];
          float* out = &acc[stride * (b + ny * c)];
          if (stride == 12) {
            for (std::size_t a = 0; a < 12; ++a) out[a] += ex[a] * w;
          } else {
            for (std::size_t a = 0; a < stride; ++a) out[a] += ex[a] * w;
          }
        }
    }
    const double unscale = 2.0 / scale_;
    for (std::size_t bc = 0; bc < ny * nz; ++bc)
      for (std::size_t a = 0; a < nx; ++a) values[a + nx * bc] = offset_ - unscale * static_cast<double>(acc[a + stride * bc]);
  }

 private:
  // Support vectors binned on a grid of cubes of side r_c/2 (aligned with the lattice) and
  // renumbered bin by bin (bins in (z, y, x) key order, support-vector index inside a bin):
  // that numbering is the one global summation order. A block's gather visits its bins in
  // ascending key order, so its list comes out ascending without a sort or a tree query.
  void build_bins(const KernelModel& model) {
    const Eigen::Matrix3Xd& sv = model.support_vectors();
    const std::vector<double>& alpha = model.support_alpha();
    bin_len_ = std::max(0.5 * cut_, grid_.cell_size);
    const auto m = static_cast<std::size_t>(sv.cols());
    std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(m);
    for (std::size_t k = 0; k < m; ++k) {
      std::array<std::int64_t, 3> b{};
      for (int d = 0; d < 3; ++d) b[d] = bin_of(sv(d, static_cast<Eigen::Index>(k)), d);
      keyed[k] = {pack(b), static_cast<std::uint32_t>(k)};
    }
    std::sort(keyed.begin(), keyed.end());
    xyz_.resize(3 * m);
    alpha_.resize(m);
    for (std::size_t s = 0; s < m; ++s) {
      const std::uint32_t k = keyed[s].second;
      for (int d = 0; d < 3; ++d) xyz_[3 * s + static_cast<std::size_t>(d)] = sv(d, k);
      alpha_[s] = alpha[k];
      if (s == 0 || keyed[s].first != keyed[s - 1].first) {
        bin_keys_.push_back(keyed[s].first);
        bin_start_.push_back(static_cast<std::uint32_t>(s));
      }
    }
    bin_start_.push_back(static_cast<std::uint32_t>(m));
  }
  static constexpr std::int64_t kBinMax = (std::int64_t{1} << 21) - 1;
  std::int64_t bin_of(double v, int d) const {
    return std::clamp<std::int64_t>(static_cast<std::int64_t>(std::floor((v - grid_.origin[d]) / bin_len_)), 0, kBinMax);
  }
  static std::uint64_t pack(const std::array<std::int64_t, 3>& b) {
    return (static_cast<std::uint64_t>(b[2]) << 42) | (static_cast<std::uint64_t>(b[1]) << 21) | static_cast<std::uint64_t>(b[0]);
  }
  // Support vectors (in the binned numbering, ascending) of the bins meeting [lo, hi]: a
  // superset of those inside the box.
  void gather(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, std::vector<std::uint32_t>& out) const {
    out.clear();
    std::array<std::int64_t, 3> b0{}, b1{};
    for (int d = 0; d < 3; ++d) {
      b0[d] = bin_of(lo[d], d);
      b1[d] = bin_of(hi[d], d);
    }
    for (std::int64_t z = b0[2]; z <= b1[2]; ++z)
      for (std::int64_t y = b0[1]; y <= b1[1]; ++y) {
        // Bins (b0[0]..b1[0], y, z) have consecutive keys: one search finds the first.
        auto it = std::lower_bound(bin_keys_.begin(), bin_keys_.end(), pack({b0[0], y, z}));
        const std::uint64_t last = pack({b1[0], y, z});
        for (; it != bin_keys_.end() && *it <= last; ++it) {
          const std::size_t q = static_cast<std::size_t>(it - bin_keys_.begin());
          for (std::uint32_t s = bin_start_[q]; s < bin_start_[q + 1]; ++s) out.push_back(s);
        }
      }
  }

  GridSpec grid_;
  double gamma_ = 0, cut_ = 0, cut_sq_ = 0, offset_ = 0, scale_ = 1;
  double bin_len_ = 1;
  std::vector<double> xyz_, alpha_;  // binned numbering
  std::vector<std::uint64_t> bin_keys_;
  std::vector<std::uint32_t> bin_start_;
};

// Median nearest-neighbour spacing over the distinct positions (duplicates removed).
double distinct_spacing(const Eigen::Matrix3Xd& p, int threads) {
  std::vector<std::array<double, 3>> u(static_cast<std::size_t>(p.cols()));
  for (Eigen::Index c = 0; c < p.cols(); ++c) u[static_cast<std::size_t>(c)] = {p(0, c), p(1, c), p(2, c)};
  std::sort(u.begin(), u.end());
  u.erase(std::unique(u.begin(), u.end()), u.end());
  Eigen::Matrix3Xd q(3, static_cast<Eigen::Index>(u.size()));
  for (std::size_t k = 0; k < u.size(); ++k) q.col(static_cast<Eigen::Index>(k)) = Eigen::Vector3d(u[k][0], u[k][1], u[k][2]);
  return median_spacing(KnnIndex(q), threads);
}

std::uint64_t block_key(const LatticeIndex& b) {
  return (static_cast<std::uint64_t>(b[0]) << 42) | (static_cast<std::uint64_t>(b[1]) << 21) | static_cast<std::uint64_t>(b[2]);
}

// Drops components of negative signed volume (inner sheets around enclosed f > 0 pockets).
std::size_t remove_cavities(TriangleMesh& mesh, std::size_t& components) {
  const std::size_t nv = mesh.num_vertices();
  std::vector<std::uint32_t> parent(nv);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const Triangle& t : mesh.triangles) {
    const std::uint32_t a = find(t[0]), b = find(t[1]), c = find(t[2]);
    const std::uint32_t r = std::min({a, b, c});
    parent[a] = parent[b] = parent[c] = r;
  }
  std::map<std::uint32_t, double> volume;  // root → 6 × signed volume
  for (const Triangle& t : mesh.triangles) {
    const Eigen::Vector3d p0 = mesh.vertices.col(t[0]), p1 = mesh.vertices.col(t[1]), p2 = mesh.vertices.col(t[2]);
    volume[find(t[0])] += p0.dot(p1.cross(p2));
  }
  components = volume.size();
  std::size_t removed = 0;
  for (const auto& [root, v] : volume) removed += v < 0.0 ? 1 : 0;
  if (removed == 0) return 0;
  std::vector<Triangle> kept;
  kept.reserve(mesh.triangles.size());
  for (const Triangle& t : mesh.triangles)
    if (volume[find(t[0])] >= 0.0) kept.push_back(t);
  std::vector<std::int64_t> remap(nv, -1);
  std::uint32_t next = 0;
  for (Triangle& t : kept)
    for (auto& v : t) {
      if (remap[v] < 0) remap[v] = next++;
      v = static_cast<std::uint32_t>(remap[v]);
    }
  Eigen::Matrix3Xd verts(3, next);
  Eigen::Matrix3Xd normals(3, mesh.has_normals() ? next : 0);
  for (std::size_t v = 0; v < nv; ++v) {
    if (remap[v] < 0) continue;
    verts.col(remap[v]) = mesh.vertices.col(static_cast<Eigen::Index>(v));
    if (mesh.has_normals()) normals.col(remap[v]) = mesh.normals.col(static_cast<Eigen::Index>(v));
  }
  Attributes attrs;
  for (const auto& [name, vals] : mesh.vertex_attributes) {
    std::vector<double> out(next);
    for (std::size_t v = 0; v < nv; ++v)
      if (remap[v] >= 0) out[static_cast<std::size_t>(remap[v])] = vals[v];
    attrs[name] = std::move(out);
  }
  mesh.vertices = std::move(verts);
  mesh.normals = std::move(normals);
  mesh.triangles = std::move(kept);
  mesh.vertex_attributes = std::move(attrs);
  return removed;
}

}  // namespace

KernelResult reconstruct_kernel(const PointCloud& cloud, const KernelOptions& options) {
  validate(cloud, "kernel reconstruction input");
  const std::size_t n = cloud.size();
  if (n < 2) throw Error(ErrorCode::kDegenerate, "kernel reconstruction needs at least 2 points, got " + std::to_string(n));
  if (options.gamma < 0.0 || !std::isfinite(options.gamma)) throw Error(ErrorCode::kInvalidArgument, "gamma must be >= 0 (0 = automatic)");
  if (options.C < 0.0 || !std::isfinite(options.C)) throw Error(ErrorCode::kInvalidArgument, "C must be >= 0 (0 = automatic)");
  if (options.resolution != 0 && (options.resolution < 8 || options.resolution > 4096))
    throw Error(ErrorCode::kInvalidArgument, "resolution must be in 8..4096 cells (0 = automatic), got " + std::to_string(options.resolution));
  if (!(options.level_offset >= 0.0 && options.level_offset < 1.0))
    throw Error(ErrorCode::kInvalidArgument, "level offset must be in [0, 1), got " + fmt_g(options.level_offset));
  if (!(options.close_radius >= 0.0) || !std::isfinite(options.close_radius))
    throw Error(ErrorCode::kInvalidArgument, "closing radius must be >= 0 (0 = off), got " + fmt_g(options.close_radius));
  if (!(options.pocket_radius >= 0.0) || !std::isfinite(options.pocket_radius))
    throw Error(ErrorCode::kInvalidArgument, "pocket radius must be >= 0 (0 = off), got " + fmt_g(options.pocket_radius));
  if (!(options.kkt_tolerance >= 0.0) || !std::isfinite(options.kkt_tolerance))
    throw Error(ErrorCode::kInvalidArgument, "KKT tolerance must be >= 0 (0 = automatic), got " + fmt_g(options.kkt_tolerance));
  if (!(options.outlier_fraction >= 0.0 && options.outlier_fraction <= 1.0))
    throw Error(ErrorCode::kInvalidArgument, "outlier fraction must be in [0, 1], got " + fmt_g(options.outlier_fraction));

  KernelResult res;
  const KnnIndex index(cloud.positions);
  res.spacing = median_spacing(index, options.threads);
  const Eigen::Vector3d lo = cloud.positions.rowwise().minCoeff();
  const Eigen::Vector3d hi = cloud.positions.rowwise().maxCoeff();
  const double diag = (hi - lo).norm();
  if (!(diag > 0.0)) throw Error(ErrorCode::kDegenerate, "kernel reconstruction: all points coincide");

  if (options.gamma > 0.0) {
    res.gamma = options.gamma;
  } else {
    if (!(res.spacing > 0.0)) {
      // Over half the points are exact duplicates (e.g. organised depth scans): the spacing
      // of the distinct positions is what the kernel width must bridge.
      res.spacing = distinct_spacing(cloud.positions, options.threads);
      res.spacing_over_distinct_points = true;
    }
    res.gamma = gamma_from_spacing(res.spacing, options.spacing_factor);
  }
  res.sigma = 1.0 / std::sqrt(2.0 * res.gamma);
  if (res.spacing > 0.0 && res.sigma < 0.5 * res.spacing) {
    throw Error(ErrorCode::kInvalidArgument,
                "gamma " + fmt_g(res.gamma) + " is too large for this cloud: the kernel width 1/sqrt(2 gamma) = " + fmt_g(res.sigma) +
                    " is under half the median sample spacing " + fmt_g(res.spacing) +
                    ", so every sample becomes its own component; use gamma <= " + fmt_g(gamma_from_spacing(res.spacing, 0.5)) +
                    " (the default spacing factor " + fmt_g(kDefaultSpacingFactor) + " gives gamma = " +
                    fmt_g(gamma_from_spacing(res.spacing, kDefaultSpacingFactor)) + ")");
  }
  if (res.sigma > diag) {
    const std::string suggestion = res.spacing > 0.0 ? fmt_g(gamma_from_spacing(res.spacing, kDefaultSpacingFactor)) : fmt_g(1.0 / (diag * diag));
    throw Error(ErrorCode::kInvalidArgument, "gamma " + fmt_g(res.gamma) + " is too small for this cloud: the kernel width " + fmt_g(res.sigma) +
                                                 " exceeds the bounding-box diagonal " + fmt_g(diag) +
                                                 ", so the surface is one blob and every kernel row holds every point; try gamma = " +
                                                 suggestion);
  }
  if (options.C > 0.0) {
    if (static_cast<double>(n) * options.C < 1.0 - 1e-12)
      throw Error(ErrorCode::kInvalidArgument, "C = " + fmt_g(options.C) + " is infeasible for " + std::to_string(n) +
                                                   " points (the weights sum to 1, so n*C must be >= 1): use C >= " + fmt_g(1.0 / static_cast<double>(n)));
    res.C = options.C;
  } else {
    res.C = c_from_outlier_fraction(options.outlier_fraction, n);
  }

  // --- fit ---
  SvddOptions so;
  so.gamma = res.gamma;
  so.C = res.C;
  res.kkt_tolerance = options.kkt_tolerance > 0.0 ? options.kkt_tolerance : std::min(1e-6, kKktPerPoint / static_cast<double>(n));
  so.kkt_tolerance = res.kkt_tolerance;
  so.kernel_tolerance = options.kernel_tolerance;
  // Over half the points duplicated (organised depth scans): rows are long and the optimum is
  // far from uniform (measured on pcl_room_scan1: solve 10.2 s from α = 1/n, 1.4 s from
  // LIBSVM's start), so the uniform start is not used there.
  so.uniform_start = options.uniform_start && !res.spacing_over_distinct_points;
  res.uniform_start = so.uniform_start;
  so.threads = options.threads;
  so.progress = options.progress;
  res.solution = solve_svdd(index, so);
  const KernelModel model(cloud.positions, res.solution);
  res.radius_sq = model.radius_sq();
  res.radius_sq_min = model.radius_sq_min();
  res.radius_sq_max = model.radius_sq_max();

  // --- grid ---
  const double margin = 3.0 * res.sigma;
  const Eigen::Vector3d extent = (hi - lo).array() + 2.0 * margin;
  const double longest = extent.maxCoeff();
  res.resolution = options.resolution > 0 ? options.resolution : std::clamp(static_cast<int>(std::ceil(longest / (kCellSigmas * res.sigma))), 32, 1024);
  GridSpec grid;
  grid.cell_size = longest / res.resolution;
  for (int d = 0; d < 3; ++d) grid.cells[d] = std::max(1, static_cast<int>(std::ceil(extent[d] / grid.cell_size - 1e-9)));
  grid.origin = lo.array() - margin;
  res.grid = grid;
  std::array<int, 3> nblocks;
  for (int d = 0; d < 3; ++d) nblocks[d] = (grid.cells[d] + kBlockCells - 1) / kBlockCells;
  const double block_len = grid.cell_size * kBlockCells;

  // --- narrow band: blocks within kBandSigmas·σ of a sample ---
  report(options.progress, "evaluate", 0.0);
  std::vector<LatticeIndex> active;
  {
    const double band = kBandSigmas * res.sigma;
    std::vector<std::uint64_t> keys;
    for (Eigen::Index c = 0; c < cloud.positions.cols(); ++c) {
      std::array<int, 3> b0, b1;
      for (int d = 0; d < 3; ++d) {
        b0[d] = std::clamp(static_cast<int>(std::floor((cloud.positions(d, c) - band - grid.origin[d]) / block_len)), 0, nblocks[d] - 1);
        b1[d] = std::clamp(static_cast<int>(std::floor((cloud.positions(d, c) + band - grid.origin[d]) / block_len)), 0, nblocks[d] - 1);
      }
      for (int z = b0[2]; z <= b1[2]; ++z)
        for (int y = b0[1]; y <= b1[1]; ++y)
          for (int x = b0[0]; x <= b1[0]; ++x) keys.push_back(block_key({x, y, z}));
    }
    std::sort(keys.begin(), keys.end());
    keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
    for (std::uint64_t k : keys) active.push_back({static_cast<int>(k >> 42), static_cast<int>((k >> 21) & 0x1fffff), static_cast<int>(k & 0x1fffff)});
  }

  // Evaluate blocks (parallel, each writes its own slot), then grow the band wherever the
  // inside region touches its edge, until it does not.
  // The level: R² = R_SV² + 2ε·ρ̄, i.e. Σαk(x,·) = (1 − ε)·ρ̄ with ρ̄ the kernel sum at the
  // free support vectors. ε = 0 is the paper's level set.
  const double rho = 0.5 * (1.0 + model.objective() - model.radius_sq());
  res.iso_r_sq = model.radius_sq() + 2.0 * options.level_offset * rho;
  const Evaluator eval(model, grid, res.iso_r_sq);
  std::unordered_map<std::uint64_t, std::vector<double>> values;
  auto block_range = [&](const LatticeIndex& b, LatticeIndex& first, LatticeIndex& count) {
    for (int d = 0; d < 3; ++d) {
      first[d] = b[d] * kBlockCells;
      count[d] = std::min(kBlockCells, grid.cells[d] - first[d]) + 1;
    }
  };
  std::vector<LatticeIndex> pending = active;
  std::size_t rounds = 0;
  while (!pending.empty()) {
    std::vector<std::vector<double>> vals(pending.size());
    detail::with_threads(options.threads, [&] {
      tbb::parallel_for(std::size_t{0}, pending.size(), [&](std::size_t q) {
        LatticeIndex first, count;
        block_range(pending[q], first, count);
        vals[q].resize(static_cast<std::size_t>(count[0]) * count[1] * count[2]);
        eval(first, count, vals[q]);
      });
    });
    std::vector<std::uint64_t> grow;
    for (std::size_t q = 0; q < pending.size(); ++q) {
      LatticeIndex first, count;
      block_range(pending[q], first, count);
      const std::vector<double>& v = vals[q];
      for (int c = 0; c < count[2]; ++c)
        for (int b = 0; b < count[1]; ++b)
          for (int a = 0; a < count[0]; ++a) {
            const bool on_face = a == 0 || b == 0 || c == 0 || a == count[0] - 1 || b == count[1] - 1 || c == count[2] - 1;
            if (!on_face || !(v[static_cast<std::size_t>(a + count[0] * (b + count[1] * c))] < 0.0)) continue;
            const LatticeIndex l{first[0] + a, first[1] + b, first[2] + c};
            std::array<int, 3> lo_b, hi_b;
            for (int d = 0; d < 3; ++d) {
              hi_b[d] = std::min(l[d] / kBlockCells, nblocks[d] - 1);
              lo_b[d] = (l[d] % kBlockCells == 0) ? std::max(0, l[d] / kBlockCells - 1) : hi_b[d];
            }
            for (int z = lo_b[2]; z <= hi_b[2]; ++z)
              for (int y = lo_b[1]; y <= hi_b[1]; ++y)
                for (int x = lo_b[0]; x <= hi_b[0]; ++x) {
                  const std::uint64_t key = block_key({x, y, z});
                  if (!values.count(key)) grow.push_back(key);
                }
          }
      values.emplace(block_key(pending[q]), std::move(vals[q]));
    }
    std::sort(grow.begin(), grow.end());
    grow.erase(std::unique(grow.begin(), grow.end()), grow.end());
    pending.clear();
    for (std::uint64_t k : grow) {
      if (values.count(k)) continue;
      pending.push_back({static_cast<int>(k >> 42), static_cast<int>((k >> 21) & 0x1fffff), static_cast<int>(k & 0x1fffff)});
    }
    if (!pending.empty()) ++rounds;
    active.insert(active.end(), pending.begin(), pending.end());
  }
  res.band_growth_rounds = rounds;
  std::sort(active.begin(), active.end());
  res.active_blocks = active.size();
  report(options.progress, "evaluate", 1.0);

  // --- pockets behind narrow mouths (docs/kernel.md, "Handles from the scan's holes") ---
  // Where the scan has holes the pocket inside the shell joins the exterior, and each mouth
  // beyond the first adds a handle. Pockets found on the dense lattice become inside: their
  // lattice values are negated (a mouth's cap then interpolates between −f and f), and every
  // block where the new inside/outside boundary passes is evaluated and meshed.
  std::vector<std::uint8_t> pocket;
  const std::array<std::size_t, 3> ldims{static_cast<std::size_t>(grid.cells[0]) + 1, static_cast<std::size_t>(grid.cells[1]) + 1,
                                         static_cast<std::size_t>(grid.cells[2]) + 1};
  auto lattice_id = [&](const LatticeIndex& l) {
    return static_cast<std::size_t>(l[0]) + ldims[0] * (static_cast<std::size_t>(l[1]) + ldims[1] * static_cast<std::size_t>(l[2]));
  };
  auto apply_pocket = [&](const LatticeIndex& first, const LatticeIndex& count, std::span<double> v) {
    if (pocket.empty()) return;
    for (int c = 0; c < count[2]; ++c)
      for (int b = 0; b < count[1]; ++b)
        for (int a = 0; a < count[0]; ++a) {
          double& x = v[static_cast<std::size_t>(a + count[0] * (b + count[1] * c))];
          if (pocket[lattice_id({first[0] + a, first[1] + b, first[2] + c})] && x >= 0.0) x = -std::max(x, 1e-300);
        }
  };
  res.close_radius = options.close_radius;
  res.pocket_radius = options.pocket_radius;
  if (options.pocket_radius > 0.0 || options.close_radius > 0.0) {
    const std::size_t total = ldims[0] * ldims[1] * ldims[2];
    if (total > kPocketMaxLattice) {
      res.pocket_search_skipped = true;
    } else {
      std::vector<std::uint8_t> inside(total, 0);
      for (const auto& [key, v] : values) {
        const LatticeIndex b{static_cast<int>(key >> 42), static_cast<int>((key >> 21) & 0x1fffff), static_cast<int>(key & 0x1fffff)};
        LatticeIndex first, count;
        block_range(b, first, count);
        for (int c = 0; c < count[2]; ++c)
          for (int bb = 0; bb < count[1]; ++bb)
            for (int a = 0; a < count[0]; ++a)
              if (v[static_cast<std::size_t>(a + count[0] * (bb + count[1] * c))] < 0.0) inside[lattice_id({first[0] + a, first[1] + bb, first[2] + c})] = 1;
      }
      const std::array<int, 3> dims{static_cast<int>(ldims[0]), static_cast<int>(ldims[1]), static_cast<int>(ldims[2])};
      // Closing first (gaps and tunnels narrower than 2 close_radius), then the pockets of
      // what is left outside.
      std::vector<std::uint8_t> fill;
      if (options.close_radius > 0.0) {
        fill = detail::close_inside(dims, inside, options.close_radius * res.sigma / grid.cell_size, res.closed_points);
      }
      if (options.pocket_radius > 0.0) {
        std::vector<std::uint8_t> closed = inside;
        if (!fill.empty())
          for (std::size_t i = 0; i < total; ++i) closed[i] |= fill[i];
        detail::PocketLabels labels = detail::find_pockets(dims, closed, options.pocket_radius * res.sigma / grid.cell_size);
        res.pocket_cores = labels.pocket_cores;
        res.pocket_points = labels.pocket_points;
        if (!labels.pocket.empty()) {
          if (fill.empty()) fill.assign(total, 0);
          for (std::size_t i = 0; i < total; ++i) fill[i] |= labels.pocket[i];
        }
      }
      if (!fill.empty()) {
        pocket = std::move(fill);
        // Blocks holding a lattice edge whose ends now differ in sign.
        std::vector<std::uint64_t> need;
        for (std::size_t k = 0; k < ldims[2]; ++k)
          for (std::size_t j = 0; j < ldims[1]; ++j)
            for (std::size_t i = 0; i < ldims[0]; ++i) {
              const std::size_t id = i + ldims[0] * (j + ldims[1] * k);
              const bool s0 = inside[id] || pocket[id];
              const std::size_t l[3] = {i, j, k};
              for (int d = 0; d < 3; ++d) {
                if (l[d] + 1 >= ldims[d]) continue;
                const std::size_t id2 = id + (d == 0 ? 1 : d == 1 ? ldims[0] : ldims[0] * ldims[1]);
                if ((inside[id2] || pocket[id2]) == s0) continue;
                // the up to 4 cells around this edge
                const int e = (d + 1) % 3, f = (d + 2) % 3;
                for (int de = -1; de <= 0; ++de)
                  for (int df = -1; df <= 0; ++df) {
                    LatticeIndex cell;
                    cell[d] = static_cast<int>(l[d]);
                    cell[e] = static_cast<int>(l[e]) + de;
                    cell[f] = static_cast<int>(l[f]) + df;
                    if (cell[e] < 0 || cell[f] < 0 || cell[e] >= grid.cells[e] || cell[f] >= grid.cells[f]) continue;
                    need.push_back(block_key({cell[0] / kBlockCells, cell[1] / kBlockCells, cell[2] / kBlockCells}));
                  }
              }
            }
        std::sort(need.begin(), need.end());
        need.erase(std::unique(need.begin(), need.end()), need.end());
        std::vector<LatticeIndex> extra;
        for (std::uint64_t k : need)
          if (!values.count(k)) extra.push_back({static_cast<int>(k >> 42), static_cast<int>((k >> 21) & 0x1fffff), static_cast<int>(k & 0x1fffff)});
        std::vector<std::vector<double>> vals(extra.size());
        detail::with_threads(options.threads, [&] {
          tbb::parallel_for(std::size_t{0}, extra.size(), [&](std::size_t q) {
            LatticeIndex first, count;
            block_range(extra[q], first, count);
            vals[q].resize(static_cast<std::size_t>(count[0]) * count[1] * count[2]);
            eval(first, count, vals[q]);
          });
        });
        for (std::size_t q = 0; q < extra.size(); ++q) values.emplace(block_key(extra[q]), std::move(vals[q]));
        active.insert(active.end(), extra.begin(), extra.end());
        std::sort(active.begin(), active.end());
        res.pocket_blocks_added = extra.size();
        for (auto& [key, v] : values) {
          const LatticeIndex b{static_cast<int>(key >> 42), static_cast<int>((key >> 21) & 0x1fffff), static_cast<int>(key & 0x1fffff)};
          LatticeIndex first, count;
          block_range(b, first, count);
          apply_pocket(first, count, v);
        }
        res.active_blocks = active.size();
      }
    }
  }

  // --- marching cubes on the cached values ---
  const LatticeField field = [&](const LatticeIndex& first, const LatticeIndex& count, std::span<double> out) {
    const bool aligned = first[0] % kBlockCells == 0 && first[1] % kBlockCells == 0 && first[2] % kBlockCells == 0;
    if (aligned) {
      const LatticeIndex b{first[0] / kBlockCells, first[1] / kBlockCells, first[2] / kBlockCells};
      LatticeIndex f2, c2;
      block_range(b, f2, c2);
      auto it = values.find(block_key(b));
      if (it != values.end() && c2 == count) {
        std::copy(it->second.begin(), it->second.end(), out.begin());
        return;
      }
    }
    eval(first, count, out);
    apply_pocket(first, count, out);
  };
  McOptions mo;
  mo.iso = 0.0;
  mo.block_cells = kBlockCells;
  mo.threads = options.threads;
  mo.progress = options.progress;
  McResult mc = marching_cubes(grid, active, field, mo);
  res.mesh = std::move(mc.mesh);
  res.components_before_fill = 0;
  if (options.fill_cavities) {
    res.cavity_components_removed = remove_cavities(res.mesh, res.components_before_fill);
  }
  return res;
}

}  // namespace tessera
