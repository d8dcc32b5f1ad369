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

SvddSolution solve_svdd(const KnnIndex& index, const SvddOptions& options) {
  const std::size_t n = index.size();
  check_options(n, options);
  const double C = std::min(options.C, 1.0);  // C ≥ 1 never binds when Σα = 1
  const double eps = options.kkt_tolerance;
  const double cutoff = detail::cutoff_radius(options.gamma, options.kernel_tolerance);
  const std::size_t max_iter = options.max_iterations != 0 ? options.max_iterations : 100 * n + 1000000;

  SvddSolution sol;
  sol.gamma = options.gamma;
  sol.C = options.C;
  sol.cutoff_radius = cutoff;
  sol.alpha.assign(n, 0.0);
  sol.gradient.assign(n, 0.0);
  std::vector<double>& alpha = sol.alpha;
  std::vector<double>& grad = sol.gradient;

  RowCache cache(index, options.gamma, cutoff, options.cache_mb << 20);
  report(options.progress, "solve", 0.0);

  // Start like LIBSVM's one-class solver (mass C on ⌈1/C⌉ points) but spread the points evenly
  // over the index range instead of taking the first ones.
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

  std::vector<std::uint32_t> active(n);
  for (std::size_t t = 0; t < n; ++t) active[t] = static_cast<std::uint32_t>(t);
  std::vector<double> dense_row(n, 0.0);  // scatter of row i for the a_t lookup
  const std::size_t shrink_period = std::min<std::size_t>(n, 1000);
  std::size_t shrink_counter = shrink_period;
  bool unshrunk = false;
  constexpr double kTau = 1e-12;  // LIBSVM's guard for a non-positive curvature a_t
  double first_gap = -1.0;
  double gap = std::numeric_limits<double>::infinity();

  std::size_t iter = 0;
  while (true) {
    // --- selection of i and the violation on the active set (first order) ---
    double g_up = std::numeric_limits<double>::infinity();
    double g_low = -std::numeric_limits<double>::infinity();
    std::int64_t i = -1;
    for (std::uint32_t t : active) {
      const double g = grad[t];
      if (alpha[t] < C && g < g_up) {
        g_up = g;
        i = t;
      }
      if (alpha[t] > 0.0 && g > g_low) g_low = g;
    }
    gap = g_low - g_up;
    if (first_gap < 0.0 && std::isfinite(gap)) first_gap = std::max(gap, eps);
    if (options.shrinking && !unshrunk && gap <= 10.0 * eps && active.size() < n) {
      // LIBSVM reactivates everything once when close, so the final iterations see all points.
      unshrunk = true;
      active.resize(n);
      for (std::size_t t = 0; t < n; ++t) active[t] = static_cast<std::uint32_t>(t);
      continue;
    }
    if (!(gap > eps) || i < 0) {
      if (active.size() < n) {
        active.resize(n);
        for (std::size_t t = 0; t < n; ++t) active[t] = static_cast<std::uint32_t>(t);
        continue;
      }
      sol.converged = true;
      break;
    }
    if (iter >= max_iter) break;

    // --- second-order selection of j ---
    const auto ui = static_cast<std::uint32_t>(i);
    const detail::KernelRow& row_i_tmp = cache.get(ui);
    for (std::size_t q = 0; q < row_i_tmp.index.size(); ++q) dense_row[row_i_tmp.index[q]] = row_i_tmp.value[q];
    std::int64_t j = -1;
    double best = std::numeric_limits<double>::infinity();
    for (std::uint32_t t : active) {
      if (!(alpha[t] > 0.0)) continue;
      const double b = grad[t] - g_up;
      if (!(b > 0.0)) continue;
      double a = 2.0 - 2.0 * dense_row[t];
      if (a <= 0.0) a = kTau;
      const double v = -(b * b) / a;
      if (v < best) {
        best = v;
        j = t;
      }
    }
    for (std::size_t q = 0; q < row_i_tmp.index.size(); ++q) dense_row[row_i_tmp.index[q]] = 0.0;
    if (j < 0) {  // cannot happen when gap > 0 (g_low's point qualifies); keep the invariant honest
      throw Error(ErrorCode::kInternal, "svdd: no working pair although the KKT gap is positive");
    }
    const auto uj = static_cast<std::uint32_t>(j);

    const detail::KernelRow* ri = nullptr;
    const detail::KernelRow* rj = nullptr;
    cache.fetch_pair(ui, uj, ri, rj);
    double kij = 0.0;
    for (std::size_t q = 0; q < ri->index.size(); ++q)
      if (ri->index[q] == uj) {
        kij = ri->value[q];
        break;
      }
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
        alpha[ui] += delta;
      }
    } else {
      alpha[ui] += delta;
      alpha[uj] -= delta;
    }
    for (std::size_t q = 0; q < ri->index.size(); ++q) grad[ri->index[q]] += delta * ri->value[q];
    for (std::size_t q = 0; q < rj->index.size(); ++q) grad[rj->index[q]] -= delta * rj->value[q];
    ++iter;

    // --- shrinking (LIBSVM's rule for y = +1, thresholds from the current violation) ---
    if (options.shrinking && --shrink_counter == 0) {
      shrink_counter = shrink_period;
      std::size_t w = 0;
      for (std::uint32_t t : active) {
        const bool at_upper = alpha[t] >= C;
        const bool at_lower = alpha[t] <= 0.0;
        const bool drop = (at_upper && grad[t] < g_up) || (at_lower && grad[t] > g_low);
        if (!drop) active[w++] = t;
      }
      active.resize(w);
    }
    if (options.progress && iter % 1000 == 0 && first_gap > eps) {
      const double f = std::log(first_gap / std::max(gap, eps)) / std::log(first_gap / eps);
      report(options.progress, "solve", std::clamp(f, 0.0, 0.99));
    }
  }

  sol.iterations = iter;
  sol.kkt_violation = std::max(gap, 0.0);
  sol.status.assign(n, SvddStatus::kInside);
  double objective = 0.0;
  for (std::size_t t = 0; t < n; ++t) {
    objective += alpha[t] * grad[t];
    if (alpha[t] > 1e-12 * C) {
      ++sol.support_vectors;
      if (alpha[t] >= C * (1.0 - 1e-12)) {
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
