// All-points kNN on a uniform grid (see grid_knn_detail.hpp).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <vector>

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "neighbors/radix_sort_detail.hpp"

// The query kernel is compiled twice, for AVX2 and for baseline x86-64, and the loader picks
// one (GCC function multiversioning): the binary still runs on any x86-64. No FMA target on
// purpose: a fused multiply-add would round the squared distances differently from
// knn_dist_sq(), and GCC contracts a*b + c whenever FMA is available.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_ADDRESS__)
#define TESSERA_KNN_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define TESSERA_KNN_CLONES
#endif

namespace tessera::detail {

void prefault(void* data, std::size_t bytes, int threads) {
#if defined(__linux__) && defined(MADV_POPULATE_WRITE)
  // Whole 2 MiB pieces (a huge page each, when the hint took): the threads then never
  // fault the same page. Small blocks are left to the first touch.
  constexpr std::uintptr_t kPiece = std::uintptr_t{2} << 20;
  if (data == nullptr || bytes < 2 * kPiece) return;
  const auto at = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t begin = at & ~(std::uintptr_t{4095}), end = at + bytes;
  const std::uintptr_t first = (begin + kPiece - 1) & ~(kPiece - 1);
  const std::size_t pieces = (end - first + kPiece - 1) / kPiece;
  with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pieces + 1, 1), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t p = r.begin(); p != r.end(); ++p) {
        // Piece 0 is the head before the first 2 MiB boundary.
        const std::uintptr_t lo = p == 0 ? begin : first + (p - 1) * kPiece;
        const std::uintptr_t hi = p == 0 ? first : std::min<std::uintptr_t>(end, lo + kPiece);
        const std::uintptr_t hi_page = (hi + 4095) & ~(std::uintptr_t{4095});
        if (hi_page > lo) madvise(reinterpret_cast<void*>(lo), hi_page - lo, MADV_POPULATE_WRITE);
      }
    });
  });
#else
  (void)data;
  (void)bytes;
  (void)threads;
#endif
}

bool bounding_box(const Eigen::Matrix3Xd& points, int threads, Eigen::Vector3d& lo, Eigen::Vector3d& hi) {
  const auto n = static_cast<std::size_t>(points.cols());
  constexpr std::size_t kChunk = 65536;
  const std::size_t chunks = (n + kChunk - 1) / kChunk;
  std::vector<Eigen::Vector3d> chunk_lo(chunks), chunk_hi(chunks);
  std::vector<std::uint8_t> chunk_nan(chunks, 0);
  with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t c = r.begin(); c != r.end(); ++c) {
        const std::size_t b = c * kChunk, e = std::min(n, b + kChunk);
        const double* p = points.col(static_cast<Eigen::Index>(b)).data();
        double l[3] = {p[0], p[1], p[2]}, u[3] = {p[0], p[1], p[2]};
        bool nan = false;
        for (std::size_t s = b; s < e; ++s) {
          p = points.col(static_cast<Eigen::Index>(s)).data();
          for (int a = 0; a < 3; ++a) {
            l[a] = std::min(l[a], p[a]);
            u[a] = std::max(u[a], p[a]);
            nan = nan || p[a] != p[a];
          }
        }
        chunk_lo[c] = Eigen::Vector3d(l[0], l[1], l[2]);
        chunk_hi[c] = Eigen::Vector3d(u[0], u[1], u[2]);
        chunk_nan[c] = nan ? 1 : 0;
      }
    });
  });
  lo = chunk_lo[0];
  hi = chunk_hi[0];
  for (std::size_t c = 0; c < chunks; ++c) {
    if (chunk_nan[c] != 0) return false;
    lo = lo.cwiseMin(chunk_lo[c]);
    hi = hi.cwiseMax(chunk_hi[c]);
  }
  return true;
}

namespace {

// Cell edge = this × the typical k-th-neighbour distance: the 3 × 3 × 3 block around a
// cell then holds the k nearest of most of its points (the result does not depend on it).
constexpr double kCellPerRadius = 1.0;
// A query first keeps the block's points within this × the previous query's squared k-th
// distance: about 1.25 k of them on a surface, so the ranking that orders them is short
// (1.2-1.44 measured within noise of each other).
constexpr double kGuessFactorSq = 1.25;
// When fewer than k pass, the guess is widened by this (squared), then by its square, its
// fourth power, then to everything.
constexpr double kRetryFactorSq = 1.5;
// Up to this many, the filtered candidates are ranked by counting instead of sorted.
constexpr std::size_t kMaxRanked = 96;
// At most this many cells per point (the dense offset array stays O(n)).
constexpr double kMaxCellsPerPoint = 8.0;
// A grid whose points see on average more than this × k others in their own cell is too
// unbalanced (outliers stretched the box): the kd-tree is used instead.
constexpr double kMaxMeanOccupancy = 16.0;
// A ball reaching more grid rows than this is not searched through a Block.
constexpr std::int64_t kMaxBlockRows = 25;
// Lanes of the vector loops (4 doubles = one AVX2 register, two SSE2 registers).
constexpr std::size_t kLanes = 4;

typedef double V4d __attribute__((vector_size(32)));
typedef std::int64_t V4l __attribute__((vector_size(32)));
typedef std::uint32_t V4u __attribute__((vector_size(16)));
typedef float V8f __attribute__((vector_size(32)));
typedef float V4f __attribute__((vector_size(16)));
typedef std::int32_t V8i __attribute__((vector_size(32)));

// Four sorted slots p = (x, y, z)[t, t + 4) against the query q (each coordinate in all
// lanes): the differences dx = qx − px, … and exactly knn_dist_sq(q, p) per lane,
// ((0 + dx²) + dy²) + dz² with 0 + dx² = dx². One kernel for the kNN and the ball scans, so
// their distances agree bit for bit.
struct LaneDistances {
  V4d dx, dy, dz, d_sq;
};
__attribute__((always_inline)) inline LaneDistances lane_distances(const double* x, const double* y, const double* z,
                                                                   std::size_t t, const V4d& qx, const V4d& qy,
                                                                   const V4d& qz) {
  V4d px, py, pz;
  __builtin_memcpy(&px, x + t, sizeof px);
  __builtin_memcpy(&py, y + t, sizeof py);
  __builtin_memcpy(&pz, z + t, sizeof pz);
  const V4d dx = qx - px, dy = qy - py, dz = qz - pz;
  return {dx, dy, dz, (dx * dx + dy * dy) + dz * dz};
}

// Compaction tables: for each 4-bit lane mask, the passing lanes' positions packed to the
// front, and how many there are.
constexpr std::array<std::array<std::uint32_t, 4>, 16> kPack = [] {
  std::array<std::array<std::uint32_t, 4>, 16> pack{};
  for (std::uint32_t mask = 0; mask < 16; ++mask) {
    std::uint32_t at = 0;
    for (std::uint32_t lane = 0; lane < 4; ++lane) {
      if ((mask >> lane) & 1u) pack[mask][at++] = lane;
    }
  }
  return pack;
}();
constexpr std::array<std::uint8_t, 16> kPackCount = {0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4};

// Typical k-th-neighbour distance, estimated cheaply from neighbours in Morton order
// (close in space, a superset-ish of the true neighbourhood): an overestimate at worst.
double typical_radius(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& order, std::size_t k) {
  const std::size_t n = order.size();
  const std::size_t samples = std::min<std::size_t>(n, 512);
  const std::size_t window = 4 * k;
  std::vector<double> radii;
  radii.reserve(samples);
  std::vector<double> d;
  for (std::size_t t = 0; t < samples; ++t) {
    const std::size_t s = t * n / samples;
    const std::size_t lo = s > window ? s - window : 0, hi = std::min(n, s + window + 1);
    d.clear();
    const double* q = points.col(order[s]).data();
    for (std::size_t u = lo; u < hi; ++u) {
      if (u != s) d.push_back(knn_dist_sq(q, points.col(order[u]).data()));
    }
    if (d.size() < k) continue;
    std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(k - 1), d.end());
    radii.push_back(d[k - 1]);
  }
  if (radii.empty()) return 0.0;
  std::nth_element(radii.begin(), radii.begin() + static_cast<std::ptrdiff_t>(radii.size() / 2), radii.end());
  return std::sqrt(radii[radii.size() / 2]);
}

