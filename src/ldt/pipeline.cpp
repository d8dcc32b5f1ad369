// The whole LDT pipeline from raw points (DESIGN.md §1–2): one spatial sort, normals and LDT
// on one shared kNN graph (the normals' k), the result mapped back to the input's order.

#include <chrono>
#include <optional>
#include <vector>

#include "core/parallel.hpp"
#include "ldt/order.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

namespace {

/// The pipeline; `consumable` (= &cloud or null) may be emptied once its sorted copy exists,
/// or handed over whole when it is already in spatial order.
LdtPipelineResult run_pipeline(const PointCloud& cloud, const LdtPipelineOptions& options, PointCloud* consumable) {
  validate(cloud, "reconstruct_ldt_from_points input");
  const std::size_t n = cloud.size();
  const LdtOptions& lo = options.ldt;
  // Sorting once here lets the normals stage run cache-friendly too and hands LDT a graph
  // whose ids are already in its order (so it copies nothing).
  const auto t0 = std::chrono::steady_clock::now();
  report(lo.progress, "sort", 0.0);
  const std::vector<std::uint32_t> order = spatial_order(cloud.positions, lo.threads);
  bool in_order = true;
  for (std::size_t s = 0; s < order.size() && in_order; ++s) in_order = order[s] == s;
  PointCloud sorted = in_order ? PointCloud{} : select_points(cloud, order);
  // A caller that gave its cloud away needs it no more: it is one more copy of the positions
  // (and normals) alive through every stage otherwise.
  if (consumable != nullptr && !in_order) *consumable = PointCloud{};
  report(lo.progress, "sort", 1.0);
  const double sort_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  const OrientedNormalsOptions normals_options{
      .policy = options.normals,
      .k = options.normals_k,
      // LDT's steps 1–2 read the normals' own rows (and search their candidate balls on a
      // grid): no longer graph.
      .graph_k = 0,
      .graph_distances = false,  // LDT re-evaluates them on the positions
      .threads = lo.threads,
      .progress = lo.progress};
  // The sorted copy is handed over (it becomes with_normals.cloud), not copied once more.
  OrientedNormals with_normals =
      !in_order              ? detail::compute_oriented_normals_consuming(std::move(sorted), normals_options)
      : consumable != nullptr ? detail::compute_oriented_normals_consuming(std::move(*consumable), normals_options)
                              : compute_oriented_normals(cloud, normals_options);
  sorted = PointCloud{};
  LdtPipelineResult out;
  out.normals_estimated = with_normals.estimated;
  out.normals_orientable = !with_normals.estimated || with_normals.orientation.orientable;
  // LDT reads the oriented normals in with_normals.cloud only: the estimate's and the
  // orientation's own per-point arrays and the normals' attributes (≈ 77 bytes per point)
  // go before its stages rather than at the end.
  with_normals.estimate = NormalResult{};
  with_normals.orientation = OrientResult{};
  with_normals.cloud.attributes.clear();
  LdtNeighborhoods reuse;
  if (with_normals.index && with_normals.graph.size() == n) {
    reuse = {.index = &*with_normals.index, .graph = &with_normals.graph};
  }
  // The graph, the index and the normals are LDT's to free or take over (they are not read
  // after it): the later LDT stages then hold none of them.
  LdtResult r = reuse.graph != nullptr ? detail::reconstruct_ldt_consuming(with_normals.cloud, lo, reuse, &with_normals.graph,
                                                                           &with_normals.index, &with_normals.cloud.normals)
                                       : detail::reconstruct_ldt_consuming(with_normals.cloud, lo, reuse, nullptr);
  with_normals = OrientedNormals{};
  if (in_order) {
    out.ldt = std::move(r);
  } else {
    detail::with_threads(lo.threads, [&] { out.ldt = detail::to_input_order(std::move(r), order); });
  }
  out.sort_seconds = sort_seconds;
  return out;
}

}  // namespace

LdtPipelineResult reconstruct_ldt_from_points(const PointCloud& cloud, const LdtPipelineOptions& options) {
  return run_pipeline(cloud, options, nullptr);
}

LdtPipelineResult reconstruct_ldt_from_points(PointCloud&& cloud, const LdtPipelineOptions& options) {
  return run_pipeline(cloud, options, &cloud);
}

}  // namespace tessera
