// SMO for the SVDD dual (DESIGN.md §3) on a truncated Gaussian kernel.
//
// Working pair (Fan, Chen & Lin 2005, "Working set selection using second order
// information", WSS 2 specialised to one class, y ≡ +1): with G = K̃α,
//   i = argmin { G_t : α_t < C }                     (steepest feasible increase)
//   j = argmin { −b_t² / a_t : α_t > 0, b_t > 0 },   b_t = G_t − G_i, a_t = 2 − 2 K̃_it
// then α_i += δ, α_j −= δ with δ = b_j / a_j clipped to the box: the exact minimiser of the
// objective along that pair. Only the neighbours of i and j (their kernel rows) change G, so
// G is kept exact for every point at all times and shrinking (LIBSVM §4's rule) only shortens
// the selection scans; no gradient reconstruction is ever needed.

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "core/parallel.hpp"
#include "kernel/svdd_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/kernel/svdd.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {
namespace {

[[noreturn]] void invalid(const std::string& message) { throw Error(ErrorCode::kInvalidArgument, message); }

void check_options(std::size_t n, const SvddOptions& o) {
  if (n == 0) throw Error(ErrorCode::kDegenerate, "svdd: the point set is empty");
  if (!(o.gamma > 0.0) || !std::isfinite(o.gamma)) invalid("svdd: gamma must be a positive finite number, got " + std::to_string(o.gamma));
  if (!(o.C > 0.0) || !std::isfinite(o.C)) invalid("svdd: C must be a positive finite number, got " + std::to_string(o.C));
  if (static_cast<double>(n) * o.C < 1.0 - 1e-12)
    invalid("svdd: C = " + std::to_string(o.C) + " is infeasible for " + std::to_string(n) +
            " points: n*C must be at least 1 (sum of weights is 1), use C >= " + std::to_string(1.0 / static_cast<double>(n)));
  if (!(o.kkt_tolerance > 0.0) || !std::isfinite(o.kkt_tolerance)) invalid("svdd: kkt_tolerance must be > 0");
  // Below 1e-300 the exponent of exp(−γ r_c²) leaves the normal range of a double.
  if (!(o.kernel_tolerance >= 1e-300 && o.kernel_tolerance < 1.0)) invalid("svdd: kernel_tolerance must be in [1e-300, 1)");
}

// Kernel rows as a few contiguous runs of variables. The solver numbers the points in
// "column order": columns of side h = r_c/4 in x and y (ascending column key), and by z inside
// a column (ties by index). The points within r_c of x_i then lie in at most 9 × 9 columns,
// and within each column in one z-interval [z_i − r_c, z_i + r_c], i.e. one contiguous run of
// variables. A row stores those runs with a dense kernel value per variable, exactly 0 where
// ‖x_t − x_i‖ > r_c (adding 0 leaves a gradient entry unchanged, so this is the truncated
// kernel K̃ exactly). Contiguous runs make the gradient update and the selection-structure
// update streaming loops; the squared distance is computed the same way in both directions,
// so K̃ stays exactly symmetric.
class ColumnGrid {
 public:
  ColumnGrid(const Eigen::Matrix3Xd& p, double cutoff) : n_(static_cast<std::size_t>(p.cols())), cutoff_(cutoff) {
    lo_ = p.rowwise().minCoeff();
    const double extent = (p.rowwise().maxCoeff() - lo_).maxCoeff();
    // 31 bits per axis in the key; beyond that the columns grow (more zeros, same rows).
    h_ = std::max({cutoff / kColumnsPerCutoff, extent / static_cast<double>(kMaxCell - 1), 1e-300});
    struct Key {
      std::uint64_t column;
      double z;
      std::uint32_t index;
      bool operator<(const Key& o) const {
        if (column != o.column) return column < o.column;
        if (z != o.z) return z < o.z;
        return index < o.index;
      }
    };
    std::vector<Key> keyed(n_);
    for (std::size_t i = 0; i < n_; ++i) {
      const auto c = static_cast<Eigen::Index>(i);
      keyed[i] = {pack(cell(p(0, c), 0), cell(p(1, c), 1)), p(2, c), static_cast<std::uint32_t>(i)};
    }
    std::sort(keyed.begin(), keyed.end());
    order_.resize(n_);
    xyz_.resize(3 * n_);
    for (std::size_t s = 0; s < n_; ++s) {
      const std::uint32_t i = keyed[s].index;
      order_[s] = i;
      for (int d = 0; d < 3; ++d) xyz_[3 * s + static_cast<std::size_t>(d)] = p(d, i);
      if (s == 0 || keyed[s].column != keyed[s - 1].column) {
        keys_.push_back(keyed[s].column);
        start_.push_back(static_cast<std::uint32_t>(s));
      }
    }
    start_.push_back(static_cast<std::uint32_t>(n_));
  }