// A neighbour candidate: squared distance and caller index. Candidates are ranked by
// (distance, index), a strict total order, so the k best of any set do not depend on the
// order the set was gathered in.
struct Candidate {
  double d_sq;
  std::uint32_t id;
};
inline bool before(const Candidate& a, const Candidate& b) { return a.d_sq < b.d_sq || (a.d_sq == b.d_sq && a.id < b.id); }

// n T's (trivially copyable) without std::vector's zero fill: the grid's arrays are written
// in full right away, or (`zeroed`) counted into, and calloc hands large blocks over as the
// kernel's fresh zero pages, with nothing written first. Those fills were serial passes
// over ~20 MB for bunny_scans_aligned. Large blocks get the huge-page hint of resize_fresh.
template <class T>
class FreshArray {
 public:
  /// `threads` ≥ 0: the block is also faulted in by prefault() on that many threads (for
  /// an array whose first touch is a serial pass).
  void allocate(std::size_t n, bool zeroed, int threads = -1) {
    void* raw = zeroed ? std::calloc(n, sizeof(T)) : std::malloc(n * sizeof(T));
    if (raw == nullptr && n > 0) throw std::bad_alloc();
    huge_page_hint(raw, n * sizeof(T));
    if (threads >= 0) prefault(raw, n * sizeof(T), threads);
    data_.reset(static_cast<T*>(raw));
  }
  T& operator[](std::size_t i) { return data_.get()[i]; }
  const T& operator[](std::size_t i) const { return data_.get()[i]; }
  T* data() { return data_.get(); }
  const T* data() const { return data_.get(); }

 private:
  struct Free {
    void operator()(T* p) const { std::free(p); }
  };
  std::unique_ptr<T, Free> data_;
};

struct Grid {
  Eigen::Vector3d lo;
  double h = 0.0, inv_h = 0.0;
  std::array<std::int64_t, 3> dims{};
  FreshArray<std::uint32_t> start;  // cell c holds sorted points [start[c], start[c+1])
  FreshArray<double> x, y, z;       // cell-sorted coordinates (one array per axis: the
                                    // distance loop over a run vectorises)
  FreshArray<std::uint32_t> id;     // cell-sorted point → caller index
  double slack = 0.0;                // see the stopping bound

  // Truncation instead of floor (a libm call on baseline x86-64): they differ only below
  // 0, which the clamp maps to cell 0 either way.
  std::int64_t axis_cell(double v, int a) const {
    const auto c = static_cast<std::int64_t>((v - lo(a)) * inv_h);
    return std::clamp<std::int64_t>(c, 0, dims[static_cast<std::size_t>(a)] - 1);
  }
  std::size_t cell(std::int64_t x, std::int64_t y, std::int64_t z) const {
    return static_cast<std::size_t>((z * dims[1] + y) * dims[0] + x);
  }
  // How far every point outside the cell block [c0, c1] is from q at least (shrunk by the
  // slack); +inf when the block is the whole grid, ≤ 0 when nothing is guaranteed.
  double outside_bound(const double* q, const std::array<std::int64_t, 3>& c0, const std::array<std::int64_t, 3>& c1) const {
    double bound = std::numeric_limits<double>::infinity();
    bool whole = true;
    for (std::size_t a = 0; a < 3; ++a) {
      if (c0[a] > 0) {
        bound = std::min(bound, q[a] - (lo(static_cast<Eigen::Index>(a)) + static_cast<double>(c0[a]) * h));
        whole = false;
      }
      if (c1[a] < dims[a] - 1) {
        bound = std::min(bound, lo(static_cast<Eigen::Index>(a)) + static_cast<double>(c1[a] + 1) * h - q[a]);
        whole = false;
      }
    }
    return whole ? bound : bound - slack;
  }
};

// Per-thread buffers of the general search (the growing block, for the few points whose k
// nearest are not all in their cell's 3 × 3 × 3 block). A pass gathers the squared distances
// of all points in its new cells in one branch-free loop, then keeps the k best of (previous
// best ∪ new) by one selection of the k-th distance and a sort of the few at or below it.
struct Scratch {
  std::vector<double> d_sq;         // gathered distances
  std::vector<std::uint32_t> slot;  // their cell-sorted slots
  std::vector<double> select;       // copy for nth_element
  std::vector<Candidate> best;      // the k best so far, sorted by before()
  std::vector<Candidate> merged;
};

