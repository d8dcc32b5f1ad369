#include "tessera/neighbors/knn_index.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <limits>
#include <mutex>
#include <nanoflann.hpp>
#include <numeric>

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "neighbors/radix_sort_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace {

struct MatrixAdaptor {
  const Eigen::Matrix3Xd* points;
  std::size_t kdtree_get_point_count() const { return static_cast<std::size_t>(points->cols()); }
  double kdtree_get_pt(std::size_t idx, std::size_t dim) const {
    return (*points)(static_cast<Eigen::Index>(dim), static_cast<Eigen::Index>(idx));
  }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, MatrixAdaptor>,
                                                 MatrixAdaptor, 3, std::uint32_t>;

// Sorts (dist, index) pairs so equal distances come out by ascending index: results then
// never depend on the tree's internal visiting order.
void sort_by_distance_then_index(std::vector<std::uint32_t>& indices, std::vector<double>& dist_sq) {
  const std::size_t n = indices.size();
  bool sorted = true;
  for (std::size_t i = 1; i < n && sorted; ++i) {
    sorted = dist_sq[i - 1] < dist_sq[i] || (dist_sq[i - 1] == dist_sq[i] && indices[i - 1] < indices[i]);
  }
  if (sorted) return;
  std::vector<std::pair<double, std::uint32_t>> tmp(n);
  for (std::size_t i = 0; i < n; ++i) tmp[i] = {dist_sq[i], indices[i]};
  std::sort(tmp.begin(), tmp.end());
  for (std::size_t i = 0; i < n; ++i) {
    dist_sq[i] = tmp[i].first;
    indices[i] = tmp[i].second;
  }
}

// 21 bits per axis interleaved: points close in space get close codes, so a tree built over
// points in this order and queries issued in this order touch memory coherently (2.6× on a
// randomly ordered 200k-point torus).
std::uint64_t spread_bits(std::uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}

// A k-nearest result set for nanoflann whose content is canonical: the k smallest by
// (squared distance, caller index), independent of the tree's visiting order. nanoflann only
// offers a point when its distance is below worstDist(); reporting the worst distance
// slightly enlarged lets equal-distance points through, and addPoint() decides by index.
// The enlargement (relative 1e-12, far above the few ulps of rounding in the tree's
// incremental box distances) only costs a few extra visits.
class CanonicalKnnResult {
 public:
  CanonicalKnnResult(std::size_t capacity, const std::uint32_t* order, std::uint32_t* indices, double* dist_sq)
      : capacity_(capacity), order_(order), indices_(indices), dist_sq_(dist_sq) {}
  std::size_t size() const { return count_; }
  bool full() const { return count_ == capacity_; }
  double worstDist() const {
    if (count_ < capacity_) return std::numeric_limits<double>::max();
    const double w = dist_sq_[capacity_ - 1];
    return w + w * 1e-12 + std::numeric_limits<double>::denorm_min();
  }
  bool addPoint(double dist, std::uint32_t sorted_index) {
    const std::uint32_t index = order_[sorted_index];
    std::size_t i = count_;
    if (count_ == capacity_) {
      if (!before(dist, index, dist_sq_[capacity_ - 1], indices_[capacity_ - 1])) return true;
      --i;
    } else {
      ++count_;
    }
    for (; i > 0 && before(dist, index, dist_sq_[i - 1], indices_[i - 1]); --i) {
      dist_sq_[i] = dist_sq_[i - 1];
      indices_[i] = indices_[i - 1];
    }
    dist_sq_[i] = dist;
    indices_[i] = index;
    return true;
  }

 private:
  static bool before(double d, std::uint32_t i, double d_other, std::uint32_t i_other) {
    return d < d_other || (d == d_other && i < i_other);
  }
  std::size_t capacity_;
  std::size_t count_ = 0;
  const std::uint32_t* order_;
  std::uint32_t* indices_;
  double* dist_sq_;
};

}  // namespace