  /// slot → index of the point in the caller's order.
  const std::vector<std::uint32_t>& order() const { return order_; }

  // Row of slot i: runs [begin, end) and one value per variable of each run, concatenated.
  // Values are computed in double (in `scratch` for float rows) and rounded once.
  template <class Value>
  void row(std::uint32_t i, double gamma, detail::KernelRow<Value>& out, std::vector<double>& scratch) const {
    out.runs.clear();
    std::size_t total = 0;
    const double* x = &xyz_[3 * static_cast<std::size_t>(i)];
    const double cut_sq = cutoff_ * cutoff_;
    const std::int64_t cx = cell(x[0], 0), cy = cell(x[1], 1);
    const std::int64_t reach = static_cast<std::int64_t>(std::ceil(cutoff_ / h_));
    for (std::int64_t ax = std::max<std::int64_t>(cx - reach, 0); ax <= std::min(cx + reach, kMaxCell - 1); ++ax) {
      const std::int64_t ay0 = std::max<std::int64_t>(cy - reach, 0), ay1 = std::min(cy + reach, kMaxCell - 1);
      // The columns (ax, ay0..ay1) have consecutive keys: one search finds the first.
      auto it = std::lower_bound(keys_.begin(), keys_.end(), pack(ax, ay0));
      for (; it != keys_.end() && *it <= pack(ax, ay1); ++it) {
        const std::size_t c = static_cast<std::size_t>(it - keys_.begin());
        std::size_t s0 = start_[c], s1 = start_[c + 1];
        // z-interval by bisection on the column's sorted z.
        const double zlo = x[2] - cutoff_, zhi = x[2] + cutoff_;
        std::size_t lo = s0, hi = s1;
        while (lo < hi) {
          const std::size_t m = (lo + hi) / 2;
          if (xyz_[3 * m + 2] < zlo) lo = m + 1; else hi = m;
        }
        s0 = lo;
        hi = s1;
        while (lo < hi) {
          const std::size_t m = (lo + hi) / 2;
          if (xyz_[3 * m + 2] <= zhi) lo = m + 1; else hi = m;
        }
        s1 = lo;
        // Trim variables beyond the cut-off at both ends of the run.
        auto d_sq = [&](std::size_t s) {
          const double ex = x[0] - xyz_[3 * s], ey = x[1] - xyz_[3 * s + 1], ez = x[2] - xyz_[3 * s + 2];
          return ex * ex + ey * ey + ez * ez;
        };
        while (s0 < s1 && d_sq(s0) > cut_sq) ++s0;
        while (s1 > s0 && d_sq(s1 - 1) > cut_sq) --s1;
        if (s0 == s1) continue;
        out.runs.push_back({static_cast<std::uint32_t>(s0), static_cast<std::uint32_t>(s1)});
        total += s1 - s0;
      }
    }
    // Squared distances for every variable of the runs, then the kernel values in one
    // contiguous pass (vectorised exp, zero beyond the cut-off): sized once, no push_back.
    auto fill = [&](std::vector<double>& d) {
      d.resize(total);
      double* v = d.data();
      for (const auto& run : out.runs)
        for (std::size_t s = run[0]; s < run[1]; ++s) {
          const double ex = x[0] - xyz_[3 * s], ey = x[1] - xyz_[3 * s + 1], ez = x[2] - xyz_[3 * s + 2];
          *v++ = ex * ex + ey * ey + ez * ez;
        }
      out.nonzeros = detail::gaussian_from_dist_sq(d.data(), total, gamma, cut_sq);
    };
    if constexpr (std::is_same_v<Value, double>) {
      fill(out.value);
    } else {
      fill(scratch);
      out.value.assign(scratch.begin(), scratch.end());  // rounded to nearest
    }
  }

 private:
  static constexpr double kColumnsPerCutoff = 4.0;
  static constexpr std::int64_t kMaxCell = std::int64_t{1} << 31;
  static std::uint64_t pack(std::int64_t x, std::int64_t y) { return (static_cast<std::uint64_t>(x) << 32) | static_cast<std::uint64_t>(y); }
  std::int64_t cell(double v, int d) const {
    return std::clamp<std::int64_t>(static_cast<std::int64_t>(std::floor((v - lo_[d]) / h_)), 0, kMaxCell - 1);
  }