// Keeps the k best of scratch.best ∪ the gathered candidates (slots mapped to caller ids).
void merge_best(Scratch& sc, std::size_t gathered, std::size_t k, const std::uint32_t* id) {
  auto& best = sc.best;
  // With k known, a new candidate farther than the current k-th can never enter.
  const bool full = best.size() == k;
  const double worst = full ? best.back().d_sq : std::numeric_limits<double>::infinity();
  std::size_t kept = 0;
  for (std::size_t t = 0; t < gathered; ++t) {
    if (sc.d_sq[t] <= worst) {
      sc.d_sq[kept] = sc.d_sq[t];
      sc.slot[kept] = sc.slot[t];
      ++kept;
    }
  }
  if (kept == 0) return;
  const std::size_t total = best.size() + kept;
  double cut = std::numeric_limits<double>::infinity();
  if (total > k) {
    // The k-th smallest distance of the union: everything strictly below it is in, ties at
    // it are decided by index in the sort below.
    sc.select.assign(sc.d_sq.begin(), sc.d_sq.begin() + static_cast<std::ptrdiff_t>(kept));
    for (const Candidate& c : best) sc.select.push_back(c.d_sq);
    std::nth_element(sc.select.begin(), sc.select.begin() + static_cast<std::ptrdiff_t>(k - 1), sc.select.end());
    cut = sc.select[k - 1];
  }
  auto& merged = sc.merged;
  merged.clear();
  for (const Candidate& c : best) {
    if (c.d_sq <= cut) merged.push_back(c);
  }
  for (std::size_t t = 0; t < kept; ++t) {
    if (sc.d_sq[t] <= cut) merged.push_back({sc.d_sq[t], id[sc.slot[t]]});
  }
  std::sort(merged.begin(), merged.end(), before);
  if (merged.size() > k) merged.resize(k);
  best.swap(merged);
}

// The k nearest of sorted point s by a block grown until the k-th distance is below the
// distance to every unscanned cell (any spread of points): sc.best, sorted by before().
// `seeded`: sc.best already holds the k best of s's 3 × 3 × 3 block (what the first pass
// would find), so the search starts by growing it.
void general_query(const Grid& g, std::size_t s, std::size_t k, Scratch& sc, bool seeded) {
  const double q[3] = {g.x[s], g.y[s], g.z[s]};
  std::array<std::int64_t, 3> c0{}, c1{};
  for (int a = 0; a < 3; ++a) {
    const std::int64_t c = g.axis_cell(q[a], a);
    c0[static_cast<std::size_t>(a)] = std::max<std::int64_t>(0, c - 1);
    c1[static_cast<std::size_t>(a)] = std::min<std::int64_t>(g.dims[static_cast<std::size_t>(a)] - 1, c + 1);
  }
  // The block scanned so far (empty before the first pass): a grown block only gathers the
  // points of its new cells.
  std::array<std::int64_t, 3> s0{0, 0, 0}, s1{-1, -1, -1};
  if (!seeded) sc.best.clear();
  for (bool scan = !seeded;; scan = true) {
   if (scan) {
    std::size_t gathered = 0;
    std::size_t self_pos = std::numeric_limits<std::size_t>::max();
    auto scan_run = [&](std::int64_t x0, std::int64_t x1, std::int64_t y, std::int64_t z) {
      if (x0 > x1) return;
      const std::uint32_t b = g.start[g.cell(x0, y, z)], e = g.start[g.cell(x1, y, z) + 1];
      if (sc.d_sq.size() < gathered + (e - b)) {
        sc.d_sq.resize(2 * (gathered + (e - b)));
        sc.slot.resize(sc.d_sq.size());
      }
      double* out = sc.d_sq.data() + gathered;
      std::uint32_t* slot = sc.slot.data() + gathered;
      for (std::uint32_t t = b; t < e; ++t) {
        // Exactly knn_dist_sq(q, p): ((0 + dx²) + dy²) + dz², and 0 + dx² = dx².
        const double dx = q[0] - g.x[t], dy = q[1] - g.y[t], dz = q[2] - g.z[t];
        out[t - b] = (dx * dx + dy * dy) + dz * dz;
        slot[t - b] = t;
      }
      if (s >= b && s < e) self_pos = gathered + (s - b);
      gathered += e - b;
    };
    // One grid row of the block is one contiguous run of sorted points; a row already
    // partly scanned only gets its new ends.
    for (std::int64_t z = c0[2]; z <= c1[2]; ++z) {
      for (std::int64_t y = c0[1]; y <= c1[1]; ++y) {
        if (y >= s0[1] && y <= s1[1] && z >= s0[2] && z <= s1[2]) {
          scan_run(c0[0], s0[0] - 1, y, z);
          scan_run(s1[0] + 1, c1[0], y, z);
        } else {
          scan_run(c0[0], c1[0], y, z);
        }
      }
    }
    // The query itself is excluded by its slot (the order of the gathered ones is free).
    if (self_pos < gathered) {
      --gathered;
      sc.d_sq[self_pos] = sc.d_sq[gathered];
      sc.slot[self_pos] = sc.slot[gathered];
    }
    merge_best(sc, gathered, k, g.id.data());
   }
    s0 = c0;
    s1 = c1;
    const double bound = g.outside_bound(q, c0, c1);
    const bool full = sc.best.size() == k;
    if (bound == std::numeric_limits<double>::infinity()) break;
    if (full && bound > 0.0 && sc.best.back().d_sq < bound * bound) break;
    // Grow the block to cover the ball of the current k-th distance (or by one ring when
    // that is not yet known or gives nothing new); at most the whole grid.
    bool grew = false;
    const double reach = full ? std::sqrt(sc.best.back().d_sq) + 2.0 * g.slack : -1.0;
    for (std::size_t a = 0; a < 3; ++a) {
      const auto ai = static_cast<int>(a);
      std::int64_t lo = c0[a] - 1, hi = c1[a] + 1;
      if (reach >= 0.0) {
        lo = std::min(c0[a], g.axis_cell(q[a] - reach, ai));
        hi = std::max(c1[a], g.axis_cell(q[a] + reach, ai));
      }
      lo = std::max<std::int64_t>(0, lo);
      hi = std::min<std::int64_t>(g.dims[a] - 1, hi);
      grew = grew || lo != c0[a] || hi != c1[a];
      c0[a] = lo;
      c1[a] = hi;
    }
    if (!grew) {
      for (std::size_t a = 0; a < 3; ++a) {
        c0[a] = std::max<std::int64_t>(0, c0[a] - 1);
        c1[a] = std::min<std::int64_t>(g.dims[a] - 1, c1[a] + 1);
      }
    }
  }
}

// Per-thread buffers of the cell-block search.
struct BlockScratch {
  std::vector<double> bx, by, bz;   // the block's points, contiguous (padded to kLanes)
  std::vector<std::uint32_t> bid;   // their caller indices
  std::vector<double> d_sq;         // one query's distances to them
  std::vector<std::uint32_t> cand;  // positions of the distances within the guess
  std::array<double, kMaxRanked + 2 * kLanes> pd{};       // their distances
  std::array<std::uint32_t, kMaxRanked + 2 * kLanes> pu{};  // their caller indices
  std::array<double, kMaxRanked + 2 * kLanes> pid{};      // the same as doubles, when ties need them
  std::array<float, kMaxRanked + 2 * kLanes> pf{};  // the distances rounded to float
  std::array<std::uint32_t, kMaxRanked + 2 * kLanes> rank{};
  std::vector<Candidate> sorted;    // more than kMaxRanked of them
  std::vector<Candidate> best;      // the k best of the block, sorted by before()
  Scratch general;
};

