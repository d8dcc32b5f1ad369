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
#include <cmath>
#include <limits>
#include <memory>
#include <string>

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
  if (!(o.kernel_tolerance > 0.0 && o.kernel_tolerance < 1.0)) invalid("svdd: kernel_tolerance must be in (0, 1)");
}

// Kernel rows on demand. Rows are cached until the memory budget is exhausted, then the cache
// is flushed wholesale (the working set after shrinking is small, so that is rare).
class RowCache {
 public:
  RowCache(const KnnIndex& index, double gamma, double cutoff, std::size_t budget_bytes)
      : index_(index), gamma_(gamma), cutoff_(cutoff), budget_(budget_bytes), slot_(index.size(), -1) {}

  // Makes sure both rows are resident; the returned references stay valid until the next call.
  void fetch_pair(std::uint32_t i, std::uint32_t j, const detail::KernelRow*& ri, const detail::KernelRow*& rj) {
    if (used_ > budget_) flush();
    ri = &get(i);
    rj = &get(j);
  }
  const detail::KernelRow& get(std::uint32_t i) {
    if (slot_[i] >= 0) return *rows_[static_cast<std::size_t>(slot_[i])];
    auto row = std::make_unique<detail::KernelRow>();
    detail::compute_row(index_, i, gamma_, cutoff_, *row, dist_sq_);
    used_ += row->index.size() * (sizeof(std::uint32_t) + sizeof(double)) + sizeof(detail::KernelRow);
    ++computed_;
    entries_ += row->index.size();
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
  const KnnIndex& index_;
  double gamma_, cutoff_;
  std::size_t budget_;
  std::size_t used_ = 0;
  std::size_t computed_ = 0;
  std::size_t entries_ = 0;
  std::vector<std::int32_t> slot_;
  std::vector<std::uint32_t> owner_;
  std::vector<std::unique_ptr<detail::KernelRow>> rows_;
  std::vector<double> dist_sq_;
};

}  // namespace

namespace detail {

double cutoff_radius(double gamma, double kernel_tolerance) { return std::sqrt(std::log(1.0 / kernel_tolerance) / gamma); }

void compute_row(const KnnIndex& index, std::uint32_t i, double gamma, double cutoff, KernelRow& row,
                 std::vector<double>& dist_sq_scratch) {
  index.radius(index.points().col(i), cutoff, row.index, dist_sq_scratch);
  row.value.resize(row.index.size());
  for (std::size_t k = 0; k < row.index.size(); ++k) row.value[k] = std::exp(-gamma * dist_sq_scratch[k]);
}

}  // namespace detail

double median_spacing(const KnnIndex& index, int threads) {
  if (index.size() < 2) throw Error(ErrorCode::kDegenerate, "median spacing needs at least 2 points");
  KnnGraph g = knn_graph(index, {.k = 1, .threads = threads});
  std::vector<double> d = g.dist_sq;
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

// Morton (Z-order) permutation: neighbours in space get nearby indices, so a kernel row
// touches few blocks of the selection structure below. Ties by original index.
std::vector<std::uint32_t> morton_order(const Eigen::Matrix3Xd& p) {
  const std::size_t n = static_cast<std::size_t>(p.cols());
  const Eigen::Vector3d lo = p.rowwise().minCoeff();
  const double extent = std::max((p.rowwise().maxCoeff() - lo).maxCoeff(), 1e-300);
  auto spread = [](std::uint64_t v) {  // 21 bits → every third bit
    v &= 0x1fffff;
    v = (v | v << 32) & 0x1f00000000ffffULL;
    v = (v | v << 16) & 0x1f0000ff0000ffULL;
    v = (v | v << 8) & 0x100f00f00f00f00fULL;
    v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
    v = (v | v << 2) & 0x1249249249249249ULL;
    return v;
  };
  std::vector<std::pair<std::uint64_t, std::uint32_t>> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint64_t c = 0;
    for (int d = 0; d < 3; ++d) {
      const double u = (p(d, static_cast<Eigen::Index>(i)) - lo[d]) / extent;
      c |= spread(static_cast<std::uint64_t>(std::clamp(u, 0.0, 1.0) * 2097151.0)) << d;
    }
    key[i] = {c, static_cast<std::uint32_t>(i)};
  }
  std::sort(key.begin(), key.end());
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = key[i].second;
  return order;
}

