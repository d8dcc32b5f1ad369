// "Make sure a cloud has oriented normals": input normals when allowed and usable, else
// PCA estimation + MST orientation on one shared kNN graph (DESIGN.md §1).

#include <algorithm>
#include <cmath>
#include <string>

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

bool usable_normals(const PointCloud& cloud) {
  if (!cloud.has_normals()) return false;
  for (Eigen::Index j = 0; j < cloud.normals.cols(); ++j) {
    const double len = cloud.normals.col(j).norm();
    if (!std::isfinite(len) || !(len > 0.0)) return false;
  }
  return true;
}

}  // namespace

OrientedNormals compute_oriented_normals(const PointCloud& cloud, const OrientedNormalsOptions& options) {
  validate(cloud, "normals");
  OrientedNormals out;
  const bool use_input = options.policy == NormalsPolicy::kInput ||
                         (options.policy == NormalsPolicy::kAuto && usable_normals(cloud));
  if (use_input) {
    if (!cloud.has_normals()) {
      throw Error(ErrorCode::kInvalidArgument, "normals: --normals input, but the cloud has no normals");
    }
    out.cloud = cloud;
    out.cloud.normals = detail::normalized_normals(cloud, "normals");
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
  out.index.emplace(cloud.positions);
  report(options.progress, "index", 1.0);
  report(options.progress, "knn", 0.0);
  out.graph = knn_graph(*out.index, {.k = std::max(options.k, options.graph_k), .threads = options.threads});
  report(options.progress, "knn", 1.0);
  const KnnGraph& graph = out.graph;
  out.estimated = true;
  out.estimate = estimate_normals_with_graph(cloud, graph, {.k = options.k, .threads = options.threads, .progress = options.progress});
  out.cloud = cloud;
  out.cloud.normals = out.estimate.normals;
  out.orientation = orient_normals_with_graph(out.cloud, graph, {.k = options.k, .max_normal_alignment = 0.25, .bridge_factor = 2.0, .threads = options.threads, .progress = options.progress});
  out.cloud.normals = out.orientation.normals;
  out.cloud.attributes["confidence"] = out.estimate.confidence;
  std::vector<double> status(out.estimate.status.size());
  for (std::size_t i = 0; i < status.size(); ++i) status[i] = static_cast<double>(out.estimate.status[i]);
  out.cloud.attributes["normal_status"] = std::move(status);
  return out;
}

PointCloud with_oriented_normals(const PointCloud& cloud, NormalsPolicy policy, std::size_t k, int threads) {
  return compute_oriented_normals(cloud, {.policy = policy, .k = k, .graph_k = 0, .threads = threads, .progress = {}}).cloud;
}

}  // namespace tessera