// Rows of the sorted points [begin, end). Points of one cell share their 3 × 3 × 3 block,
// so it is gathered once into contiguous arrays; each query then evaluates all its
// distances in one vector loop, keeps those within a guess of its k-th distance, and orders
// them by counting. When the block does not provably hold a query's k nearest (the k-th
// distance reaches past its faces), that query takes the general search.
TESSERA_KNN_CLONES
void query_range(const Grid& g, std::size_t begin, std::size_t end, std::size_t k, KnnGraph& graph,
                 const std::uint32_t* label, BlockScratch& sc) {
  const double far = std::numeric_limits<double>::infinity();
  const double cap = std::numeric_limits<double>::max();  // excludes the padding (+inf)
  double guess_sq = 0.0;  // squared k-th distance of the previous query × kGuessFactorSq
  const bool distances = !graph.dist_sq.empty();
  sc.best.resize(k + 1);
  for (std::size_t s = begin; s < end;) {
    std::array<std::int64_t, 3> c{}, c0{}, c1{};
    {
      const double q[3] = {g.x[s], g.y[s], g.z[s]};
      for (int a = 0; a < 3; ++a) {
        const auto au = static_cast<std::size_t>(a);
        c[au] = g.axis_cell(q[a], a);
        c0[au] = std::max<std::int64_t>(0, c[au] - 1);
        c1[au] = std::min<std::int64_t>(g.dims[au] - 1, c[au] + 1);
      }
    }
    const std::size_t cell_end = std::min<std::size_t>(end, g.start[g.cell(c[0], c[1], c[2]) + 1]);
    // Gather the block, row by row (each row a contiguous run of sorted points); remember
    // where the cell's own run landed, to exclude each query by its position.
    std::size_t m = 0, own_at = 0, own_from = 0;
    for (std::int64_t z = c0[2]; z <= c1[2]; ++z) {
      for (std::int64_t y = c0[1]; y <= c1[1]; ++y) {
        const std::uint32_t b = g.start[g.cell(c0[0], y, z)], e = g.start[g.cell(c1[0], y, z) + 1];
        // Room for the padding to whole lanes, and for the candidates' padding to 8.
        if (sc.bx.size() < m + (e - b) + 2 * kLanes) {
          const std::size_t size = 2 * (m + (e - b) + 2 * kLanes);
          sc.bx.resize(size);
          sc.by.resize(size);
          sc.bz.resize(size);
          sc.bid.resize(size);
          sc.d_sq.resize(size);
          sc.cand.resize(size);
        }
        if (y == c[1] && z == c[2]) {
          own_at = m;
          own_from = b;
        }
        for (std::uint32_t t = b; t < e; ++t, ++m) {  // short runs: a plain loop beats four memmove calls
          sc.bx[m] = g.x[t];
          sc.by[m] = g.y[t];
          sc.bz[m] = g.z[t];
          sc.bid[m] = g.id[t];
        }
      }
    }
    // Padding at +inf: its distances are +inf, never kept.
    const std::size_t m_pad = (m + kLanes - 1) / kLanes * kLanes;
    for (std::size_t t = m; t < m_pad; ++t) {
      sc.bx[t] = sc.by[t] = sc.bz[t] = far;
      sc.bid[t] = 0;
    }
    for (; s < cell_end; ++s) {
      const double q[3] = {g.x[s], g.y[s], g.z[s]};
      double* __restrict d = sc.d_sq.data();
      const double* __restrict px = sc.bx.data();
      const double* __restrict py = sc.by.data();
      const double* __restrict pz = sc.bz.data();
      std::uint32_t* __restrict cand = sc.cand.data();
      // The query itself is excluded by its position: its lane's pass bit is cleared (and
      // its distance set to +inf for the retries).
      const std::size_t own = own_at + (s - own_from);
      const std::size_t own_block = own & ~(kLanes - 1), own_bit = std::size_t{1} << (own & (kLanes - 1));
      // Keep the candidates within the guess (retried wider when fewer than k pass): the k
      // best of the block are among them. Without a guess, or when too many pass, all are
      // sorted. The first try runs with the distance loop: branch-free compaction, four
      // lanes at a time, the lanes' pass bits picking a precomputed packing of positions.
      double limit = guess_sq > 0.0 ? guess_sq : cap;
      std::size_t passed = 0;
      const V4d qx = {q[0], q[0], q[0], q[0]}, qy = {q[1], q[1], q[1], q[1]}, qz = {q[2], q[2], q[2], q[2]};
      auto compact = [&](const V4d& dt, const V4d& lim, std::size_t t) {
        const V4l bits = (dt <= lim) & V4l{1, 2, 4, 8};
        const std::size_t mask =
            static_cast<std::size_t>(bits[0] | bits[1] | bits[2] | bits[3]) & ~(t == own_block ? own_bit : 0);
        V4u at;
        __builtin_memcpy(&at, kPack[mask].data(), sizeof at);
        at += static_cast<std::uint32_t>(t);
        __builtin_memcpy(cand + passed, &at, sizeof at);
        passed += kPackCount[mask];
      };
      {
        const V4d lim = {limit, limit, limit, limit};
        for (std::size_t t = 0; t < m_pad; t += kLanes) {
          const V4d dt = lane_distances(px, py, pz, t, qx, qy, qz).d_sq;
          __builtin_memcpy(d + t, &dt, sizeof dt);
          compact(dt, lim, t);
        }
      }
      d[own] = far;
      double retry_factor_sq = kRetryFactorSq;
      int retries = 0;
      for (;;) {
        if (passed >= k || limit == cap) break;
        limit = ++retries < 4 ? limit * retry_factor_sq : cap;
        retry_factor_sq *= retry_factor_sq;
        passed = 0;
        const V4d lim = {limit, limit, limit, limit};
        for (std::size_t t = 0; t < m_pad; t += kLanes) {
          V4d dt;
          __builtin_memcpy(&dt, d + t, sizeof dt);
          compact(dt, lim, t);
        }
      }
      bool ok = passed >= k;
      if (ok && passed <= kMaxRanked) {
        // Rank of each = how many precede it, counted in vector lanes. First on the
        // distances rounded to float, 8 lanes at a time: rounding is monotone, so when no
        // two floats tie (the ranks are then 0 .. passed − 1, which their sum tells) the
        // float order is the exact order. Else again by (distance, index) in double, a
        // strict order, so the ranks are distinct. The candidates are gathered straight into
        // vector registers (wide loads of narrow stores would stall), padded with the query's
        // own +inf distance, which precedes nothing.
        const std::size_t p_pad = (passed + kLanes - 1) / kLanes * kLanes;
        const std::size_t p_pad8 = (passed + 2 * kLanes - 1) / (2 * kLanes) * (2 * kLanes);
        for (std::size_t t = passed; t < p_pad8; ++t) cand[t] = static_cast<std::uint32_t>(own);
        for (std::size_t t = 0; t < p_pad8; t += 2 * kLanes) {
          const std::uint32_t* c = cand + t;
          const V4d lo = {d[c[0]], d[c[1]], d[c[2]], d[c[3]]}, hi = {d[c[4]], d[c[5]], d[c[6]], d[c[7]]};
          __builtin_memcpy(&sc.pd[t], &lo, sizeof lo);
          __builtin_memcpy(&sc.pd[t + kLanes], &hi, sizeof hi);
          const V4f flo = __builtin_convertvector(lo, V4f), fhi = __builtin_convertvector(hi, V4f);
          const V8f f = {flo[0], flo[1], flo[2], flo[3], fhi[0], fhi[1], fhi[2], fhi[3]};
          __builtin_memcpy(&sc.pf[t], &f, sizeof f);
        }
        for (std::size_t t = 0; t < passed; ++t) sc.pu[t] = sc.bid[cand[t]];
        // Eight ranks at a time: each candidate j, broadcast, is compared with eight i's.
        for (std::size_t i = 0; i < p_pad8; i += 2 * kLanes) {
          V8f fi;
          __builtin_memcpy(&fi, &sc.pf[i], sizeof fi);
          V8i count = {0, 0, 0, 0, 0, 0, 0, 0};
          for (std::size_t j = 0; j < passed; ++j) {
            const float fj = sc.pf[j];
            const V8f fv = {fj, fj, fj, fj, fj, fj, fj, fj};
            count -= fv < fi;
          }
          __builtin_memcpy(&sc.rank[i], &count, sizeof count);
        }
        std::size_t rank_sum = 0;
        for (std::size_t i = 0; i < passed; ++i) rank_sum += sc.rank[i];
        if (rank_sum != passed * (passed - 1) / 2) {
          for (std::size_t t = 0; t < p_pad; ++t) sc.pid[t] = static_cast<double>(sc.pu[t]);
          for (std::size_t i = 0; i < passed; ++i) {
            const double di = sc.pd[i], ii = sc.pid[i];
            const V4d dv = {di, di, di, di}, iv = {ii, ii, ii, ii};
            V4l count = {0, 0, 0, 0};
            for (std::size_t j = 0; j < p_pad; j += kLanes) {
              V4d dj, ij;
              __builtin_memcpy(&dj, &sc.pd[j], sizeof dj);
              __builtin_memcpy(&ij, &sc.pid[j], sizeof ij);
              count -= (dj < dv) | ((dj == dv) & (ij < iv));
            }
            sc.rank[i] = static_cast<std::uint32_t>(count[0] + count[1] + count[2] + count[3]);
          }
        }
        // Branch-free placement: ranks from k on all land in the spare entry best[k].
        for (std::size_t i = 0; i < passed; ++i) {
          sc.best[std::min<std::size_t>(sc.rank[i], k)] = {sc.pd[i], sc.pu[i]};
        }
      } else if (ok) {
        sc.sorted.clear();
        for (std::size_t t = 0; t < passed; ++t) sc.sorted.push_back({d[cand[t]], sc.bid[cand[t]]});
        std::partial_sort(sc.sorted.begin(), sc.sorted.begin() + static_cast<std::ptrdiff_t>(k), sc.sorted.end(), before);
        std::copy(sc.sorted.begin(), sc.sorted.begin() + static_cast<std::ptrdiff_t>(k), sc.best.begin());
      }
      const Candidate* best = sc.best.data();
      if (ok) {
        const double bound = g.outside_bound(q, c0, c1);
        ok = bound == far || (bound > 0.0 && sc.best[k - 1].d_sq < bound * bound);
      }
      if (!ok) {
        const bool seeded = passed >= k;
        if (seeded) sc.general.best.assign(sc.best.begin(), sc.best.begin() + static_cast<std::ptrdiff_t>(k));
        general_query(g, s, k, sc.general, seeded);
        best = sc.general.best.data();
      }
      guess_sq = kGuessFactorSq * best[k - 1].d_sq;
      const std::size_t row = label != nullptr ? label[g.id[s]] : g.id[s];
      std::uint32_t* out_idx = graph.indices.data() + row * k;
      for (std::size_t t = 0; t < k; ++t) out_idx[t] = label != nullptr ? label[best[t].id] : best[t].id;
      if (distances) {
        float* out_d = graph.dist_sq.data() + row * k;
        for (std::size_t t = 0; t < k; ++t) out_d[t] = static_cast<float>(best[t].d_sq);
      }
    }
  }
}