  std::size_t n_;
  double cutoff_;
  Eigen::Vector3d lo_;
  double h_ = 1.0;
  std::vector<std::uint32_t> order_;
  std::vector<double> xyz_;           // coordinates in slot order
  std::vector<std::uint64_t> keys_;   // occupied columns, ascending
  std::vector<std::uint32_t> start_;  // their first slot; start_.back() = n
};

// Kernel rows on demand. Rows are cached until the memory budget is exhausted, then the cache
// is flushed wholesale (the working set after shrinking is small, so that is rare).
template <class Value>
class RowCache {
 public:
  using Row = detail::KernelRow<Value>;
  RowCache(const ColumnGrid& grid, std::size_t n, double gamma, std::size_t budget_bytes)
      : grid_(grid), gamma_(gamma), budget_(budget_bytes), slot_(n, -1) {}

  // Makes sure both rows are resident; the returned references stay valid until the next call.
  void fetch_pair(std::uint32_t i, std::uint32_t j, const Row*& ri, const Row*& rj) {
    if (used_ > budget_) flush();
    ri = &get(i);
    rj = &get(j);
  }
  const Row& get(std::uint32_t i) {
    if (slot_[i] >= 0) return *rows_[static_cast<std::size_t>(slot_[i])];
    auto row = std::make_unique<Row>();
    grid_.row(i, gamma_, *row, scratch_);
    used_ += row->value.size() * sizeof(Value) + row->runs.size() * sizeof(row->runs[0]) + sizeof(Row);
    ++computed_;
    entries_ += row->nonzeros;
    slot_[i] = static_cast<std::int32_t>(rows_.size());
    owner_.push_back(i);
    rows_.push_back(std::move(row));
    return *rows_.back();
  }
  std::size_t computed() const { return computed_; }
  double mean_row_size() const { return computed_ == 0 ? 0.0 : static_cast<double>(entries_) / static_cast<double>(computed_); }

 private:
  void flush() {
    for (std::uint32_t o : owner_) slot_[o] = -1;
    owner_.clear();
    rows_.clear();
    used_ = 0;
  }
  const ColumnGrid& grid_;
  double gamma_;
  std::size_t budget_;
  std::size_t used_ = 0;
  std::size_t computed_ = 0;
  std::size_t entries_ = 0;
  std::vector<std::int32_t> slot_;
  std::vector<std::uint32_t> owner_;
  std::vector<std::unique_ptr<Row>> rows_;
  std::vector<double> scratch_;
};

}  // namespace

namespace detail {

double cutoff_radius(double gamma, double kernel_tolerance) { return std::sqrt(std::log(1.0 / kernel_tolerance) / gamma); }

// Kernel rows need tens of millions of exponentials of arguments in [−ln(1/tol), 0]; glibc's
// scalar exp was ~7% of the bunny solve. Cody–Waite reduction with the fdlibm split of ln 2
// (k·ln2_hi is exact for |k| < 2^20), then e^r by Horner; only arithmetic and integer bit
// operations (no branch, no select: GCC 12 will not if-convert a double comparison at the
// baseline ISA), so loops over it vectorise.
namespace {
inline double exp_core(double x) {
  constexpr double kLog2e = 1.4426950408889634074;
  constexpr double kLn2Hi = 6.93147180369123816490e-01;
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  constexpr double kShifter = 6755399441055744.0;  // 1.5·2^52: adding it rounds to an integer
  const double t = x * kLog2e + kShifter;  // k = nearest integer to x/ln2, in t's low bits
  const double k = t - kShifter;
  const double r = (x - k * kLn2Hi) - k * kLn2Lo;
  // Taylor to degree 13: |r| ≤ 0.3466 leaves a remainder < 0.3466^14/14! < 5e-18 · e^r.
  double p = 1.0 / 6227020800.0;
  p = p * r + 1.0 / 479001600.0;
  p = p * r + 1.0 / 39916800.0;
  p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0;
  p = p * r + 1.0 / 40320.0;
  p = p * r + 1.0 / 5040.0;
  p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0;
  p = p * r + 1.0 / 24.0;
  p = p * r + 1.0 / 6.0;
  p = p * r + 0.5;
  p = p * r + 1.0;
  p = p * r + 1.0;
  // t's bits are those of 1.5·2^52 plus k in the low mantissa bits; (bits + 1023) << 52 keeps
  // only the low 12 bits, i.e. the biased exponent k + 1023 ∈ [13, 1023] of 2^k for x ≥ −700.
  const std::uint64_t bits = (std::bit_cast<std::uint64_t>(t) + 1023) << 52;
  return p * std::bit_cast<double>(bits);
}
}  // namespace

double exp_nonpositive(double x) { return exp_core(x); }

std::size_t gaussian_from_dist_sq(double* v, std::size_t n, double gamma, double cut_sq) {
  std::uint64_t inside = 0;
  for (std::size_t q = 0; q < n; ++q) {
    const double d_sq = v[q];
    const double e = exp_core(-gamma * d_sq);  // garbage beyond the cut-off, masked below
    // Sign bit of cut² − d²: 1 exactly when d² > cut² (d² ≥ 0, so no −0 case). As a mask it
    // zeroes e without a select.
    const std::uint64_t outside = std::bit_cast<std::uint64_t>(cut_sq - d_sq) >> 63;
    inside += 1 - outside;
    v[q] = std::bit_cast<double>(std::bit_cast<std::uint64_t>(e) & (outside - 1));
  }
  return static_cast<std::size_t>(inside);
}

}  // namespace detail

