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
// A query first keeps the candidates within this × the previous query's k-th distance
// (squared here): about 1.4 k of them on a surface, so the sort that picks the k best is short.
constexpr double kGuessFactorSq = 1.2 * 1.2;
// Up to this many, the filtered candidates are ranked by counting instead of sorted.
constexpr std::size_t kMaxRanked = 64;
// At most this many cells per point (the dense offset array stays O(n)).
constexpr double kMaxCellsPerPoint = 8.0;
// A grid whose points see on average more than this × k others in their own cell is too
// unbalanced (outliers stretched the box): the kd-tree is used instead.
constexpr double kMaxMeanOccupancy = 16.0;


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
      if (u != s) d.push_back(knn_dist_sq(q, points.col(order[u]).data()));
    }
    if (d.size() < k) continue;
    std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(k - 1), d.end());
    radii.push_back(d[k - 1]);
  }
  if (radii.empty()) return 0.0;
  std::nth_element(radii.begin(), radii.begin() + static_cast<std::ptrdiff_t>(radii.size() / 2), radii.end());
  return std::sqrt(radii[radii.size() / 2]);
}

// A neighbour candidate: squared distance and caller index. Candidates are ranked by
// (distance, index), a strict total order, so the k best of any set do not depend on the
// order the set was gathered in.
struct Candidate {
  double d_sq;
  std::uint32_t id;
};
inline bool before(const Candidate& a, const Candidate& b) { return a.d_sq < b.d_sq || (a.d_sq == b.d_sq && a.id < b.id); }

// Per-thread buffers of one query. A pass gathers the squared distances of all points in
// its new cells in one branch-free loop, then keeps the k best of (previous best ∪ new)
// by one selection of the k-th distance and a sort of the few at or below it; offering
// candidates one by one to an insertion-sorted list was dominated by mispredicted
// branches (half the kNN time at k = 15).
struct Scratch {
  std::vector<double> d_sq;         // gathered distances
  std::vector<std::uint32_t> slot;  // their cell-sorted slots
  std::vector<double> select;       // copy for nth_element
  std::vector<Candidate> best;      // the k best so far, sorted by before()
  std::vector<Candidate> merged;
};

// Keeps the k best of scratch.best ∪ the gathered candidates (slots mapped to caller ids).
void merge_best(Scratch& sc, std::size_t gathered, std::size_t k, const std::uint32_t* id) {
  auto& best = sc.best;
  // With k known, a new candidate farther than the current k-th can never enter.
  const bool full = best.size() == k;
  const double worst = full ? best.back().d_sq : std::numeric_limits<double>::infinity();
  std::size_t kept = 0;
  for (std::size_t t = 0; t < gathered; ++t) {
    if (sc.d_sq[t] <= worst) {
      sc.d_sq[kept] = sc.d_sq[t];
      sc.slot[kept] = sc.slot[t];
      ++kept;
    }
  }
  if (kept == 0) return;
  const std::size_t total = best.size() + kept;
  double cut = std::numeric_limits<double>::infinity();
  if (total > k) {
    // The k-th smallest distance of the union: everything strictly below it is in, ties at
    // it are decided by index in the sort below.
    sc.select.assign(sc.d_sq.begin(), sc.d_sq.begin() + static_cast<std::ptrdiff_t>(kept));
    for (const Candidate& c : best) sc.select.push_back(c.d_sq);
    std::nth_element(sc.select.begin(), sc.select.begin() + static_cast<std::ptrdiff_t>(k - 1), sc.select.end());
    cut = sc.select[k - 1];
  }
  auto& merged = sc.merged;
  merged.clear();
  for (const Candidate& c : best) {
    if (c.d_sq <= cut) merged.push_back(c);
  }
  for (std::size_t t = 0; t < kept; ++t) {
    if (sc.d_sq[t] <= cut) merged.push_back({sc.d_sq[t], id[sc.slot[t]]});
  }
  std::sort(merged.begin(), merged.end(), before);
  if (merged.size() > k) merged.resize(k);
  best.swap(merged);
}