// The cell-sorted grid over `points` with cell edge `cell` (widened to at most
// kMaxCellsPerPoint cells per point). false when the cell is not positive and finite or the
// points see on average more than max_mean_occupancy others in their own cell.
// `morton_order` may be empty: the points are then laid out as if in index order.
bool build_cells(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, double cell,
                 double max_mean_occupancy, int threads, Grid& g) {
  const auto n = static_cast<std::size_t>(points.cols());
  const bool listed = !morton_order.empty();
  auto ordered = [&](std::size_t s) { return listed ? morton_order[s] : static_cast<std::uint32_t>(s); };
  // The bounding box in parallel: two serial passes over the positions were ~10 ms at 1M.
  Eigen::Vector3d hi;
  if (n == 0 || !bounding_box(points, threads, g.lo, hi)) return false;
  const Eigen::Vector3d extent = hi - g.lo;
  if (!(cell > 0.0) || !std::isfinite(cell) || !extent.allFinite()) return false;
  g.h = cell;
  const double max_cells = kMaxCellsPerPoint * static_cast<double>(n) + 1024.0;
  auto cells_for = [&](double h) {
    return (std::floor(extent.x() / h) + 1) * (std::floor(extent.y() / h) + 1) * (std::floor(extent.z() / h) + 1);
  };
  if (cells_for(g.h) > max_cells) g.h *= std::cbrt(cells_for(g.h) / max_cells) * 1.01;
  while (cells_for(g.h) > max_cells) g.h *= 1.1;
  g.inv_h = 1.0 / g.h;
  for (int a = 0; a < 3; ++a) g.dims[static_cast<std::size_t>(a)] = static_cast<std::int64_t>(std::floor(extent(a) / g.h)) + 1;
  const std::size_t cells = static_cast<std::size_t>(g.dims[0] * g.dims[1] * g.dims[2]);

  // Sorted by cell; within a cell in Morton order, so the layout is deterministic (the
  // graph does not depend on it: candidates are ranked by (distance, index)), and a cell's
  // queries come out in Morton order: their rows (at Morton ranks when relabelled) are then
  // written nearly in sequence.
  FreshArray<std::uint32_t> cell_of;  // of the point morton_order[s]
  cell_of.allocate(n, false);
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const auto p = points.col(static_cast<Eigen::Index>(ordered(s)));
        cell_of[s] = static_cast<std::uint32_t>(g.cell(g.axis_cell(p.x(), 0), g.axis_cell(p.y(), 1), g.axis_cell(p.z(), 2)));
      }
    });
  });
  // The points by cell, ties by Morton rank: a stable LSD radix sort of (cell, rank) by
  // 12-bit digits of the cell (two passes up to 16M cells; detail::stable_radix_pass), so
  // the result is the unique stable order for any thread count. It replaced a serial
  // counting sort (a count and a fill pass over the points, ~18 ms of one core at 1M) and
  // the prefix sums over the whole cell array.
  constexpr int kDigitBits = 12;
  constexpr std::size_t kChunk = 32768;  // the run-boundary pass below
  const std::size_t chunks = (n + kChunk - 1) / kChunk;
  int passes = 0;
  while (passes * kDigitBits < 32 && (cells - 1) >> (passes * kDigitBits) != 0) ++passes;
  // Pass p writes (a_key, a_rank) when p is even, else (cell_of, g.id): cell_of is read
  // only by the first pass, and g.id, when it holds the last ranks, is mapped in place.
  g.id.allocate(n + kLanes, false);
  FreshArray<std::uint32_t> a_key, a_rank;
  if (passes > 0) {
    a_key.allocate(n, false);
    a_rank.allocate(n, false);
  }
  const std::uint32_t* key_in = cell_of.data();
  const std::uint32_t* rank_in = nullptr;  // null: the identity (before the first pass)
  {
    detail::with_threads(threads, [&] {
      for (int pass = 0; pass < passes; ++pass) {
        std::uint32_t* key_out = pass % 2 == 0 ? a_key.data() : cell_of.data();
        std::uint32_t* rank_out = pass % 2 == 0 ? a_rank.data() : g.id.data();
        detail::stable_radix_pass<kDigitBits>(key_in, rank_in, key_out, rank_out, n, pass * kDigitBits);
        key_in = key_out;
        rank_in = rank_out;
      }
    });
  }
  // Sorted keys key_in[t] (cells ascending) and ranks rank_in[t] (the identity when no pass
  // ran: a single cell). A cell's first slot is the lower bound of its id among the keys:
  // each run boundary writes the offsets of the cells between the two keys, so every entry
  // is written exactly once, by whichever chunk holds the boundary.
  g.start.allocate(cells + 1, false);
  const std::uint32_t* keys = key_in;
  std::uint64_t occupancy = 0;  // Σ over points of how many share their cell
  {
    std::vector<std::uint64_t> chunk_occupancy(chunks, 0);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t c = r.begin(); c != r.end(); ++c) {
          for (std::size_t t = c * kChunk, end = std::min(n, t + kChunk); t < end; ++t) {
            const std::size_t from = t == 0 ? 0 : std::size_t{keys[t - 1]} + 1;
            for (std::size_t cell = from; cell <= keys[t]; ++cell) g.start[cell] = static_cast<std::uint32_t>(t);
          }
          if (std::min(n, (c + 1) * kChunk) == n) {
            for (std::size_t cell = std::size_t{keys[n - 1]} + 1; cell <= cells; ++cell) g.start[cell] = static_cast<std::uint32_t>(n);
          }
        }
      });
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t c = r.begin(); c != r.end(); ++c) {
          std::uint64_t occ = 0;
          for (std::size_t t = c * kChunk, end = std::min(n, t + kChunk); t < end; ++t) {
            occ += g.start[std::size_t{keys[t]} + 1] - g.start[keys[t]];
          }
          chunk_occupancy[c] = occ;
        }
      });
    });
    for (std::uint64_t occ : chunk_occupancy) occupancy += occ;
  }
  if (static_cast<double>(occupancy) / static_cast<double>(n) > max_mean_occupancy) return false;
  // Slot → caller index (the ranks are Morton ranks).
  {
    const std::uint32_t* ranks = rank_in;
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t t = r.begin(); t != r.end(); ++t) {
          g.id[t] = ordered(ranks != nullptr ? ranks[t] : static_cast<std::uint32_t>(t));
        }
      });
    });
  }
  g.x.allocate(n + kLanes, false);
  g.y.allocate(n + kLanes, false);
  g.z.allocate(n + kLanes, false);
  for (std::size_t s = n; s < n + kLanes; ++s) {
    g.id[s] = 0;
    g.x[s] = g.y[s] = g.z[s] = std::numeric_limits<double>::infinity();
  }
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const double* p = points.col(static_cast<Eigen::Index>(g.id[s])).data();
        g.x[s] = p[0];
        g.y[s] = p[1];
        g.z[s] = p[2];
      }
    });
  });
  // Rounding in the cell assignment can put a point up to a few ulps on the wrong side of a
  // cell face; the stopping bound is shrunk by far more than that.
  g.slack = 1e-9 * (extent.maxCoeff() + g.lo.cwiseAbs().maxCoeff() + 1e-300);

  return true;
}

}  // namespace