double median_spacing(const KnnIndex& index, int threads) {
  if (index.size() < 2) throw Error(ErrorCode::kDegenerate, "median spacing needs at least 2 points");
  KnnGraph g = knn_graph(index, {.k = 1, .threads = threads});
  std::vector<double> d(g.dist_sq.begin(), g.dist_sq.end());
  const auto mid = d.begin() + static_cast<std::ptrdiff_t>((d.size() - 1) / 2);
  std::nth_element(d.begin(), mid, d.end());
  return std::sqrt(*mid);
}

double gamma_from_spacing(double spacing, double factor) {
  if (!(spacing > 0.0) || !std::isfinite(spacing)) invalid("gamma from spacing: the sample spacing must be positive (all points identical?)");
  if (!(factor > 0.0) || !std::isfinite(factor)) invalid("gamma from spacing: the spacing factor must be positive");
  const double sigma = factor * spacing;
  return 1.0 / (2.0 * sigma * sigma);
}

double c_from_outlier_fraction(double fraction, std::size_t n) {
  if (n == 0) throw Error(ErrorCode::kDegenerate, "outlier fraction: the point set is empty");
  if (!(fraction <= 1.0) || std::isnan(fraction)) invalid("outlier fraction must be in [0, 1], got " + std::to_string(fraction));
  if (fraction <= 0.0) return 1.0;
  return std::min(1.0, 1.0 / (fraction * static_cast<double>(n)));
}

SvddSolution solve_svdd(const Eigen::Matrix3Xd& points, const SvddOptions& options) {
  if (!points.allFinite()) invalid("svdd: point coordinates must be finite");
  check_options(static_cast<std::size_t>(points.cols()), options);
  KnnIndex index(points);
  return solve_svdd(index, options);
}