struct Grid {
  Eigen::Vector3d lo;
  double h = 0.0, inv_h = 0.0;
  std::array<std::int64_t, 3> dims{};
  std::vector<std::uint32_t> start;  // cell c holds sorted points [start[c], start[c+1])
  std::vector<double> x, y, z;       // cell-sorted coordinates (one array per axis: the
                                     // distance loop over a run vectorises)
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
                    int threads, KnnGraph& graph, const std::uint32_t* label) {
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
  g.x.resize(n);
  g.y.resize(n);
  g.z.resize(n);
  g.id.resize(n);
  {
    std::vector<std::uint32_t> fill(g.start.begin(), g.start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t s = fill[cell_of[i]]++;
      g.id[s] = static_cast<std::uint32_t>(i);
      const auto p = points.col(static_cast<Eigen::Index>(i));
      g.x[s] = p.x();
      g.y[s] = p.y();
      g.z[s] = p.z();
    }
  }
  // Rounding in the cell assignment can put a point up to a few ulps on the wrong side of a
  // cell face; the stopping bound is shrunk by far more than that.
  const double slack = 1e-9 * (extent.maxCoeff() + g.lo.cwiseAbs().maxCoeff() + 1e-300);

  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      Scratch sc;
      sc.best.reserve(k);
      double guess_sq = 0.0;  // squared k-th distance of the previous query × kGuessFactorSq
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::uint32_t self = g.id[s];
        const double q[3] = {g.x[s], g.y[s], g.z[s]};
        std::array<std::int64_t, 3> c0{}, c1{};
        for (int a = 0; a < 3; ++a) {
          const std::int64_t c = g.axis_cell(q[a], a);
          c0[static_cast<std::size_t>(a)] = std::max<std::int64_t>(0, c - 1);
          c1[static_cast<std::size_t>(a)] = std::min<std::int64_t>(g.dims[static_cast<std::size_t>(a)] - 1, c + 1);
        }
        // The block scanned so far (empty before the first pass): a grown block only
        // gathers the points of its new cells.
        std::array<std::int64_t, 3> s0{0, 0, 0}, s1{-1, -1, -1};
        sc.best.clear();
        for (;;) {
          std::size_t gathered = 0;
          std::size_t self_pos = std::numeric_limits<std::size_t>::max();
          auto scan_run = [&](std::int64_t x0, std::int64_t x1, std::int64_t y, std::int64_t z) {
            if (x0 > x1) return;
            const std::uint32_t b = g.start[g.cell(x0, y, z)], e = g.start[g.cell(x1, y, z) + 1];
            if (sc.d_sq.size() < 2 * (gathered + (e - b))) {  // twice: room for the filtered copy
              sc.d_sq.resize(4 * (gathered + (e - b)));
              sc.slot.resize(sc.d_sq.size());
            }
            double* out = sc.d_sq.data() + gathered;
            std::uint32_t* slot = sc.slot.data() + gathered;
            const double* px = g.x.data();
            const double* py = g.y.data();
            const double* pz = g.z.data();
            for (std::uint32_t t = b; t < e; ++t) {
              // Exactly knn_dist_sq(q, p): ((0 + dx²) + dy²) + dz², and 0 + dx² = dx².
              const double dx = q[0] - px[t], dy = q[1] - py[t], dz = q[2] - pz[t];
              out[t - b] = (dx * dx + dy * dy) + dz * dz;
              slot[t - b] = t;
            }
            if (s >= b && s < e) self_pos = gathered + (s - b);
            gathered += e - b;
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
          for (std::int64_t z = c0[2]; z <= c1[2]; ++z) {
            for (std::int64_t y = c0[1]; y <= c1[1]; ++y) scan_row(y, z);
          }
          // The query itself is excluded by its slot (the order of the gathered ones is free).
          if (self_pos < gathered) {
            --gathered;
            sc.d_sq[self_pos] = sc.d_sq[gathered];
            sc.slot[self_pos] = sc.slot[gathered];
          }
          if (sc.best.empty() && guess_sq > 0.0 && gathered >= k) {
            // Neighbouring queries have similar k-th distances: keep only candidates within
            // a little more than the previous query's. When at least k pass, the k best are
            // among them (exact); else fall back to the whole set.
            std::size_t passed = 0;
            for (std::size_t t = 0; t < gathered; ++t) {
              sc.d_sq[gathered + passed] = sc.d_sq[t];
              sc.slot[gathered + passed] = sc.slot[t];
              passed += sc.d_sq[t] <= guess_sq ? 1 : 0;
            }
            if (passed >= k && passed <= kMaxRanked) {
              // Rank of each = how many precede it by (distance, index): branch-free, and
              // the ranks are distinct because the order is strict.
              const double* dd = sc.d_sq.data() + gathered;
              std::array<std::uint32_t, kMaxRanked> ids;
              for (std::size_t t = 0; t < passed; ++t) ids[t] = g.id[sc.slot[gathered + t]];
              sc.best.resize(k);
              for (std::size_t i = 0; i < passed; ++i) {
                const double di = dd[i];
                const std::uint32_t ii = ids[i];
                std::uint32_t rank = 0;
                for (std::size_t j = 0; j < passed; ++j) {
                  rank += static_cast<std::uint32_t>((dd[j] < di) | ((dd[j] == di) & (ids[j] < ii)));
                }
                if (rank < k) sc.best[rank] = {di, ii};
              }
              gathered = 0;
            } else if (passed >= k) {
              auto& m = sc.merged;
              m.resize(passed);
              for (std::size_t t = 0; t < passed; ++t) m[t] = {sc.d_sq[gathered + t], g.id[sc.slot[gathered + t]]};
              std::sort(m.begin(), m.end(), before);
              m.resize(k);
              sc.best.swap(m);
              gathered = 0;
            }
          }
          merge_best(sc, gathered, k, g.id.data());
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
          const bool full = sc.best.size() == k;
          if (whole) break;
          bound -= slack;
          if (full && bound > 0.0 && sc.best.back().d_sq < bound * bound) break;
          // Grow the block to cover the ball of the current k-th distance (or by one ring
          // when that is not yet known or gives nothing new); at most the whole grid.
          bool grew = false;
          const double reach = full ? std::sqrt(sc.best.back().d_sq) + 2.0 * slack : -1.0;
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
        guess_sq = sc.best.size() == k ? kGuessFactorSq * sc.best.back().d_sq : 0.0;
        const std::size_t row = label != nullptr ? label[self] : self;
        std::uint32_t* out_idx = graph.indices.data() + row * k;
        float* out_d = graph.dist_sq.data() + row * k;
        for (std::size_t t = 0; t < k; ++t) {
          out_idx[t] = label != nullptr ? label[sc.best[t].id] : sc.best[t].id;
          out_d[t] = static_cast<float>(sc.best[t].d_sq);
        }
      }
    });
  });
  return true;
}

}  // namespace tessera::detail
