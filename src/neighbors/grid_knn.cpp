// All-points kNN on a uniform grid (see grid_knn_detail.hpp).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"

namespace tessera::detail {

namespace {

// Cell edge = this × the typical k-th-neighbour distance: the 3 × 3 × 3 block around a
// point then holds its k nearest for ~95% of points on a uniform torus (the time was flat
// within ±10% for 0.3–1.0; the result does not depend on it).
constexpr double kCellPerRadius = 1.0;
// At most this many cells per point (the dense offset array stays O(n)).
constexpr double kMaxCellsPerPoint = 8.0;
// A grid whose points see on average more than this × k others in their own cell is too
// unbalanced (outliers stretched the box): the kd-tree is used instead.
constexpr double kMaxMeanOccupancy = 16.0;

// Squared distance exactly as nanoflann's L2_Simple_Adaptor evaluates it (query − point,
// summed x, y, z from 0), so both paths give bit-identical distances.
inline double dist_sq(const double* q, const double* p) {
  const double dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
  double r = 0.0;
  r += dx * dx;
  r += dy * dy;
  r += dz * dz;
  return r;
}

// Typical k-th-neighbour distance, estimated cheaply from neighbours in Morton order
// (close in space, a superset-ish of the true neighbourhood): an overestimate at worst.
double typical_radius(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& order, std::size_t k) {
  const std::size_t n = order.size();
  const std::size_t samples = std::min<std::size_t>(n, 1024);
  const std::size_t window = 4 * k;
  std::vector<double> radii;
  radii.reserve(samples);
  std::vector<double> d;
  for (std::size_t t = 0; t < samples; ++t) {
    const std::size_t s = t * n / samples;
    const std::size_t lo = s > window ? s - window : 0, hi = std::min(n, s + window + 1);
    d.clear();
    const double* q = points.col(order[s]).data();
    for (std::size_t u = lo; u < hi; ++u) {
      if (u != s) d.push_back(dist_sq(q, points.col(order[u]).data()));
    }
    if (d.size() < k) continue;
    std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(k - 1), d.end());
    radii.push_back(d[k - 1]);
  }
  if (radii.empty()) return 0.0;
  std::nth_element(radii.begin(), radii.begin() + static_cast<std::ptrdiff_t>(radii.size() / 2), radii.end());
  return std::sqrt(radii[radii.size() / 2]);
}

// The k best (squared distance, index) pairs offered so far, ascending; ties by index.
// Offers come nearest cells first, so most later ones fail the first comparison.
class TopK {
 public:
  explicit TopK(std::size_t k) : k_(k), d2_(k), idx_(k) {}
  void reset() { count_ = 0; }
  bool full() const { return count_ == k_; }
  double worst() const { return d2_[k_ - 1]; }
  const double* d2() const { return d2_.data(); }
  const std::uint32_t* idx() const { return idx_.data(); }
  void offer(double d, std::uint32_t id) {
    std::size_t i = count_;
    if (count_ == k_) {
      if (d > d2_[k_ - 1] || (d == d2_[k_ - 1] && id > idx_[k_ - 1])) return;
      --i;
    } else {
      ++count_;
    }
    for (; i > 0 && (d < d2_[i - 1] || (d == d2_[i - 1] && id < idx_[i - 1])); --i) {
      d2_[i] = d2_[i - 1];
      idx_[i] = idx_[i - 1];
    }
    d2_[i] = d;
    idx_[i] = id;
  }

 private:
  std::size_t k_;
  std::size_t count_ = 0;
  std::vector<double> d2_;
  std::vector<std::uint32_t> idx_;
};

struct Grid {
  Eigen::Vector3d lo;
  double h = 0.0, inv_h = 0.0;
  std::array<std::int64_t, 3> dims{};
  std::vector<std::uint32_t> start;  // cell c holds sorted points [start[c], start[c+1])
  std::vector<double> xyz;           // cell-sorted coordinates, 3 per point
  std::vector<std::uint32_t> id;     // cell-sorted point → caller index