// Two-level tournament over the variables: per block of 16 and per group of 64 blocks, the
// minimum of G over {α < C} (candidates for i) and the maximum over {α > 0} (for the
// violation and j's first-order fallback), ties by lowest index. A pair update changes G only
// on two kernel rows, so only the blocks those rows touch are recomputed.
class Tournament {
 public:
  static constexpr std::size_t kShift = 4;   // 16 variables per block
  static constexpr std::size_t kGroupShift = 6;  // 64 blocks per group
  Tournament(const std::vector<double>& g, const std::vector<double>& a, const std::vector<char>& active, double c)
      : g_(g), a_(a), active_(active), c_(c), n_(g.size()) {
    nb_ = (n_ + (std::size_t{1} << kShift) - 1) >> kShift;
    ng_ = (nb_ + (std::size_t{1} << kGroupShift) - 1) >> kGroupShift;
    blk_.resize(nb_);
    grp_.resize(ng_);
    bdirty_.assign(nb_, 0);
    gdirty_.assign(ng_, 0);
    rebuild();
  }
  struct Best {
    double up = std::numeric_limits<double>::infinity();
    std::int64_t up_arg = -1;
    double low = -std::numeric_limits<double>::infinity();
    std::int64_t low_arg = -1;
    void take(const Best& o) {
      if (o.up < up) up = o.up, up_arg = o.up_arg;
      if (o.low > low) low = o.low, low_arg = o.low_arg;
    }
  };
  void rebuild() {
    for (std::size_t b = 0; b < nb_; ++b) block(b);
    for (std::size_t q = 0; q < ng_; ++q) group(q);
  }
  // Marks t's block for a full recompute (α_t changed, so its eligibility may have).
  void touch(std::uint32_t t) {
    const std::size_t b = t >> kShift;
    if (!bdirty_[b]) {
      bdirty_[b] = 1;
      dirty_.push_back(b);
    }
  }
  void update() {
    for (std::size_t b : dirty_) {
      block(b);
      bdirty_[b] = 0;
      const std::size_t q = b >> kGroupShift;
      if (!gdirty_[q]) {
        gdirty_[q] = 1;
        gdirty_list_.push_back(q);
      }
    }
    dirty_.clear();
    for (std::size_t q : gdirty_list_) {
      group(q);
      gdirty_[q] = 0;
    }
    gdirty_list_.clear();
  }
  Best best() const {
    Best r;
    for (const Best& q : grp_) r.take(q);
    return r;
  }

 private:
  void block(std::size_t b) {
    Best r;
    const std::size_t end = std::min(n_, (b + 1) << kShift);
    for (std::size_t t = b << kShift; t < end; ++t) {
      if (!active_[t]) continue;
      const double g = g_[t];
      if (a_[t] < c_ && g < r.up) r.up = g, r.up_arg = static_cast<std::int64_t>(t);
      if (a_[t] > 0.0 && g > r.low) r.low = g, r.low_arg = static_cast<std::int64_t>(t);
    }
    blk_[b] = r;
  }
  void group(std::size_t q) {
    Best r;
    const std::size_t end = std::min(nb_, (q + 1) << kGroupShift);
    for (std::size_t b = q << kGroupShift; b < end; ++b) r.take(blk_[b]);
    grp_[q] = r;
  }
  const std::vector<double>& g_;
  const std::vector<double>& a_;
  const std::vector<char>& active_;
  double c_;
  std::size_t n_, nb_ = 0, ng_ = 0;
  std::vector<Best> blk_, grp_;
  std::vector<char> bdirty_, gdirty_;
  std::vector<std::size_t> dirty_, gdirty_list_;
};

}  // namespace