namespace {

// Two-level tournament over the variables: per block of 32 and per group of 32 blocks, the
// minimum of G over {α < C, active} (candidates for i) and the maximum over {α > 0, active}
// (for the violation and j's first-order fallback), ties by lowest index. Eligibility is kept
// as additive penalties (0 or +∞) so a block's extremes are plain min/max loops over
// G + penalty; the block holding an extreme is found through the groups and its lowest
// variable attaining it by one scan. A pair update changes G only on two kernel rows, so only
// the blocks those rows touch are recomputed, in one ascending sweep over both rows' runs.
// Sizes measured on the bunny LIBSVM problem: 32 × 32 is ~15% faster than 16 × 64 (fewer
// block recomputes per row, each a longer streaming loop), 8 and 64 per block are slower.
class Tournament {
 public:
  static constexpr std::size_t kShift = 5;       // 32 variables per block
  static constexpr std::size_t kBlock = std::size_t{1} << kShift;
  static constexpr std::size_t kGroupShift = 5;  // 32 blocks per group
  static constexpr double kInf = std::numeric_limits<double>::infinity();
  Tournament(const std::vector<double>& g, const std::vector<double>& up_pen, const std::vector<double>& low_pen)
      : g_(g), up_pen_(up_pen), low_pen_(low_pen), n_(g.size()) {
    nb_ = (n_ + kBlock - 1) >> kShift;
    ng_ = (nb_ + (std::size_t{1} << kGroupShift) - 1) >> kGroupShift;
    bup_.resize(nb_);
    blow_.resize(nb_);
    grp_.resize(ng_);
    rebuild();
  }
  struct Best {
    double up = kInf;
    std::int64_t up_arg = -1;
    double low = -kInf;
    std::int64_t low_arg = -1;
  };
  void rebuild() {
    for (std::size_t b = 0; b < nb_; ++b) block(b);
    for (std::size_t q = 0; q < ng_; ++q) group(q);
  }
  // Recomputes the blocks that meet runs of either sorted list (each once, in ascending order:
  // the two rows are merged on the fly) and then their groups.
  void update_rows(const std::vector<std::array<std::uint32_t, 2>>& a, const std::vector<std::array<std::uint32_t, 2>>& b) {
    std::size_t ia = 0, ib = 0, next = 0;  // blocks below `next` are done
    std::size_t last_group = ~std::size_t{0};
    auto blocks = [&](std::uint32_t s0, std::uint32_t s1) {
      for (std::size_t q = std::max<std::size_t>(s0 >> kShift, next), e = ((s1 - 1) >> kShift); q <= e; ++q) {
        block(q);
        const std::size_t g = q >> kGroupShift;
        if (g != last_group) {
          if (last_group != ~std::size_t{0}) group(last_group);
          last_group = g;
        }
      }
      next = std::max<std::size_t>(next, ((s1 - 1) >> kShift) + 1);
    };
    while (ia < a.size() || ib < b.size()) {
      const bool take_a = ib == b.size() || (ia < a.size() && a[ia][0] <= b[ib][0]);
      const auto& run = take_a ? a[ia++] : b[ib++];
      blocks(run[0], run[1]);
    }
    if (last_group != ~std::size_t{0}) group(last_group);
  }
  Best best() const {
    Best r;
    std::size_t qu = 0, ql = 0;
    for (std::size_t q = 0; q < ng_; ++q) {
      if (grp_[q].up < r.up) r.up = grp_[q].up, qu = q;
      if (grp_[q].low > r.low) r.low = grp_[q].low, ql = q;
    }
    if (r.up < kInf) {
      const std::size_t b = grp_[qu].up_block, end = std::min(n_, (b + 1) << kShift);
      for (std::size_t t = b << kShift; t < end; ++t)
        if (g_[t] + up_pen_[t] == r.up) {
          r.up_arg = static_cast<std::int64_t>(t);
          break;
        }
    }
    if (r.low > -kInf) {
      const std::size_t b = grp_[ql].low_block, end = std::min(n_, (b + 1) << kShift);
      for (std::size_t t = b << kShift; t < end; ++t)
        if (g_[t] - low_pen_[t] == r.low) {
          r.low_arg = static_cast<std::int64_t>(t);
          break;
        }
    }
    return r;
  }

 private:
  struct Group {
    double up = kInf, low = -kInf;
    std::size_t up_block = 0, low_block = 0;
  };
  void block(std::size_t b) {
    const std::size_t begin = b << kShift;
    const double* g = g_.data() + begin;
    const double* pu = up_pen_.data() + begin;
    const double* pl = low_pen_.data() + begin;
    double up[4] = {kInf, kInf, kInf, kInf}, low[4] = {-kInf, -kInf, -kInf, -kInf};
    if (begin + kBlock <= n_) {
#if defined(__SSE2__)
      // GCC keeps std::min/max reductions scalar (they are not associative for NaN and ±0; neither
      // occurs here: G is finite, penalties are 0 or ±∞), so pack two lanes by hand.
      __m128d u0 = _mm_set1_pd(kInf), u1 = u0, l0 = _mm_set1_pd(-kInf), l1 = l0;
      for (std::size_t t = 0; t < kBlock; t += 4) {
        const __m128d g0 = _mm_loadu_pd(g + t), g1 = _mm_loadu_pd(g + t + 2);
        u0 = _mm_min_pd(u0, _mm_add_pd(g0, _mm_loadu_pd(pu + t)));
        u1 = _mm_min_pd(u1, _mm_add_pd(g1, _mm_loadu_pd(pu + t + 2)));
        l0 = _mm_max_pd(l0, _mm_sub_pd(g0, _mm_loadu_pd(pl + t)));
        l1 = _mm_max_pd(l1, _mm_sub_pd(g1, _mm_loadu_pd(pl + t + 2)));
      }
      _mm_storeu_pd(up, u0);
      _mm_storeu_pd(up + 2, u1);
      _mm_storeu_pd(low, l0);
      _mm_storeu_pd(low + 2, l1);
#else
      // Four independent accumulators: no loop-carried dependency through one min/max.
      for (std::size_t t = 0; t < kBlock; t += 4)
        for (std::size_t l = 0; l < 4; ++l) {
          up[l] = std::min(up[l], g[t + l] + pu[t + l]);
          low[l] = std::max(low[l], g[t + l] - pl[t + l]);
        }
#endif
    } else {
      for (std::size_t t = 0; begin + t < n_; ++t) {
        up[0] = std::min(up[0], g[t] + pu[t]);
        low[0] = std::max(low[0], g[t] - pl[t]);
      }
    }
    bup_[b] = std::min(std::min(up[0], up[1]), std::min(up[2], up[3]));
    blow_[b] = std::max(std::max(low[0], low[1]), std::max(low[2], low[3]));
  }
  void group(std::size_t q) {
    Group r;
    const std::size_t end = std::min(nb_, (q + 1) << kGroupShift);
    for (std::size_t b = q << kGroupShift; b < end; ++b) {
      if (bup_[b] < r.up) r.up = bup_[b], r.up_block = b;
      if (blow_[b] > r.low) r.low = blow_[b], r.low_block = b;
    }
    grp_[q] = r;
  }
  const std::vector<double>& g_;
  const std::vector<double>& up_pen_;
  const std::vector<double>& low_pen_;
  std::size_t n_, nb_ = 0, ng_ = 0;
  std::vector<double> bup_, blow_;
  std::vector<Group> grp_;
};

}  // namespace