  std::int64_t axis_cell(double v, int a) const {
    const auto c = static_cast<std::int64_t>(std::floor((v - lo(a)) * inv_h));
    return std::clamp<std::int64_t>(c, 0, dims[static_cast<std::size_t>(a)] - 1);
  }
  std::size_t cell(std::int64_t x, std::int64_t y, std::int64_t z) const {
    return static_cast<std::size_t>((z * dims[1] + y) * dims[0] + x);
  }
};

}  // namespace

bool grid_knn_graph(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, std::size_t k,
                    int threads, KnnGraph& graph) {
  const auto n = static_cast<std::size_t>(points.cols());
  if (n < 64 || k == 0 || morton_order.size() != n) return false;
  double radius = typical_radius(points, morton_order, k);
  Grid g;
  g.lo = points.rowwise().minCoeff();
  const Eigen::Vector3d extent = points.rowwise().maxCoeff() - g.lo;
  if (!(radius > 0.0) || !std::isfinite(radius) || !extent.allFinite()) return false;
  g.h = kCellPerRadius * radius;
  const double max_cells = kMaxCellsPerPoint * static_cast<double>(n) + 1024.0;
  auto cells_for = [&](double h) {
    return (std::floor(extent.x() / h) + 1) * (std::floor(extent.y() / h) + 1) * (std::floor(extent.z() / h) + 1);
  };
  if (cells_for(g.h) > max_cells) g.h *= std::cbrt(cells_for(g.h) / max_cells) * 1.01;
  while (cells_for(g.h) > max_cells) g.h *= 1.1;
  g.inv_h = 1.0 / g.h;
  for (int a = 0; a < 3; ++a) g.dims[static_cast<std::size_t>(a)] = static_cast<std::int64_t>(std::floor(extent(a) / g.h)) + 1;
  const std::size_t cells = static_cast<std::size_t>(g.dims[0] * g.dims[1] * g.dims[2]);

  // Counting sort by cell; within a cell by index (stable), so the layout is deterministic.
  std::vector<std::uint32_t> cell_of(n);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const auto p = points.col(static_cast<Eigen::Index>(i));
        cell_of[i] = static_cast<std::uint32_t>(g.cell(g.axis_cell(p.x(), 0), g.axis_cell(p.y(), 1), g.axis_cell(p.z(), 2)));
      }
    });
  });
  g.start.assign(cells + 1, 0);
  for (std::size_t i = 0; i < n; ++i) ++g.start[cell_of[i] + 1];
  double occupancy = 0.0;  // mean number of points sharing a point's cell
  for (std::size_t c = 0; c < cells; ++c) {
    occupancy += static_cast<double>(g.start[c + 1]) * static_cast<double>(g.start[c + 1]);
    g.start[c + 1] += g.start[c];
  }
  if (occupancy / static_cast<double>(n) > kMaxMeanOccupancy * static_cast<double>(k)) return false;
  g.xyz.resize(3 * n);
  g.id.resize(n);
  {
    std::vector<std::uint32_t> fill(g.start.begin(), g.start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t s = fill[cell_of[i]]++;
      g.id[s] = static_cast<std::uint32_t>(i);
      const auto p = points.col(static_cast<Eigen::Index>(i));
      g.xyz[3 * s] = p.x();
      g.xyz[3 * s + 1] = p.y();
      g.xyz[3 * s + 2] = p.z();
    }
  }
  // Rounding in the cell assignment can put a point up to a few ulps on the wrong side of a
  // cell face; the stopping bound is shrunk by far more than that.
  const double slack = 1e-9 * (extent.maxCoeff() + g.lo.cwiseAbs().maxCoeff() + 1e-300);

  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      TopK top(k);
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::uint32_t self = g.id[s];
        const double* q = g.xyz.data() + 3 * s;
        std::array<std::int64_t, 3> c0{}, c1{};
        for (int a = 0; a < 3; ++a) {
          const std::int64_t c = g.axis_cell(q[a], a);
          c0[static_cast<std::size_t>(a)] = std::max<std::int64_t>(0, c - 1);
          c1[static_cast<std::size_t>(a)] = std::min<std::int64_t>(g.dims[static_cast<std::size_t>(a)] - 1, c + 1);
        }
        // The block scanned so far (empty before the first pass): a grown block only
        // offers the points of its new cells. TopK keeps the k smallest (distance, index)
        // pairs, a strict total order, so the result does not depend on the offer order.
        std::array<std::int64_t, 3> s0{0, 0, 0}, s1{-1, -1, -1};
        top.reset();
        for (;;) {
          auto scan_run = [&](std::int64_t x0, std::int64_t x1, std::int64_t y, std::int64_t z) {
            if (x0 > x1) return;
            const std::uint32_t b = g.start[g.cell(x0, y, z)], e = g.start[g.cell(x1, y, z) + 1];
            for (std::uint32_t t = b; t < e; ++t) {
              if (g.id[t] == self) continue;
              top.offer(dist_sq(q, g.xyz.data() + 3 * t), g.id[t]);
            }
          };
          // One grid row of the block is one contiguous run of sorted points; a row already
          // partly scanned only gets its new ends.
          auto scan_row = [&](std::int64_t y, std::int64_t z) {
            if (y >= s0[1] && y <= s1[1] && z >= s0[2] && z <= s1[2]) {
              scan_run(c0[0], s0[0] - 1, y, z);
              scan_run(s1[0] + 1, c1[0], y, z);
            } else {
              scan_run(c0[0], c1[0], y, z);
            }
          };
          // The query's own row first, so the nearest candidates usually arrive first.
          const std::int64_t qy = std::clamp(g.axis_cell(q[1], 1), c0[1], c1[1]);
          const std::int64_t qz = std::clamp(g.axis_cell(q[2], 2), c0[2], c1[2]);
          scan_row(qy, qz);
          for (std::int64_t z = c0[2]; z <= c1[2]; ++z) {
            for (std::int64_t y = c0[1]; y <= c1[1]; ++y) {
              if (y != qy || z != qz) scan_row(y, z);
            }
          }
          s0 = c0;
          s1 = c1;
          // Every unseen point lies outside the block: at least `bound` away.
          double bound = std::numeric_limits<double>::infinity();
          bool whole = true;
          for (std::size_t a = 0; a < 3; ++a) {
            if (c0[a] > 0) {
              bound = std::min(bound, q[a] - (g.lo(static_cast<Eigen::Index>(a)) + static_cast<double>(c0[a]) * g.h));
              whole = false;
            }
            if (c1[a] < g.dims[a] - 1) {
              bound = std::min(bound, g.lo(static_cast<Eigen::Index>(a)) + static_cast<double>(c1[a] + 1) * g.h - q[a]);
              whole = false;
            }
          }
          const bool full = top.full();
          if (whole) break;
          bound -= slack;
          if (full && bound > 0.0 && top.worst() < bound * bound) break;
          // Grow the block to cover the ball of the current k-th distance (or by one ring
          // when that is not yet known or gives nothing new); at most the whole grid.
          bool grew = false;
          const double reach = full ? std::sqrt(top.worst()) + 2.0 * slack : -1.0;
          for (std::size_t a = 0; a < 3; ++a) {
            const auto ai = static_cast<int>(a);
            std::int64_t lo = c0[a] - 1, hi = c1[a] + 1;
            if (reach >= 0.0) {
              lo = std::min(c0[a], g.axis_cell(q[a] - reach, ai));
              hi = std::max(c1[a], g.axis_cell(q[a] + reach, ai));
            }
            lo = std::max<std::int64_t>(0, lo);
            hi = std::min<std::int64_t>(g.dims[a] - 1, hi);
            grew = grew || lo != c0[a] || hi != c1[a];
            c0[a] = lo;
            c1[a] = hi;
          }
          if (!grew) {
            for (std::size_t a = 0; a < 3; ++a) {
              c0[a] = std::max<std::int64_t>(0, c0[a] - 1);
              c1[a] = std::min<std::int64_t>(g.dims[a] - 1, c1[a] + 1);
            }
          }
        }
        std::copy_n(top.idx(), k, graph.indices.data() + std::size_t{self} * k);
        float* out = graph.dist_sq.data() + std::size_t{self} * k;
        for (std::size_t t = 0; t < k; ++t) out[t] = static_cast<float>(top.d2()[t]);
      }
    });
  });
  return true;
}

}  // namespace tessera::detail
