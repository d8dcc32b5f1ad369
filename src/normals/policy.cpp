// "Make sure a cloud has oriented normals": input normals when allowed and usable, else
// PCA estimation + MST orientation on one shared kNN graph (DESIGN.md §1).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"

#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {

std::optional<NormalsPolicy> parse_normals_policy(std::string_view name) {
  if (name == "auto") return NormalsPolicy::kAuto;
  if (name == "input") return NormalsPolicy::kInput;
  if (name == "estimate") return NormalsPolicy::kEstimate;
  return std::nullopt;
}

std::string_view to_string(NormalsPolicy policy) {
  switch (policy) {
    case NormalsPolicy::kAuto: return "auto";
    case NormalsPolicy::kInput: return "input";
    case NormalsPolicy::kEstimate: return "estimate";
  }
  return "auto";
}

namespace {

// compute_oriented_normals' estimation on an unsorted cloud: everything runs on the
// spatially sorted copy (neighbours near in memory) and is mapped back. The estimate is
// bit-identical to the given order's (see estimate_on_graph); the
// orientation is the sorted copy's, which can differ from a run in the given order only in
// how exact ties (equal float edge weights, equal component sizes) are broken — component
// ids are re-ranked so that ties still go to the lowest caller index.
void estimate_on_sorted_copy(const PointCloud& cloud, PointCloud* movable, const OrientedNormalsOptions& options,
                             OrientedNormals& out) {
  const std::size_t n = cloud.size();
  const std::vector<std::uint32_t>& order = out.index->spatial_order();
  const std::vector<std::uint32_t> rank = detail::inverse_permutation(order, options.threads);
  report(options.progress, "knn", 0.0);
  KnnGraph sorted_graph =
      detail::knn_graph_relabelled(*out.index, rank, {.k = std::max(options.k, options.graph_k), .threads = options.threads, .distances = options.graph_distances});
  report(options.progress, "knn", 1.0);
  PointCloud sorted;
  sorted.positions = detail::permuted_columns(cloud.positions, order, options.threads);
  NormalResult est = detail::estimate_on_graph(sorted, sorted_graph, {.k = options.k, .threads = options.threads, .progress = options.progress});
  sorted.normals.swap(est.normals);  // lent to the orientation, not copied
  OrientResult ori = orient_normals_with_graph(sorted, sorted_graph, {.k = options.k, .max_normal_alignment = 0.25, .bridge_factor = 2.0, .threads = options.threads, .progress = options.progress});
  sorted.normals.swap(est.normals);

  out.estimated = true;
  out.estimate = detail::map_back(est, order, options.threads);
  out.orientation = ori;
  out.orientation.normals = detail::permuted_columns(ori.normals, rank, options.threads);
  // Component ids by size, ties by the lowest caller index (OrientResult's rule).
  const std::size_t comps = ori.components;
  std::vector<std::size_t> count(comps, 0);
  std::vector<std::uint32_t> lowest(comps, std::numeric_limits<std::uint32_t>::max());
  for (std::size_t s = 0; s < n; ++s) {
    const std::uint32_t c = ori.component[s];
    ++count[c];
    lowest[c] = std::min(lowest[c], order[s]);
  }
  std::vector<std::uint32_t> by_rank(comps);
  std::iota(by_rank.begin(), by_rank.end(), 0u);
  std::sort(by_rank.begin(), by_rank.end(), [&](std::uint32_t a, std::uint32_t b) {
    return count[a] != count[b] ? count[a] > count[b] : lowest[a] < lowest[b];
  });
  std::vector<std::uint32_t> new_id(comps);
  for (std::uint32_t r = 0; r < comps; ++r) new_id[by_rank[r]] = r;
  for (std::size_t i = 0; i < n; ++i) out.orientation.component[i] = new_id[ori.component[rank[i]]];
  for (auto& c : out.orientation.non_orientable_components) c = new_id[c];
  std::sort(out.orientation.non_orientable_components.begin(), out.orientation.non_orientable_components.end());
  // The graph handed back is over cloud.positions (caller indices), as knn_graph gives it.
  const std::size_t kg = sorted_graph.k;
  out.graph.k = kg;
  out.graph.order = order;
  out.graph.indices.resize(sorted_graph.indices.size());
  out.graph.dist_sq.resize(sorted_graph.dist_sq.size());
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::size_t to = std::size_t{order[s]} * kg, from = s * kg;
        for (std::size_t t = 0; t < kg; ++t) out.graph.indices[to + t] = order[sorted_graph.indices[from + t]];
        if (out.graph.dist_sq.empty()) continue;
        for (std::size_t t = 0; t < kg; ++t) out.graph.dist_sq[to + t] = sorted_graph.dist_sq[from + t];
      }
    });
  });
  out.cloud = movable != nullptr ? std::move(*movable) : cloud;  // `cloud` is not read after this
  out.cloud.normals = detail::copied_columns(out.orientation.normals, options.threads);
  out.cloud.attributes["confidence"] = out.estimate.confidence;
  std::vector<double> status(n);
  for (std::size_t i = 0; i < n; ++i) status[i] = static_cast<double>(out.estimate.status[i]);
  out.cloud.attributes["normal_status"] = std::move(status);
}