namespace {

struct SmoRun {
  std::vector<double> alpha, grad;
  std::size_t iterations = 0;
  double gap = 0.0;
  bool converged = false;
  std::size_t rows = 0;
  double mean_row = 0.0;
};

// Adds `scale` × row to `grad`, run by run (streaming loops).
// A cached row usually sits in the last-level cache; its runs are too short for the hardware
// prefetcher, and the scan for j touches it sparsely. Requesting all its lines up front lets
// the misses overlap instead of stalling one by one.
template <class Value>
void prefetch(const detail::KernelRow<Value>& row) {
  const char* p = reinterpret_cast<const char*>(row.value.data());
  const std::size_t bytes = row.value.size() * sizeof(Value);
  for (std::size_t b = 0; b < bytes; b += 64) __builtin_prefetch(p + b);
}

template <class Value>
void add_row(std::vector<double>& grad, const detail::KernelRow<Value>& row, double scale) {
  const Value* v = row.value.data();
  for (const auto& run : row.runs) {
    double* g = grad.data() + run[0];
    const std::size_t len = run[1] - run[0];
    for (std::size_t q = 0; q < len; ++q) g[q] += scale * static_cast<double>(v[q]);
    v += len;
  }
}

// SMO over the variables in the grid's slot order.
template <class Value>
SmoRun run_smo(const ColumnGrid& grid, std::size_t n, const SvddOptions& options, double C, double eps, std::size_t max_iter) {
  std::vector<double> alpha(n, 0.0);
  std::vector<double> grad(n, 0.0);
  RowCache<Value> cache(grid, n, options.gamma, options.cache_mb << 20);
  auto progress = [&](double f) { report(options.progress, "solve", f); };
  if (options.uniform_start && static_cast<double>(n) * C >= 1.0) {
    // α = 1/n for every point (feasible since n·C ≥ 1). On a surface sampled evenly the
    // optimum is close to that (most points are free support vectors of similar weight), so
    // SMO starts near a flat gradient instead of spreading the mass of ⌈1/C⌉ points over
    // the whole cloud. G = K̃α needs every row once; rows are independent, so they are
    // summed in parallel, each in its own slot (the same result for any thread count).
    const double a0 = 1.0 / static_cast<double>(n);
    std::fill(alpha.begin(), alpha.end(), a0);
    detail::with_threads(options.threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
        detail::KernelRow<Value> row;
        std::vector<double> scratch;
        for (std::size_t t = r.begin(); t != r.end(); ++t) {
          grid.row(static_cast<std::uint32_t>(t), options.gamma, row, scratch);
          double sum = 0.0;
          for (Value v : row.value) sum += static_cast<double>(v);
          grad[t] = sum * a0;
        }
      });
    });
  } else {
    // Start like LIBSVM's one-class solver (mass C on ⌈1/C⌉ points) but spread the points
    // evenly over the column order, i.e. over space, instead of taking the first ones.
    const std::size_t m = std::min<std::size_t>(n, static_cast<std::size_t>(std::ceil(1.0 / C - 1e-9)));
    double left = 1.0;
    for (std::size_t k = 0; k < m; ++k) {
      const std::size_t p = (k * n) / m;
      const double a = (k + 1 == m) ? left : C;
      alpha[p] = a;
      left -= a;
      add_row(grad, cache.get(static_cast<std::uint32_t>(p)), a);
    }
  }

  std::vector<char> active(n, 1);
  std::size_t active_count = n;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::vector<double> up_pen(n), low_pen(n);  // 0 where eligible as i (resp. j), else +∞
  // The same j-eligibility as bits, so the scan of row i visits only active α > 0 (a few
  // tenths of the row) by counting trailing zeros.
  std::vector<std::uint64_t> low_bits((n + 63) / 64, 0);
  auto refresh = [&](std::size_t t) {
    up_pen[t] = active[t] && alpha[t] < C ? 0.0 : kInf;
    const bool low = active[t] && alpha[t] > 0.0;
    low_pen[t] = low ? 0.0 : kInf;
    const std::uint64_t bit = std::uint64_t{1} << (t & 63);
    low_bits[t >> 6] = low ? (low_bits[t >> 6] | bit) : (low_bits[t >> 6] & ~bit);
  };
  for (std::size_t t = 0; t < n; ++t) refresh(t);
  Tournament tour(grad, up_pen, low_pen);
  const std::size_t shrink_period = std::min<std::size_t>(n, 1000);
  std::size_t shrink_counter = shrink_period;
  bool unshrunk = false;
  constexpr double kTau = 1e-12;  // LIBSVM's guard for a non-positive curvature a_t
  double first_gap = -1.0;
  double gap = std::numeric_limits<double>::infinity();
  auto reactivate_all = [&] {
    std::fill(active.begin(), active.end(), 1);
    active_count = n;
    for (std::size_t t = 0; t < n; ++t) refresh(t);
    tour.rebuild();
  };

  bool converged = false;
  std::size_t iter = 0;
  while (true) {
    const Tournament::Best top = tour.best();
    const double g_up = top.up;
    const double g_low = top.low;
    gap = g_low - g_up;
    if (first_gap < 0.0 && std::isfinite(gap)) first_gap = std::max(gap, eps);
    if (options.shrinking && !unshrunk && gap <= 10.0 * eps && active_count < n) {
      // LIBSVM reactivates everything once when close, so the final iterations see all points.
      unshrunk = true;
      reactivate_all();
      continue;
    }
    if (!(gap > eps) || top.up_arg < 0 || top.low_arg < 0) {
      if (active_count < n) {
        reactivate_all();
        continue;
      }
      converged = true;
      break;
    }
    if (iter >= max_iter) break;

    // Second-order choice of j. Off row i, K̃_it = 0 and a_t = 2, so the best candidate there
    // is the largest G over {α > 0}, i.e. top.low_arg: scanning row i plus that one point is
    // the exact WSS 2 choice over all variables.
    const auto ui = static_cast<std::uint32_t>(top.up_arg);
    const auto t_low = static_cast<std::uint32_t>(top.low_arg);
    std::int64_t j = -1;
    double best = std::numeric_limits<double>::infinity();
    double kij = 0.0;
    bool low_seen = false;
    {
      const detail::KernelRow<Value>& row = cache.get(ui);
      prefetch(row);
      const Value* val = row.value.data();
      for (const auto& run : row.runs) {
        const std::uint32_t s0 = run[0], s1 = run[1];
        for (std::uint32_t w = s0 >> 6; w <= (s1 - 1) >> 6; ++w) {
          std::uint64_t m = low_bits[w];
          if (w == s0 >> 6) m &= ~std::uint64_t{0} << (s0 & 63);
          if (w == (s1 - 1) >> 6 && (s1 & 63) != 0) m &= ~std::uint64_t{0} >> (64 - (s1 & 63));
          // Ascending t, so the first of equal values has the lowest index.
          while (m != 0) {
            const std::uint32_t t = (w << 6) + static_cast<std::uint32_t>(std::countr_zero(m));
            m &= m - 1;
            const double k = static_cast<double>(val[t - s0]);
            if (k == 0.0) continue;  // beyond the cut-off: off the row
            low_seen |= (t == t_low);
            const double b = grad[t] - g_up;
            if (!(b > 0.0)) continue;
            double a = 2.0 - 2.0 * k;
            if (a <= 0.0) a = kTau;
            const double v = -(b * b) / a;
            if (v < best) {
              best = v;
              j = t;
              kij = k;
            }
          }
        }
        val += s1 - s0;
      }
    }
    if (!low_seen) {
      const double b = g_low - g_up;
      const double v = -(b * b) / 2.0;
      if (v < best || (v == best && t_low < j)) {
        best = v;
        j = t_low;
        kij = 0.0;
      }
    }
    if (j < 0) throw Error(ErrorCode::kInternal, "svdd: no working pair although the KKT gap is positive");
    const auto uj = static_cast<std::uint32_t>(j);

    const detail::KernelRow<Value>* ri = nullptr;
    const detail::KernelRow<Value>* rj = nullptr;
    cache.fetch_pair(ui, uj, ri, rj);
    prefetch(*rj);  // overlaps with the update along row i, which is already in cache
    double a = 2.0 - 2.0 * kij;
    if (a <= 0.0) a = kTau;
    double delta = (grad[uj] - grad[ui]) / a;
    // Clip to the box; land exactly on a bound so the status test is exact.
    const double room_i = C - alpha[ui];
    const double room_j = alpha[uj];
    if (delta >= room_i || delta >= room_j) {
      if (room_i <= room_j) {
        delta = room_i;
        alpha[ui] = C;
        alpha[uj] = (room_i == room_j) ? 0.0 : alpha[uj] - delta;
      } else {
        delta = room_j;
        alpha[uj] = 0.0;
        alpha[ui] = std::min(C, alpha[ui] + delta);
      }
    } else {
      alpha[ui] += delta;
      alpha[uj] -= delta;
    }
    add_row(grad, *ri, delta);
    add_row(grad, *rj, -delta);
    refresh(ui);
    refresh(uj);
    ++iter;

    // Shrinking (LIBSVM's rule for y = +1): a variable at a bound whose gradient says it would
    // only move further into the bound leaves the selection until the final check.
    if (options.shrinking && --shrink_counter == 0) {
      shrink_counter = shrink_period;
      for (std::size_t t = 0; t < n; ++t) {
        if (!active[t]) continue;
        const bool drop = (alpha[t] >= C && grad[t] < g_up) || (alpha[t] <= 0.0 && grad[t] > g_low);
        if (drop) {
          active[t] = 0;
          refresh(t);
          --active_count;
        }
      }
      tour.rebuild();
    } else {
      // G changed only on the two rows (which contain i and j themselves: K̃_ii = 1).
      tour.update_rows(ri->runs, rj->runs);
    }
    if (options.progress && iter % 1000 == 0 && first_gap > eps) {
      const double f = std::log(first_gap / std::max(gap, eps)) / std::log(first_gap / eps);
      progress(std::clamp(f, 0.0, 0.99));
    }
  }
  SmoRun out;
  out.iterations = iter;
  out.gap = gap;
  out.converged = converged;
  out.rows = cache.computed();
  out.mean_row = cache.mean_row_size();
  out.alpha = std::move(alpha);
  out.grad = std::move(grad);
  return out;
}

}  // namespace