std::vector<std::uint32_t> spatial_order(const Eigen::Matrix3Xd& points, int threads) {
  if (points.cols() > static_cast<Eigen::Index>(UINT32_MAX)) {
    throw Error(ErrorCode::kInvalidArgument, "spatial_order: more than 2^32 points");
  }
  const auto n = static_cast<std::size_t>(points.cols());
  std::vector<std::uint32_t> order;
  if (n == 0) return order;
  detail::resize_fresh(order, n, threads);
  Eigen::Vector3d lo, hi;
  detail::bounding_box(points, threads, lo, hi);
  const double extent = std::max((hi - lo).maxCoeff(), 1e-300);
  const double scale = static_cast<double>((1u << 21) - 1) / extent;
  // Stable LSD radix sort of the codes, the points entering in index order: the result is
  // the order by (code, index), whatever the chunking or the thread count (a stable sort's
  // output is unique; detail::stable_radix_pass); digits that no two codes differ in are
  // skipped. Several times less work than a comparison sort of
  // (code, index) pairs (23 ms of one core for bunny_scans_aligned's 362k points).
  static constexpr int kDigitBits = 11;
  static constexpr std::size_t kBuckets = std::size_t{1} << kDigitBits;
  static constexpr std::size_t kChunk = 32768;
  const std::size_t chunks = (n + kChunk - 1) / kChunk;
  // The codes without a zero fill (written in full by the first pass, in parallel); the
  // second buffers only when the codes are not in order already (the pipelines' sorted
  // copies need none).
  detail::UninitArray<std::uint64_t> key(n), key_next;
  std::vector<std::uint32_t> order_next;
  std::vector<std::uint64_t> chunk_or(chunks, 0), chunk_and(chunks, ~std::uint64_t{0});
  std::vector<std::uint8_t> chunk_sorted(chunks, 1);  // codes non-decreasing within the chunk
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t c = r.begin(); c != r.end(); ++c) {
        std::uint64_t any = 0, all = ~std::uint64_t{0}, previous = 0;
        bool sorted = true;
        for (std::size_t i = c * kChunk, end = std::min(n, i + kChunk); i < end; ++i) {
          const Eigen::Vector3d q = (points.col(static_cast<Eigen::Index>(i)) - lo) * scale;
          const auto cx = static_cast<std::uint64_t>(q.x()), cy = static_cast<std::uint64_t>(q.y()),
                     cz = static_cast<std::uint64_t>(q.z());
          const std::uint64_t code = spread_bits(cx) | spread_bits(cy) << 1 | spread_bits(cz) << 2;
          key[i] = code;
          any |= code;
          all &= code;
          sorted = sorted && code >= previous;
          previous = code;
        }
        chunk_or[c] = any;
        chunk_and[c] = all;
        chunk_sorted[c] = sorted ? 1 : 0;
      }
    });
    std::uint64_t any = 0, all = ~std::uint64_t{0};
    for (std::size_t c = 0; c < chunks; ++c) {
      any |= chunk_or[c];
      all &= chunk_and[c];
    }
    // Codes already non-decreasing (a cloud in Morton order, as the pipelines hand it
    // over): the order is the identity, no pass needed.
    bool in_order = true;
    for (std::size_t c = 0; c < chunks && in_order; ++c) {
      in_order = chunk_sorted[c] != 0 && (c == 0 || key[c * kChunk - 1] <= key[c * kChunk]);
    }
    const std::uint64_t varying = in_order ? 0 : any ^ all;
    if (varying != 0) {
      key_next = detail::UninitArray<std::uint64_t>(n);
      detail::resize_fresh(order_next, n, threads);
    }
    bool first = true;  // order is still the identity (not yet written)
    for (int shift = 0; shift < 64; shift += kDigitBits) {
      if (((varying >> shift) & (kBuckets - 1)) == 0) continue;
      detail::stable_radix_pass<kDigitBits>(key.data(), first ? nullptr : order.data(), key_next.data(), order_next.data(),
                                            n, shift);
      key.swap(key_next);
      order.swap(order_next);
      first = false;
    }
    if (first) {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 65536), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) order[i] = static_cast<std::uint32_t>(i);
      });
    }
  });
  return order;
}