bool grid_knn_graph(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, std::size_t k,
                    int threads, KnnGraph& graph, const std::uint32_t* label) {
  const auto n = static_cast<std::size_t>(points.cols());
  if (n < 64 || k == 0 || morton_order.size() != n) return false;
  double radius = typical_radius(points, morton_order, k);
  Grid g;
  if (!build_cells(points, morton_order, kCellPerRadius * radius, kMaxMeanOccupancy * static_cast<double>(k), threads, g)) return false;
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      BlockScratch sc;
      query_range(g, r.begin(), r.end(), k, graph, label, sc);
    });
  });
  return true;
}


// ---- BallGrid ------------------------------------------------------------------------------

struct BallGrid::Impl {
  Grid g;
};

BallGrid::BallGrid() = default;
BallGrid::~BallGrid() = default;
BallGrid::BallGrid(BallGrid&&) noexcept = default;
BallGrid& BallGrid::operator=(BallGrid&&) noexcept = default;

bool BallGrid::build(const Eigen::Matrix3Xd& points, const std::vector<std::uint32_t>& morton_order, double cell,
                     double max_mean_occupancy, int threads) {
  impl_.reset();
  if (points.cols() == 0 || (!morton_order.empty() && morton_order.size() != static_cast<std::size_t>(points.cols()))) return false;
  auto impl = std::make_unique<Impl>();
  if (!build_cells(points, morton_order, cell, max_mean_occupancy, threads, impl->g)) return false;
  impl_ = std::move(impl);
  return true;
}