SvddSolution solve_svdd(const KnnIndex& original_index, const SvddOptions& options) {
  const std::size_t n = original_index.size();
  check_options(n, options);
  const double C = std::min(options.C, 1.0);  // C ≥ 1 never binds when Σα = 1
  const double eps = options.kkt_tolerance;
  const double cutoff = detail::cutoff_radius(options.gamma, options.kernel_tolerance);
  const std::size_t max_iter = options.max_iterations != 0 ? options.max_iterations : 100 * n + 1000000;

  // Work in the grid's column order (rows are contiguous runs there); map back at the end.
  const ColumnGrid grid(original_index.points(), cutoff);
  const std::vector<std::uint32_t>& order = grid.order();
  report(options.progress, "solve", 0.0);
  const bool float_rows = options.float_rows && eps >= kFloatRowsMinTolerance && options.kernel_tolerance >= 1e-30;
  SmoRun run = float_rows ? run_smo<float>(grid, n, options, C, eps, max_iter) : run_smo<double>(grid, n, options, C, eps, max_iter);
  const std::vector<double>& alpha = run.alpha;
  const std::vector<double>& grad = run.grad;
  const bool converged = run.converged;
  const std::size_t iter = run.iterations;
  const double gap = run.gap;

  SvddSolution sol;
  sol.gamma = options.gamma;
  sol.C = options.C;
  sol.cutoff_radius = cutoff;
  sol.float_rows = float_rows;
  sol.converged = converged;
  sol.iterations = iter;
  sol.kkt_violation = std::max(gap, 0.0);
  sol.alpha.assign(n, 0.0);
  sol.gradient.assign(n, 0.0);
  sol.status.assign(n, SvddStatus::kInside);
  double objective = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    const std::uint32_t t = order[k];
    sol.alpha[t] = alpha[k];
    sol.gradient[t] = grad[k];
    objective += alpha[k] * grad[k];
    if (alpha[k] > 1e-12 * C) {
      ++sol.support_vectors;
      if (alpha[k] >= C * (1.0 - 1e-12)) {
        sol.status[t] = SvddStatus::kOutlier;
        ++sol.outliers;
      } else {
        sol.status[t] = SvddStatus::kFree;
        ++sol.free_support_vectors;
      }
    }
  }
  sol.objective = objective;
  sol.kernel_rows_computed = run.rows;
  sol.mean_row_size = run.mean_row;
  report(options.progress, "solve", 1.0);
  return sol;
}

}  // namespace tessera