struct KnnIndex::Impl {
  Eigen::Matrix3Xd points;            // caller order
  Eigen::Matrix3Xd sorted;            // Morton order: sorted.col(s) = points.col(order[s]); empty if that is points
  std::vector<std::uint32_t> order;   // sorted position → caller index
  MatrixAdaptor adaptor;
  // Built on the first knn()/radius() call: knn_graph() mostly runs on the grid and never
  // needs it. call_once keeps concurrent const queries safe.
  std::once_flag tree_once;
  std::unique_ptr<Tree> tree;
  const Tree& ensure_tree() {
    std::call_once(tree_once, [this] {
      tree = std::make_unique<Tree>(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(16));
      tree->buildIndex();
    });
    return *tree;
  }
};

KnnIndex::KnnIndex(const Eigen::Matrix3Xd& points, int threads) : impl_(std::make_unique<Impl>()) {
  if (points.cols() > static_cast<Eigen::Index>(UINT32_MAX)) {
    throw Error(ErrorCode::kInvalidArgument, "KnnIndex: more than 2^32 points");
  }
  const auto n = static_cast<std::size_t>(points.cols());
  // The copy without a serial first touch: uninitialised (Eigen does not fill), then written
  // by fixed chunks on `threads`.
  impl_->points.resize(3, points.cols());
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 16384), [&](const tbb::blocked_range<std::size_t>& r) {
      const auto b = static_cast<Eigen::Index>(r.begin()), e = static_cast<Eigen::Index>(r.end());
      impl_->points.middleCols(b, e - b) = points.middleCols(b, e - b);
    });
  });
  bool identity = true;
  if (n > 0) {
    impl_->order = tessera::spatial_order(points, threads);
    for (std::size_t s = 0; s < n && identity; ++s) identity = impl_->order[s] == s;
  }
  // Already in Morton order (the pipelines sort before they index): the tree reads the
  // caller's copy, rather than a second identical one.
  if (!identity) {
    impl_->sorted.resize(3, points.cols());
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t s = r.begin(); s != r.end(); ++s) {
          impl_->sorted.col(static_cast<Eigen::Index>(s)) = points.col(static_cast<Eigen::Index>(impl_->order[s]));
        }
      });
    });
  }
  impl_->adaptor.points = identity ? &impl_->points : &impl_->sorted;
}

KnnIndex::~KnnIndex() = default;
KnnIndex::KnnIndex(KnnIndex&&) noexcept = default;
KnnIndex& KnnIndex::operator=(KnnIndex&&) noexcept = default;

std::size_t KnnIndex::size() const noexcept { return static_cast<std::size_t>(impl_->points.cols()); }
const Eigen::Matrix3Xd& KnnIndex::points() const noexcept { return impl_->points; }
const std::vector<std::uint32_t>& KnnIndex::spatial_order() const noexcept { return impl_->order; }

void KnnIndex::knn(const Eigen::Vector3d& query, std::size_t k, std::vector<std::uint32_t>& indices,
                   std::vector<double>& dist_sq) const {
  k = std::min(k, size());
  indices.resize(k);
  dist_sq.resize(k);
  if (k == 0) return;
  CanonicalKnnResult result(k, impl_->order.data(), indices.data(), dist_sq.data());
  impl_->ensure_tree().findNeighbors(result, query.data(), nanoflann::SearchParams());
  indices.resize(result.size());
  dist_sq.resize(result.size());
}

void KnnIndex::radius(const Eigen::Vector3d& query, double radius, std::vector<std::uint32_t>& indices,
                      std::vector<double>& dist_sq) const {
  indices.clear();
  dist_sq.clear();
  if (size() == 0 || !(radius >= 0.0)) return;
  // nanoflann's radius search takes the SQUARED radius.
  std::vector<std::pair<std::uint32_t, double>> matches;
  nanoflann::SearchParams params;
  params.sorted = false;
  impl_->ensure_tree().radiusSearch(query.data(), radius * radius, matches, params);
  indices.resize(matches.size());
  dist_sq.resize(matches.size());
  for (std::size_t i = 0; i < matches.size(); ++i) {
    indices[i] = impl_->order[matches[i].first];
    dist_sq[i] = matches[i].second;
  }
  sort_by_distance_then_index(indices, dist_sq);
}