bool BallGrid::empty() const noexcept { return impl_ == nullptr; }

namespace {

// One four-lane step of the ball scans at sorted slot t of (x, y, z, id): the lanes within the
// ball (within `valid`) and, with kTested, passing the anisotropic test against the normal
// (nx, ny, nz) are appended to ids/ds through a precomputed packing of their positions, branch
// free; in_ball counts the lanes within the plain ball. Lanes past the valid ones are read
// (neighbours in memory or +inf padding) and masked off.
template <bool kTested>
__attribute__((always_inline)) inline void scan_lanes(const double* x, const double* y, const double* z,
                                                      const std::uint32_t* id, std::size_t t, std::size_t valid,
                                                      const V4d& qx, const V4d& qy, const V4d& qz, const V4d& nx,
                                                      const V4d& ny, const V4d& nz, const V4d& lim,
                                                      std::uint32_t* __restrict ids, double* __restrict ds,
                                                      std::size_t& count, std::size_t& in_ball) {
  const auto [dx, dy, dz, dt] = lane_distances(x, y, z, t, qx, qy, qz);
  const V4l in_bits = (dt <= lim) & V4l{1, 2, 4, 8};
  const std::size_t in_mask = static_cast<std::size_t>(in_bits[0] | in_bits[1] | in_bits[2] | in_bits[3]) & valid;
  std::size_t mask = in_mask;
  if constexpr (kTested) {
    // h is −n·(q−p) here (dx = p − q), bit for bit: negation is exact, h² the same. A
    // sum with h² ≥ 0 is ≥ dt after rounding, so a kept lane is within the ball.
    const V4d h = (nx * dx + ny * dy) + nz * dz;
    const V4d v = dt + h * h;
    const V4l keep_bits = (v <= lim) & V4l{1, 2, 4, 8};
    mask = static_cast<std::size_t>(keep_bits[0] | keep_bits[1] | keep_bits[2] | keep_bits[3]) & valid;
    in_ball += kPackCount[in_mask];
  }
  const std::array<std::uint32_t, 4>& pick = kPack[mask];
  for (std::size_t l = 0; l < kLanes; ++l) {
    ids[count + l] = id[t + pick[l]];
    ds[count + l] = dt[pick[l]];
  }
  count += kPackCount[mask];
}

// The scan behind ball() and ball_tested(): kTested adds the anisotropic test (normal n)
// per lane and counts the lanes within the plain ball. Inlined into each caller's clone.
template <bool kTested>
__attribute__((always_inline)) inline std::size_t scan_ball(const Grid& g, const double* q, const double* n, double r_sq,
                                                             BallGrid::Hits& hits) {
  hits.count = 0;
  if (!(r_sq >= 0.0)) return 0;
  // Every point within the ball lies in the cells of [q − reach, q + reach] per axis: the
  // cell of a coordinate is monotone in it, and reach exceeds √r_sq by far more than the
  // rounding of the distances and of the cell assignment.
  const double reach = std::sqrt(r_sq) * (1.0 + 1e-9) + 2.0 * g.slack;
  std::array<std::int64_t, 3> c0{}, c1{};
  for (int a = 0; a < 3; ++a) {
    c0[static_cast<std::size_t>(a)] = g.axis_cell(q[a] - reach, a);
    c1[static_cast<std::size_t>(a)] = g.axis_cell(q[a] + reach, a);
  }
  std::size_t count = 0, in_ball = 0;
  const V4d qx = {q[0], q[0], q[0], q[0]}, qy = {q[1], q[1], q[1], q[1]}, qz = {q[2], q[2], q[2], q[2]};
  const V4d lim = {r_sq, r_sq, r_sq, r_sq};
  V4d nx{}, ny{}, nz{};
  if constexpr (kTested) {
    nx = V4d{n[0], n[0], n[0], n[0]};
    ny = V4d{n[1], n[1], n[1], n[1]};
    nz = V4d{n[2], n[2], n[2], n[2]};
  }
  // Rows of the cell range that the ball reaches, each narrowed in x to the ball's chord:
  // about the sphere instead of the box. Distances to a row's slab are shrunk by the slack,
  // and an outer cell of the grid (which holds clamped points) is unbounded outwards, so no
  // point within the ball is skipped.
  const double r_sq_margin = r_sq * (1.0 + 1e-12);
  auto slab_gap = [&](std::int64_t c, int a) {
    const auto au = static_cast<std::size_t>(a);
    const double lo = g.lo(a) + static_cast<double>(c) * g.h, hi = lo + g.h;
    const double below = c > 0 ? lo - q[a] - g.slack : 0.0;
    const double above = c < g.dims[au] - 1 ? q[a] - hi - g.slack : 0.0;
    return std::max(0.0, std::max(below, above));
  };
  for (std::int64_t z = c0[2]; z <= c1[2]; ++z) {
    const double gz = slab_gap(z, 2);
    for (std::int64_t y = c0[1]; y <= c1[1]; ++y) {
      const double gy = slab_gap(y, 1);
      const double room = r_sq_margin - (gy * gy + gz * gz);
      if (room < 0.0) continue;
      const double chord = std::sqrt(room) * (1.0 + 1e-9) + 2.0 * g.slack;
      const std::int64_t x0 = std::max(c0[0], g.axis_cell(q[0] - chord, 0));
      const std::int64_t x1 = std::min(c1[0], g.axis_cell(q[0] + chord, 0));
      const std::uint32_t b = g.start[g.cell(x0, y, z)], e = g.start[g.cell(x1, y, z) + 1];
      if (b == e) continue;
      if (hits.ids.size() < count + (e - b) + kLanes) {
        hits.ids.resize(2 * (count + (e - b) + kLanes) + 64);
        hits.d_sq.resize(hits.ids.size());
      }
      std::uint32_t* __restrict ids = hits.ids.data();
      double* __restrict ds = hits.d_sq.data();
      // Four lanes at a time (scan_lanes); lanes past the run are masked off.
      for (std::uint32_t t = b; t < e; t += kLanes) {
        const std::uint32_t left = e - t;
        const std::size_t valid = left >= kLanes ? 15u : (1u << left) - 1u;
        scan_lanes<kTested>(g.x.data(), g.y.data(), g.z.data(), g.id.data(), t, valid, qx, qy, qz, nx, ny, nz, lim, ids, ds,
                            count, in_ball);
      }
    }
  }
  hits.count = count;
  return kTested ? in_ball : count;
}

// The ball's cell range per axis (see scan_ball).
inline void ball_cells(const Grid& g, const double* q, double r_sq, std::array<std::int64_t, 3>& c0,
                       std::array<std::int64_t, 3>& c1) {
  const double reach = std::sqrt(r_sq) * (1.0 + 1e-9) + 2.0 * g.slack;
  for (int a = 0; a < 3; ++a) {
    c0[static_cast<std::size_t>(a)] = g.axis_cell(q[a] - reach, a);
    c1[static_cast<std::size_t>(a)] = g.axis_cell(q[a] + reach, a);
  }
}

// Copies the points of the cells [lo, hi] into the block, padded to whole lane groups.
inline void fill_block(const Grid& g, BallGrid::Block& bl) {
  bl.count = 0;
  std::size_t need = 0;
  for (std::int64_t z = bl.lo[2]; z <= bl.hi[2]; ++z) {
    for (std::int64_t y = bl.lo[1]; y <= bl.hi[1]; ++y) {
      need += g.start[g.cell(bl.hi[0], y, z) + 1] - g.start[g.cell(bl.lo[0], y, z)];
    }
  }
  if (bl.x.size() < need + kLanes) {
    const std::size_t size = 2 * (need + kLanes);
    bl.x.resize(size);
    bl.y.resize(size);
    bl.z.resize(size);
    bl.id.resize(size);
  }
  std::size_t at = 0;
  for (std::int64_t z = bl.lo[2]; z <= bl.hi[2]; ++z) {
    for (std::int64_t y = bl.lo[1]; y <= bl.hi[1]; ++y) {
      const std::uint32_t b = g.start[g.cell(bl.lo[0], y, z)], e = g.start[g.cell(bl.hi[0], y, z) + 1];
      std::copy(g.x.data() + b, g.x.data() + e, bl.x.data() + at);
      std::copy(g.y.data() + b, g.y.data() + e, bl.y.data() + at);
      std::copy(g.z.data() + b, g.z.data() + e, bl.z.data() + at);
      std::copy(g.id.data() + b, g.id.data() + e, bl.id.data() + at);
      at += e - b;
    }
  }
  for (std::size_t i = at; i < at + kLanes; ++i) {
    bl.x[i] = bl.y[i] = bl.z[i] = std::numeric_limits<double>::infinity();
    bl.id[i] = 0;
  }
  bl.count = at;
}

// The fused test of scan_ball over a block's whole array (a superset of the ball's cells).
template <bool kTested>
__attribute__((always_inline)) inline std::size_t scan_block(const BallGrid::Block& bl, const double* q, const double* n,
                                                              double r_sq, BallGrid::Hits& hits) {
  if (hits.ids.size() < bl.count + kLanes) {
    hits.ids.resize(bl.count + kLanes + 64);
    hits.d_sq.resize(hits.ids.size());
  }
  std::uint32_t* __restrict ids = hits.ids.data();
  double* __restrict ds = hits.d_sq.data();
  std::size_t count = 0, in_ball = 0;
  const V4d qx = {q[0], q[0], q[0], q[0]}, qy = {q[1], q[1], q[1], q[1]}, qz = {q[2], q[2], q[2], q[2]};
  const V4d lim = {r_sq, r_sq, r_sq, r_sq};
  V4d nx{}, ny{}, nz{};
  if constexpr (kTested) {
    nx = V4d{n[0], n[0], n[0], n[0]};
    ny = V4d{n[1], n[1], n[1], n[1]};
    nz = V4d{n[2], n[2], n[2], n[2]};
  }
  // Padding lanes are +inf: never within the ball, so no mask for the tail.
  for (std::size_t t = 0; t < bl.count; t += kLanes) {
    scan_lanes<kTested>(bl.x.data(), bl.y.data(), bl.z.data(), bl.id.data(), t, 15u, qx, qy, qz, nx, ny, nz, lim, ids, ds,
                        count, in_ball);
  }
  hits.count = count;
  return kTested ? in_ball : count;
}

}  // namespace