bool usable_normals(const PointCloud& cloud) {
  if (!cloud.has_normals()) return false;
  for (Eigen::Index j = 0; j < cloud.normals.cols(); ++j) {
    const double len = cloud.normals.col(j).norm();
    if (!std::isfinite(len) || !(len > 0.0)) return false;
  }
  return true;
}

// The cloud is copied into the result; with `movable` (the same object as `cloud`) it is
// moved there instead, once nothing reads it any more (the LDT pipeline's sorted copy: one
// fewer copy of the positions while the orientation runs).
OrientedNormals oriented_normals(const PointCloud& cloud, PointCloud* movable, const OrientedNormalsOptions& options) {
  validate(cloud, "normals");
  OrientedNormals out;
  const bool use_input = options.policy == NormalsPolicy::kInput ||
                         (options.policy == NormalsPolicy::kAuto && usable_normals(cloud));
  if (use_input) {
    if (!cloud.has_normals()) {
      throw Error(ErrorCode::kInvalidArgument, "normals: --normals input, but the cloud has no normals");
    }
    Eigen::Matrix3Xd normals = detail::normalized_normals(cloud, "normals");
    out.cloud = movable != nullptr ? std::move(*movable) : cloud;
    out.cloud.normals = std::move(normals);
    return out;
  }
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "normals: k must be at least 2, got " + std::to_string(options.k));
  }
  if (cloud.size() < 3) {
    throw Error(ErrorCode::kInvalidArgument,
                "normals: need at least 3 points to estimate normals, got " + std::to_string(cloud.size()));
  }
  report(options.progress, "index", 0.0);
  out.index.emplace(cloud.positions, options.threads);
  report(options.progress, "index", 1.0);
  if (!detail::is_identity(out.index->spatial_order())) {
    estimate_on_sorted_copy(cloud, movable, options, out);
    return out;
  }
  report(options.progress, "knn", 0.0);
  out.graph = knn_graph(*out.index, {.k = std::max(options.k, options.graph_k), .threads = options.threads, .distances = options.graph_distances});
  report(options.progress, "knn", 1.0);
  const KnnGraph& graph = out.graph;
  out.estimated = true;
  out.estimate = estimate_normals_with_graph(cloud, graph, {.k = options.k, .threads = options.threads, .progress = options.progress});
  out.cloud = movable != nullptr ? std::move(*movable) : cloud;  // `cloud` is not read after this
  // The orientation reads the estimate as the cloud's normals: lent (swapped in and back
  // out), not copied.
  out.cloud.normals.swap(out.estimate.normals);
  out.orientation = orient_normals_with_graph(out.cloud, graph, {.k = options.k, .max_normal_alignment = 0.25, .bridge_factor = 2.0, .threads = options.threads, .progress = options.progress});
  out.cloud.normals.swap(out.estimate.normals);
  out.cloud.normals = detail::copied_columns(out.orientation.normals, options.threads);
  out.cloud.attributes["confidence"] = out.estimate.confidence;
  std::vector<double> status(out.estimate.status.size());
  for (std::size_t i = 0; i < status.size(); ++i) status[i] = static_cast<double>(out.estimate.status[i]);
  out.cloud.attributes["normal_status"] = std::move(status);
  return out;
}

}  // namespace

OrientedNormals compute_oriented_normals(const PointCloud& cloud, const OrientedNormalsOptions& options) {
  return oriented_normals(cloud, nullptr, options);
}

namespace detail {

OrientedNormals compute_oriented_normals_consuming(PointCloud&& cloud, const OrientedNormalsOptions& options) {
  return oriented_normals(cloud, &cloud, options);
}

}  // namespace detail

PointCloud with_oriented_normals(const PointCloud& cloud, NormalsPolicy policy, std::size_t k, int threads) {
  return compute_oriented_normals(cloud, {.policy = policy, .k = k, .graph_k = 0, .threads = threads, .progress = {}}).cloud;
}

}  // namespace tessera