namespace detail {

KnnGraph knn_graph_relabelled(const KnnIndex& index, const std::vector<std::uint32_t>& rank,
                              const KnnGraphOptions& options) {
  return knn_graph_relabelled(index.points(), index.spatial_order(), rank, options, &index);
}

KnnGraph knn_graph_relabelled(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& order,
                              const std::vector<std::uint32_t>& rank, const KnnGraphOptions& options,
                              const KnnIndex* index) {
  if (options.k == 0) throw Error(ErrorCode::kInvalidArgument, "knn_graph: k must be at least 1");
  const auto n = static_cast<std::size_t>(points.cols());
  if (rank.size() != n || order.size() != n) {
    throw Error(ErrorCode::kInvalidArgument, "knn_graph_relabelled: rank or order size differs from the points");
  }
  KnnGraph graph;
  if (n < 2) return graph;
  const std::size_t k = std::min(options.k, n - 1);
  graph.k = k;
  detail::resize_fresh(graph.indices, n * k, options.threads);
  if (options.distances) detail::resize_fresh(graph.dist_sq, n * k, options.threads);
  // The identity (points already in Morton order): no relabelling lookups.
  bool identity = true;
  for (std::size_t i = 0; i < n && identity; ++i) identity = rank[i] == i;
  if (options.use_grid && grid_knn_graph(points, order, k, options.threads, graph, identity ? nullptr : rank.data())) {
    return graph;
  }
  // The kd-tree path (uneven spread): an index only now when the caller has none.
  std::unique_ptr<KnnIndex> own;
  if (index == nullptr) {
    own = std::make_unique<KnnIndex>(points, options.threads);
    index = own.get();
  }
  const KnnGraph plain =
      knn_graph(*index, {.k = k, .threads = options.threads, .use_grid = false, .distances = options.distances});
  tessera::detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::size_t to = std::size_t{rank[i]} * k;
        for (std::size_t t = 0; t < k; ++t) graph.indices[to + t] = rank[plain.indices[i * k + t]];
        if (options.distances) {
          for (std::size_t t = 0; t < k; ++t) graph.dist_sq[to + t] = plain.dist_sq[i * k + t];
        }
      }
    });
  });
  return graph;
}

}  // namespace detail

KnnGraph knn_graph(const KnnIndex& index, const KnnGraphOptions& options) {
  if (options.k == 0) throw Error(ErrorCode::kInvalidArgument, "knn_graph: k must be at least 1");
  const std::size_t n = index.size();
  KnnGraph graph;
  if (n < 2) return graph;
  const std::size_t k = std::min(options.k, n - 1);
  graph.k = k;
  detail::resize_fresh(graph.indices, n * k, options.threads);
  if (options.distances) detail::resize_fresh(graph.dist_sq, n * k, options.threads);
  const Eigen::Matrix3Xd& pts = index.points();
  const std::vector<std::uint32_t>& order = index.spatial_order();
  graph.order = order;
  if (options.use_grid && detail::grid_knn_graph(pts, order, k, options.threads, graph)) return graph;
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<std::uint32_t> idx;
      std::vector<double> d2;
      // Queries in Morton order (cache-coherent); each writes only its own row.
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::size_t i = order[s];
        index.knn(pts.col(static_cast<Eigen::Index>(i)), k + 1, idx, d2);
        std::size_t out = i * k;
        const std::size_t end = out + k;
        for (std::size_t j = 0; j < idx.size() && out < end; ++j) {
          if (idx[j] == i) continue;
          graph.indices[out] = idx[j];
          if (options.distances) graph.dist_sq[out] = static_cast<float>(d2[j]);
          ++out;
        }
        // If i was not among its own k+1 results (≥ k+1 exact duplicates), drop the farthest.
      }
    });
  });
  return graph;
}

}  // namespace tessera
