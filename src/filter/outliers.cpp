// Statistical outlier removal with robust statistics (header: tessera/filter/outliers.hpp).

#include "tessera/filter/outliers.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "core/parallel.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

namespace {

/// Median of `v` (reordered); the lower middle for an even count, so it is one of the values.
double median_of(std::vector<double>& v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>((v.size() - 1) / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

OutlierResult find_statistical_outliers(const Eigen::Matrix3Xd& positions, const OutlierOptions& options) {
  auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, "outlier removal: " + what); };
  if (options.neighbors < 1 || options.neighbors > 256) bad("neighbors must be in [1, 256], got " + std::to_string(options.neighbors));
  if (!(options.ratio > 0.0) || !std::isfinite(options.ratio)) bad("ratio must be a positive number");
  if (!(options.min_factor >= 1.0) || !std::isfinite(options.min_factor)) bad("min_factor must be ≥ 1");
  if (!(options.local_ratio >= 1.0) || !std::isfinite(options.local_ratio)) bad("local_ratio must be ≥ 1");
  if (!(options.far_factor >= options.min_factor) || !std::isfinite(options.far_factor)) bad("far_factor must be ≥ min_factor");
  if (!(options.link_factor >= 1.0 && options.link_factor <= options.min_factor)) bad("link_factor must be in [1, min_factor]");
  if (!(options.max_group_fraction > 0.0 && options.max_group_fraction <= 1.0)) bad("max_group_fraction must be in (0, 1]");
  if (options.threads < 0) bad("threads must be ≥ 0");
  const auto n = static_cast<std::size_t>(positions.cols());
  if (n < 2) bad("need at least 2 points, got " + std::to_string(n));
  if (!positions.allFinite()) bad("the points have non-finite coordinates");

  OutlierResult out;
  std::vector<double> mean(n, 0.0), theirs_median(n, 0.0);
  KnnGraph graph;
  detail::with_threads(options.threads, [&] {
    const KnnIndex index(positions);
    graph = knn_graph(index, {.k = std::min(options.neighbors, n - 1), .threads = options.threads});
    const std::size_t k = graph.k;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        // Distances from the positions (the graph keeps them as float): in index order, so the
        // sum is the same for any schedule.
        double sum = 0.0;
        for (std::size_t j = 0; j < k; ++j) sum += (positions.col(graph.indices[i * k + j]) - positions.col(static_cast<Eigen::Index>(i))).norm();
        mean[i] = sum / static_cast<double>(k);
      }
    });
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<double> theirs(k);
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        for (std::size_t j = 0; j < k; ++j) theirs[j] = mean[graph.indices[i * k + j]];
        theirs_median[i] = median_of(theirs);
      }
    });
  });
  std::vector<double> work = mean;
  out.median = median_of(work);
  if (!(out.median > 0.0)) {
    throw Error(ErrorCode::kDegenerate, "outlier removal: more than half of the points coincide with their neighbours");
  }
  for (std::size_t i = 0; i < n; ++i) work[i] = std::abs(mean[i] - out.median);
  const double mad = median_of(work);
  out.spread = 1.4826 * mad;
  out.threshold = std::max(out.median + options.ratio * out.spread, options.min_factor * out.median);
  // Groups of points above the link level through the kNN graph (union by lower root:
  // deterministic). The lower level joins a sparse region whose means straddle the threshold.
  const double link = options.link_factor * out.median;
  const std::size_t k = graph.k;
  std::vector<std::uint32_t> parent(n);
  for (std::size_t i = 0; i < n; ++i) parent[i] = static_cast<std::uint32_t>(i);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (std::size_t i = 0; i < n; ++i) {
    if (mean[i] > out.threshold) ++out.candidates;
    if (!(mean[i] > link)) continue;
    for (std::size_t j = 0; j < k; ++j) {
      const std::uint32_t q = graph.indices[i * k + j];
      if (!(mean[q] > link)) continue;
      const std::uint32_t a = find(static_cast<std::uint32_t>(i)), b = find(q);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  std::vector<std::uint32_t> group_size(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (mean[i] > link) ++group_size[find(static_cast<std::uint32_t>(i))];
  }
  const auto max_group = static_cast<std::size_t>(
      std::max(1.0, std::ceil(options.max_group_fraction * static_cast<double>(n))));
  out.outlier.assign(n, 0);
  out.kept.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const bool isolated = mean[i] > options.local_ratio * theirs_median[i] || mean[i] > options.far_factor * out.median;
    if (mean[i] > out.threshold && isolated && group_size[find(static_cast<std::uint32_t>(i))] < max_group) {
      out.outlier[i] = 1;
      ++out.removed;
    } else {
      out.kept.push_back(static_cast<std::uint32_t>(i));
    }
  }
  return out;
}

PointCloud remove_outliers(const PointCloud& cloud, const OutlierResult& result) {
  if (result.outlier.size() != cloud.size()) {
    throw Error(ErrorCode::kInvalidArgument, "remove_outliers: the result is for " + std::to_string(result.outlier.size()) +
                                                 " points, the cloud has " + std::to_string(cloud.size()));
  }
  return select_points(cloud, result.kept);
}

}  // namespace tessera
