#pragma once
// Private: the all-points kNN graph on a uniform grid (knn_graph's fast path). Surface
// samples fill a thin shell of a 3D grid evenly, so the k nearest of a point lie in a
// handful of grid rows next to it, each a contiguous run of the cell-sorted points; that
// beats a kd-tree descent per query. The result is exactly the kd-tree's (same squared
// distances bit for bit, same canonical tie rule), which tests check.

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "tessera/neighbors/knn_index.hpp"

namespace tessera::detail {

/// Asks the kernel to back [data, data + bytes) with huge pages where it is large (Linux,
/// transparent huge pages in madvise mode; elsewhere nothing). Only a hint.
inline void huge_page_hint(const void* data, std::size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  if (bytes >= 2 * kHuge) {
    const auto at = reinterpret_cast<std::uintptr_t>(data);
    const std::uintptr_t begin = (at + kHuge - 1) & ~(kHuge - 1), end = (at + bytes) & ~(kHuge - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
#else
  (void)data;
  (void)bytes;
#endif
}

/// v.resize(n) of an empty vector, first asking the kernel to back the new block with huge
/// pages where it is large: the kNN graph's arrays are hundreds of MB at 1M points, and
/// faulting them in 4 KiB pages cost more than the zeroing itself. Only a hint; the
/// contents are the same either way.
template <class T, class Alloc>
void resize_fresh(std::vector<T, Alloc>& v, std::size_t n) {
  v.reserve(n);
  huge_page_hint(v.data(), n * sizeof(T));
  v.resize(n);
}

/// Faults in [data, data + bytes) writable ahead of use, split over `threads` (0 = all
/// cores): a fresh block of tens of MB is zeroed by the kernel page by page on first touch,
/// and a serial first touch (a vector's value-initialising resize, a serial scatter) did that
/// zeroing on one core. Only a hint (Linux ≥ 5.14, MADV_POPULATE_WRITE; ignored elsewhere
/// and for small blocks); the memory's contents are unchanged.
void prefault(void* data, std::size_t bytes, int threads);

/// resize_fresh(v, n) with the new block faulted in by prefault() first: the resize's zero
/// fill then writes pages that are already there.
template <class T, class Alloc>
void resize_fresh(std::vector<T, Alloc>& v, std::size_t n, int threads) {
  const bool fresh = v.empty();
  v.reserve(n);
  huge_page_hint(v.data(), n * sizeof(T));
  if (fresh) prefault(v.data(), n * sizeof(T), threads);
  v.resize(n);
}

/// n T's (trivially copyable) without a zero fill, for arrays written in full (in parallel)
/// before they are read: the first touch then faults the pages in on every thread. No
/// huge-page hint: on these short-lived blocks it raised the pipeline's peak RSS (1M uniform
/// torus, --threads 1: 315 -> 319 MiB; measured, the mechanism not analysed).
template <class T>
class UninitArray {
  static_assert(std::is_trivially_copyable_v<T>);

 public:
  UninitArray() = default;
  explicit UninitArray(std::size_t n) : data_(new T[n]) {}
  T& operator[](std::size_t i) noexcept { return data_[i]; }
  const T& operator[](std::size_t i) const noexcept { return data_[i]; }
  T* data() noexcept { return data_.get(); }
  void swap(UninitArray& o) noexcept { data_.swap(o.data_); }

 private:
  std::unique_ptr<T[]> data_;
};

/// The bounding box of `points` (3 × n, n ≥ 1) by fixed chunks on `threads` (min and max are
/// exact, so the box does not depend on the chunking). Returns false when a coordinate is
/// NaN (lo, hi then unspecified).
bool bounding_box(const Eigen::Matrix3Xd& points, int threads, Eigen::Vector3d& lo, Eigen::Vector3d& hi);

/// A growable array of trivially copyable T in its own memory mapping (Linux; elsewhere
/// malloc/realloc): freeing it hands the pages back to the system at once, where the heap
/// keeps a freed block of a few hundred KB resident until a trim. For per-block lists that
/// are freed one by one while their joined copy is written (the LDT candidate rows: both
/// alive in full were the candidate stage's peak). Contents beyond size() are unspecified.
/// MappedArray(false) keeps it in the heap instead, for lists too small to matter: a mapping
/// each cost more there (mmap, mremap's page-table moves, munmap's TLB shootdown on the
/// other cores) than their pages were worth — a tenth of the bunny's run.
template <class T>
class MappedArray {
  static_assert(std::is_trivially_copyable_v<T>);

 public:
  MappedArray() = default;
  explicit MappedArray(bool mapped) : mapped_(mapped) {}
  MappedArray(const MappedArray&) = delete;
  MappedArray& operator=(const MappedArray&) = delete;
  MappedArray(MappedArray&& o) noexcept
      : data_(std::exchange(o.data_, nullptr)), size_(std::exchange(o.size_, 0)), bytes_(std::exchange(o.bytes_, 0)),
        mapped_(o.mapped_) {}
  MappedArray& operator=(MappedArray&& o) noexcept {
    if (this != &o) {
      release();
      data_ = std::exchange(o.data_, nullptr);
      size_ = std::exchange(o.size_, 0);
      bytes_ = std::exchange(o.bytes_, 0);
      mapped_ = o.mapped_;
    }
    return *this;
  }
  ~MappedArray() { release(); }

  /// Room for at least n entries, keeping the contents. Throws std::bad_alloc.
  void reserve(std::size_t n) {
    if (n * sizeof(T) <= bytes_) return;
    constexpr std::size_t kPage = 4096;
    const std::size_t bytes = (n * sizeof(T) + kPage - 1) / kPage * kPage;
    void* at;
#if defined(__linux__)
    if (mapped_) {
      at = data_ == nullptr ? mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0)
                            : mremap(data_, bytes_, bytes, MREMAP_MAYMOVE);
      if (at == MAP_FAILED) throw std::bad_alloc();
#if defined(MADV_POPULATE_WRITE)
      // A first mapping (sized by the caller's estimate) faulted in by one call instead of one
      // trap per page on first touch (on virtual machines a fault costs microseconds: the LDT
      // candidate rows were ~24k faults at 1M points). Not a grown one: its doubled tail is
      // mostly never used. Only a hint; ignored where unsupported.
      // release_unused() hands back what the estimate had too many.
      if (bytes_ == 0) madvise(at, bytes, MADV_POPULATE_WRITE);
#endif
    } else
#endif
    {
      at = std::realloc(data_, bytes);
      if (at == nullptr) throw std::bad_alloc();
    }
    data_ = static_cast<T*>(at);
    bytes_ = bytes;
  }
  /// Appends src[0, count) (src must not point into this array).
  void append(const T* src, std::size_t count) {
    if ((size_ + count) * sizeof(T) > bytes_) reserve(std::max(size_ + count, 2 * (bytes_ / sizeof(T))));
    if (count > 0) std::memcpy(data_ + size_, src, count * sizeof(T));
    size_ += count;
  }
  /// Room for `room` entries past size(), returned for writing in place; commit(count) then
  /// appends the first `count` of them (the rest stay unspecified). Throws std::bad_alloc.
  T* tail(std::size_t room) {
    if ((size_ + room) * sizeof(T) > bytes_) reserve(std::max(size_ + room, 2 * (bytes_ / sizeof(T))));
    return data_ + size_;
  }
  /// Appends the first `count` entries written at tail() (count ≤ its room).
  void commit(std::size_t count) noexcept { size_ += count; }
  const T* data() const noexcept { return data_; }
  std::size_t size() const noexcept { return size_; }
  /// Hands the whole pages past size() back to the system (mapped arrays on Linux; elsewhere
  /// nothing): what the first reservation faulted in and the list did not fill. The capacity
  /// stays; those pages read as zeros if touched again.
  void release_unused() noexcept {
#if defined(__linux__)
    if (!mapped_ || data_ == nullptr) return;
    constexpr std::size_t kPage = 4096;
    const std::size_t used = (size_ * sizeof(T) + kPage - 1) / kPage * kPage;
    if (used < bytes_) madvise(reinterpret_cast<char*>(data_) + used, bytes_ - used, MADV_DONTNEED);
#endif
  }
  /// Frees the storage (the pages go back to the system); the array is then empty.
  void release() noexcept {
    if (data_ != nullptr) {
#if defined(__linux__)
      if (mapped_) munmap(data_, bytes_);
      else
#endif
        std::free(data_);
    }
    data_ = nullptr;
    size_ = bytes_ = 0;
  }

 private:
  T* data_ = nullptr;
  std::size_t size_ = 0, bytes_ = 0;
  bool mapped_ = true;
};

/// Fills graph.indices / graph.dist_sq (n × k, k ≤ n − 1 already clamped by the caller;
/// dist_sq may be left empty, it is then not written)
/// with the k nearest other points of every point: ascending by squared distance
/// ((q−p)x² + (q−p)y²) + (q−p)z², ties by the lower index, self excluded by index.
/// Returns false, leaving the graph untouched, when the points are too unevenly spread
/// for one grid (far outliers, most points coincident); the caller then uses the kd-tree.
/// With `label` (n entries, a permutation), row i is stored at label[i] and its entries as
/// label[j]: the same graph relabelled (ties are still decided by the original indices).
bool grid_knn_graph(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, std::size_t k,
                    int threads, KnnGraph& graph, const std::uint32_t* label = nullptr);

/// knn_graph(index, options) with point i renamed rank[i] (`rank` a permutation of the
/// index's points): row rank[i] lists rank[j] for the j of row i, in the same order (ties
/// still decided by the original indices), and `order` is left empty. With rank the inverse
/// of index.spatial_order() this is the graph of the spatially sorted copy, for stages that
/// work there and map their results back bit-identically.
KnnGraph knn_graph_relabelled(const KnnIndex& index, const std::vector<std::uint32_t>& rank,
                              const KnnGraphOptions& options);

/// The same from the points and their spatial order (tessera::spatial_order(points)), with
/// no KnnIndex unless the grid declines them: a stage that only wants the graph then skips
/// the index's two copies of the points. `index` (nullable) is an index over `points` to
/// use on that kd-tree path. Same graph as the overload above.
KnnGraph knn_graph_relabelled(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& order,
                              const std::vector<std::uint32_t>& rank, const KnnGraphOptions& options,
                              const KnnIndex* index = nullptr);


/// Exact ball queries on a uniform grid over a fixed point set (the LDT candidate sets,
/// dissertation §6.7: up to a million balls of a few tens of points each, where a kd-tree
/// radius query per point was far too slow). The points are cell-sorted with their
/// coordinates contiguous, so a query scans one contiguous run per grid row of the cells its
/// ball overlaps. Distances are knn_dist_sq(query, q) bit for bit.
class BallGrid {
 public:
  BallGrid();
  ~BallGrid();
  BallGrid(BallGrid&&) noexcept;
  BallGrid& operator=(BallGrid&&) noexcept;

  /// Builds over `points` (3 × n, kept by reference: it must outlive the grid's queries) with
  /// cell edge `cell` (same units as the points; widened where it would give more than ~8
  /// cells per point), laid out in `morton_order` (= spatial_order(points); empty: index order, for points
  /// already sorted). Returns false,
  /// leaving the grid empty, when `cell` is not positive and finite, the points are not
  /// finite, or they are too unevenly spread for one grid (on average more than
  /// `max_mean_occupancy` points share a point's cell): the caller then uses a kd-tree.
  bool build(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, double cell,
             double max_mean_occupancy, int threads);
  bool empty() const noexcept;

  /// Hits of one query: ids[0, count) with their squared distances d_sq[0, count).
  struct Hits {
    std::vector<std::uint32_t> ids;
    std::vector<double> d_sq;
    std::size_t count = 0;
  };
  /// Every point q with knn_dist_sq(query, q) ≤ r_sq (r_sq ≥ 0; a point equal to the query
  /// is included), in grid order (deterministic, not sorted). Thread-safe (const); `hits`
  /// is per caller.
  void ball(const double* query, double r_sq, Hits& hits) const;
  /// The ball with the anisotropic test of LDT fused into the scan (dissertation §6.7,
  /// Q_p(q) = ‖q−p‖² + (n·(q−p))²): hits are the points with knn_dist_sq(query, q) ≤ r_sq
  /// and d_sq + h² ≤ r_sq, h = (n_x·(q−p)_x + n_y·(q−p)_y) + n_z·(q−p)_z evaluated in that
  /// order (as Eigen's Vector3d::dot does); `normal` null: no second test. Returns how many
  /// points have knn_dist_sq ≤ r_sq (tested or not; a point equal to the query counts).
  /// Same order rule and thread safety as ball().
  std::size_t ball_tested(const double* query, const double* normal, double r_sq, Hits& hits) const;

  /// A caller's copy of the points of a box of cells (coordinates contiguous, +inf padded),
  /// kept between queries: consecutive queries of a spatially sorted sweep mostly fall in
  /// the same box, and scanning one short array beat looking up and scanning a few dozen
  /// grid rows per query (the row bookkeeping and its branches were most of the search).
  struct Block {
    std::array<std::int64_t, 3> lo{0, 0, 0}, hi{-1, -1, -1};  ///< cells held (none at first)
    std::vector<double> x, y, z;
    std::vector<std::uint32_t> id;
    std::size_t count = 0;
    std::int64_t margin = 0;  ///< cells gathered beyond a query's own range, per side
  };
  /// ball_tested() on `block`, which is first refilled (the query's cell range widened by
  /// block.margin) when it does not hold every cell the query's ball reaches. Same hits as
  /// ball_tested() as a set; their order follows the block. `block` is per caller and
  /// belongs to this grid (build() again: start with a fresh Block).
  std::size_t ball_tested(const double* query, const double* normal, double r_sq, Hits& hits, Block& block) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tessera::detail
