// KernelModel: R²(x) from the support vectors of a solved SVDD problem (DESIGN.md §3, eq. 1
// of the CCCG 2004 paper), with sums truncated at the solver's cut-off radius.

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

#include "core/parallel.hpp"
#include "tessera/core/error.hpp"
#include "tessera/kernel/svdd.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

KernelModel::KernelModel(const Eigen::Matrix3Xd& points, const SvddSolution& solution) {
  const auto n = static_cast<std::size_t>(points.cols());
  if (solution.alpha.size() != n || solution.gradient.size() != n || solution.status.size() != n)
    throw Error(ErrorCode::kInvalidArgument, "kernel model: the solution does not belong to these points (size mismatch)");
  gamma_ = solution.gamma;
  cutoff_ = solution.cutoff_radius;
  objective_ = solution.objective;
  std::vector<std::size_t> keep;
  for (std::size_t t = 0; t < n; ++t)
    if (solution.status[t] != SvddStatus::kInside) keep.push_back(t);
  Eigen::Matrix3Xd sv(3, static_cast<Eigen::Index>(keep.size()));
  sv_alpha_.resize(keep.size());
  for (std::size_t k = 0; k < keep.size(); ++k) {
    sv.col(static_cast<Eigen::Index>(k)) = points.col(static_cast<Eigen::Index>(keep[k]));
    sv_alpha_[k] = solution.alpha[keep[k]];
  }
  index_ = std::make_unique<KnnIndex>(sv);

  // R_SV² from the free support vectors, using the solver's exact gradient: R²(xᵢ) = 1 − 2Gᵢ + W.
  double sum = 0.0, lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::size_t count = 0;
  for (int pass = 0; pass < 2 && count == 0; ++pass) {
    for (std::size_t t = 0; t < n; ++t) {
      const bool use = pass == 0 ? solution.status[t] == SvddStatus::kFree : solution.status[t] != SvddStatus::kInside;
      if (!use) continue;
      const double r = 1.0 - 2.0 * solution.gradient[t] + objective_;
      sum += r;
      lo = std::min(lo, r);
      hi = std::max(hi, r);
      ++count;
    }
  }
  if (count == 0) throw Error(ErrorCode::kInvalidArgument, "kernel model: the solution has no support vectors");
  radius_sq_ = sum / static_cast<double>(count);
  radius_sq_min_ = lo;
  radius_sq_max_ = hi;
}

KernelModel::~KernelModel() = default;
KernelModel::KernelModel(KernelModel&&) noexcept = default;
KernelModel& KernelModel::operator=(KernelModel&&) noexcept = default;

const Eigen::Matrix3Xd& KernelModel::support_vectors() const noexcept { return index_->points(); }

void KernelModel::support_vectors_near(const Eigen::Vector3d& center, double radius, std::vector<std::uint32_t>& out) const {
  std::vector<double> d;
  index_->radius(center, radius, out, d);
  std::sort(out.begin(), out.end());
}

double KernelModel::r_sq(const Eigen::Vector3d& x) const {
  std::vector<std::uint32_t> near;
  support_vectors_near(x, cutoff_, near);
  const Eigen::Matrix3Xd& sv = index_->points();
  const double cut_sq = cutoff_ * cutoff_;
  double s = 0.0;
  for (std::uint32_t k : near) {
    const double d_sq = (sv.col(k) - x).squaredNorm();
    if (d_sq <= cut_sq) s += sv_alpha_[k] * std::exp(-gamma_ * d_sq);
  }
  return 1.0 - 2.0 * s + objective_;
}

std::vector<double> KernelModel::r_sq(const Eigen::Matrix3Xd& x, int threads) const {
  std::vector<double> out(static_cast<std::size_t>(x.cols()));
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<Eigen::Index>(0, x.cols(), 256), [&](const tbb::blocked_range<Eigen::Index>& r) {
      for (Eigen::Index c = r.begin(); c != r.end(); ++c) out[static_cast<std::size_t>(c)] = r_sq(Eigen::Vector3d(x.col(c)));
    });
  });
  return out;
}

}  // namespace tessera