SvddSolution solve_svdd(const KnnIndex& original_index, const SvddOptions& options) {
  const std::size_t n = original_index.size();
  check_options(n, options);
  const double C = std::min(options.C, 1.0);  // C ≥ 1 never binds when Σα = 1
  const double eps = options.kkt_tolerance;
  const double cutoff = detail::cutoff_radius(options.gamma, options.kernel_tolerance);
  const std::size_t max_iter = options.max_iterations != 0 ? options.max_iterations : 100 * n + 1000000;

  // Work in Morton order on an index of the permuted points; map back at the end.
  const std::vector<std::uint32_t> order = morton_order(original_index.points());
  Eigen::Matrix3Xd permuted(3, static_cast<Eigen::Index>(n));
  for (std::size_t k = 0; k < n; ++k) permuted.col(static_cast<Eigen::Index>(k)) = original_index.points().col(order[k]);
  const KnnIndex index(permuted);

  std::vector<double> alpha(n, 0.0);
  std::vector<double> grad(n, 0.0);
  RowCache cache(index, options.gamma, cutoff, options.cache_mb << 20);
  report(options.progress, "solve", 0.0);

  // Start like LIBSVM's one-class solver (mass C on ⌈1/C⌉ points) but spread the points evenly
  // over the Morton order, i.e. over space, instead of taking the first ones.
  {
    const std::size_t m = std::min<std::size_t>(n, static_cast<std::size_t>(std::ceil(1.0 / C - 1e-9)));
    double left = 1.0;
    for (std::size_t k = 0; k < m; ++k) {
      const std::size_t p = (k * n) / m;
      const double a = (k + 1 == m) ? left : C;
      alpha[p] = a;
      left -= a;
      const detail::KernelRow& r = cache.get(static_cast<std::uint32_t>(p));
      for (std::size_t q = 0; q < r.index.size(); ++q) grad[r.index[q]] += a * r.value[q];
    }
  }

  std::vector<char> active(n, 1);
  std::size_t active_count = n;
  Tournament tour(grad, alpha, active, C);
  const std::size_t shrink_period = std::min<std::size_t>(n, 1000);
  std::size_t shrink_counter = shrink_period;
  bool unshrunk = false;
  constexpr double kTau = 1e-12;  // LIBSVM's guard for a non-positive curvature a_t
  double first_gap = -1.0;
  double gap = std::numeric_limits<double>::infinity();
  auto reactivate_all = [&] {
    std::fill(active.begin(), active.end(), 1);
    active_count = n;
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
      const detail::KernelRow& row = cache.get(ui);
      for (std::size_t q = 0; q < row.index.size(); ++q) {
        const std::uint32_t t = row.index[q];
        low_seen |= (t == t_low);
        if (!active[t] || !(alpha[t] > 0.0)) continue;
        const double b = grad[t] - g_up;
        if (!(b > 0.0)) continue;
        double a = 2.0 - 2.0 * row.value[q];
        if (a <= 0.0) a = kTau;
        const double v = -(b * b) / a;
        if (v < best || (v == best && t < j)) {
          best = v;
          j = t;
          kij = row.value[q];
        }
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

    const detail::KernelRow* ri = nullptr;
    const detail::KernelRow* rj = nullptr;
    cache.fetch_pair(ui, uj, ri, rj);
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
    for (std::size_t q = 0; q < ri->index.size(); ++q) grad[ri->index[q]] += delta * ri->value[q];
    for (std::size_t q = 0; q < rj->index.size(); ++q) grad[rj->index[q]] -= delta * rj->value[q];
    tour.touch(ui);
    tour.touch(uj);
    for (std::uint32_t t : ri->index) tour.touch(t);
    for (std::uint32_t t : rj->index) tour.touch(t);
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
          --active_count;
        }
      }
      tour.rebuild();
    } else {
      tour.update();
    }
    if (options.progress && iter % 1000 == 0 && first_gap > eps) {
      const double f = std::log(first_gap / std::max(gap, eps)) / std::log(first_gap / eps);
      report(options.progress, "solve", std::clamp(f, 0.0, 0.99));
    }
  }

  SvddSolution sol;
  sol.gamma = options.gamma;
  sol.C = options.C;
  sol.cutoff_radius = cutoff;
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
  sol.kernel_rows_computed = cache.computed();
  sol.mean_row_size = cache.mean_row_size();
  report(options.progress, "solve", 1.0);
  return sol;
}

}  // namespace tessera