TESSERA_KNN_CLONES
std::size_t BallGrid::ball_tested(const double* q, const double* normal, double r_sq, Hits& hits, Block& block) const {
  hits.count = 0;
  if (impl_ == nullptr || !(r_sq >= 0.0)) return 0;
  const Grid& g = impl_->g;
  std::array<std::int64_t, 3> c0{}, c1{};
  ball_cells(g, q, r_sq, c0, c1);
  // A ball over many rows (a sample with a far larger spacing than its neighbours') is
  // searched row by row: its box would hold far more points than its sphere.
  if ((c1[1] - c0[1] + 1) * (c1[2] - c0[2] + 1) > kMaxBlockRows) {
    return normal != nullptr ? scan_ball<true>(g, q, normal, r_sq, hits) : scan_ball<false>(g, q, nullptr, r_sq, hits);
  }
  bool held = true;
  for (std::size_t a = 0; a < 3; ++a) held = held && block.lo[a] <= c0[a] && c1[a] <= block.hi[a];
  if (!held) {
    for (std::size_t a = 0; a < 3; ++a) {
      block.lo[a] = std::max<std::int64_t>(0, c0[a] - block.margin);
      block.hi[a] = std::min<std::int64_t>(g.dims[a] - 1, c1[a] + block.margin);
    }
    fill_block(g, block);
  }
  return normal != nullptr ? scan_block<true>(block, q, normal, r_sq, hits) : scan_block<false>(block, q, nullptr, r_sq, hits);
}

TESSERA_KNN_CLONES
void BallGrid::ball(const double* q, double r_sq, Hits& hits) const {
  hits.count = 0;
  if (impl_ == nullptr) return;
  scan_ball<false>(impl_->g, q, nullptr, r_sq, hits);
}

TESSERA_KNN_CLONES
std::size_t BallGrid::ball_tested(const double* q, const double* normal, double r_sq, Hits& hits) const {
  hits.count = 0;
  if (impl_ == nullptr) return 0;
  return normal != nullptr ? scan_ball<true>(impl_->g, q, normal, r_sq, hits) : scan_ball<false>(impl_->g, q, nullptr, r_sq, hits);
}

}  // namespace tessera::detail
