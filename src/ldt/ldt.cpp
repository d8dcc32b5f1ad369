// Localized Delaunay Triangulation: the per-point stages (dissertation ch. 4) in parallel,
// then the serial reconciliation in repair.cpp.

#include "tessera/ldt/ldt.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/parallel.hpp"
#include "ldt/candidate_sort.hpp"
#include "ldt/local_delaunay.hpp"
#include "ldt/order.hpp"
#include "ldt/repair.hpp"
#include "ldt/scale_space.hpp"
#include "ldt/small_sort.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera {

std::string_view to_string(PointStatus status) {
  switch (status) {
    case PointStatus::kInterior: return "interior";
    case PointStatus::kBoundary: return "boundary";
    case PointStatus::kIsolated: return "isolated";
    case PointStatus::kDuplicate: return "duplicate";
    case PointStatus::kDegenerate: return "degenerate";
  }
  return "unknown";
}

std::string_view to_string(LdtMetric metric) {
  return metric == LdtMetric::kEuclidean ? "euclidean" : "anisotropic";
}

std::string_view to_string(SpacingRule rule) { return rule == SpacingRule::kNearest ? "nearest" : "median"; }

namespace {

using Clock = std::chrono::steady_clock;

constexpr std::uint8_t kFlagDuplicate = 1;
constexpr std::uint8_t kFlagDegenerate = 2;
constexpr std::uint8_t kFlagOpen = 4;

template <class F>
void parallel_points(std::size_t n, F&& body) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 512),
                    [&](const tbb::blocked_range<std::size_t>& r) { body(r.begin(), r.end()); });
}

class StageClock {
 public:
  StageClock(const ProgressCallback& cb, LdtResult& result) : cb_(cb), result_(result) {}
  void begin(const char* name) {
    name_ = name;
    start_ = Clock::now();
    report(cb_, name_, 0.0);
  }
  void end() {
    report(cb_, name_, 1.0);
    result_.stage_seconds.emplace_back(name_, std::chrono::duration<double>(Clock::now() - start_).count());
  }

 private:
  const ProgressCallback& cb_;
  LdtResult& result_;
  std::string name_;
  Clock::time_point start_;
};

void check_options(const LdtOptions& o) {
  auto bad = [](const std::string& what) { throw Error(ErrorCode::kInvalidArgument, "reconstruct_ldt: " + what); };
  if (o.multiplier != 0.0 && !(o.multiplier > 1.0 && o.multiplier <= 10.0)) {
    bad("multiplier must be 0 (default) or in (1, 10], got " + std::to_string(o.multiplier));
  }
  if (o.spacing_neighbors < 1 || o.spacing_neighbors > 64) bad("spacing_neighbors must be in [1, 64]");
  if (o.knn < 2 || o.knn > 256) bad("knn must be in [2, 256]");
  if (o.max_candidates < 2 || o.max_candidates > 1024) bad("max_candidates must be in [2, 1024]");
  if (!(o.duplicate_tolerance >= 0.0 && o.duplicate_tolerance < 0.5)) bad("duplicate_tolerance must be in [0, 0.5)");
  if (o.max_hole_edges < 3 || o.max_hole_edges > 1000) bad("max_hole_edges must be in [3, 1000]");
  if (o.threads < 0) bad("threads must be ≥ 0");
  if (o.smoothing_iterations < 0 || o.smoothing_iterations > 100) bad("smoothing_iterations must be in [0, 100]");
  if (o.smoothing_neighbors < 3 || o.smoothing_neighbors > 256) bad("smoothing_neighbors must be in [3, 256]");
}

/// Squared distance from sample p to its neighbour q, evaluated as the kNN search does (the
/// rows are read without their stored distances, which a graph need not keep).
inline double row_dist_sq(const Eigen::Matrix3Xd& P, std::size_t p, std::uint32_t q) {
  return knn_dist_sq(P.col(static_cast<Eigen::Index>(p)).data(), P.col(q).data());
}

/// In a stored fan (its Delaunay neighbours, counter-clockwise), marks a neighbour that spans
/// no triangle with the next one (ids are below 2^31, reconstruct_ldt refuses larger clouds).
constexpr std::uint32_t kNoTriangle = 1u << 31;

/// Squared radius, in squared spacings L_p², of the near candidates the fan is first built
/// from (steps 3–5); measured on blue-noise and uniform tori and the bunny.
constexpr double kNearFanSpacings = 3.0;

/// Deterministic tangent frame of a unit normal.
inline void tangent_frame(const Eigen::Vector3d& n, Eigen::Vector3d& u, Eigen::Vector3d& v) {
  u = n.unitOrthogonal();
  v = n.cross(u);
}


/// Row length of the kNN graph steps 1–2 build for themselves (without a reused one): the
/// normals' k, enough for the spacing's s nearest distinct samples; longer rows come from the
/// kd-tree where needed (ldt.knn).
constexpr std::size_t kShortRow = 15;
/// Cell edge of the candidate-ball grid, in typical ball radii m·L_p: a ball then overlaps
/// three or four cells per axis, the box of cells a query scans (BallGrid::Block) is small
/// and still shared by the next few queries (0.7 measured faster than 0.5 and 1.0).
constexpr double kBallCellPerRadius = 0.7;
/// Points sharing a cell, on average, beyond which the grid is declined (far outliers
/// stretched the box) and the balls are searched with the kd-tree.
constexpr double kBallMaxOccupancy = 256.0;

/// Neighbour rows handed to the core, in the core's (spatially sorted) ids.
struct SortedRows {
  const KnnGraph* graph = nullptr;  ///< up to the first `k` entries of each row are read (step 1)
  std::size_t k = 0;
  const KnnIndex* index = nullptr;  ///< for K-rows and radius queries; its ids are mapped through `rank`
  const std::vector<std::uint32_t>* rank = nullptr;  ///< caller id → sorted id (null: identity)
  /// sorted id → caller id (null: identity). Duplicates keep the caller's lowest index, as a
  /// user expects (the first occurrence in the file is the one kept).
  const std::vector<std::uint32_t>* caller = nullptr;
  /// When set, the graph behind `graph` is freed as soon as step 1 is done (it is the
  /// largest block of memory, and nothing after step 1 reads it).
  KnnGraph* release = nullptr;
  /// When set, the index behind `index` is freed once the candidates are built (steps 1–2
  /// are its only readers), and the normals are moved out of *take_normals (the very matrix
  /// cloud.normals is) instead of copied: the pipeline's later stages then hold neither.
  std::optional<KnnIndex>* release_index = nullptr;
  Eigen::Matrix3Xd* take_normals = nullptr;
};

/// The whole reconstruction on a cloud whose ids are already in spatial order (so that the
/// neighbours of consecutive points are close in memory: at 1M shuffled points every
/// neighbour access was a cache miss, ~2× the time of the sorted run).
LdtResult reconstruct_sorted(const PointCloud& cloud, const LdtOptions& options, const SortedRows& reuse) {
  const std::size_t n = cloud.size();
  LdtResult result;
  StageClock clock(options.progress, result);
  Eigen::Matrix3Xd smoothed;
  if (options.smoothing_iterations > 0) {
    clock.begin("ldt.smooth");
    smoothed = detail::smooth_positions(cloud.positions, options);
    clock.end();
  }
  const Eigen::Matrix3Xd& P = options.smoothing_iterations > 0 ? smoothed : cloud.positions;
  Eigen::Matrix3Xd N = reuse.take_normals != nullptr ? std::move(*reuse.take_normals) : cloud.normals;
  for (Eigen::Index i = 0; i < N.cols(); ++i) {
    const double len = N.col(i).norm();
    N.col(i) = len > 0.0 ? Eigen::Vector3d(N.col(i) / len) : Eigen::Vector3d::UnitZ();
  }
  const bool anisotropic = options.metric == LdtMetric::kAnisotropic;
  const double m = options.multiplier > 0.0 ? options.multiplier : 2.5;
  const double m_sq = m * m;

  result.multiplier = m;
  const double diag = (P.rowwise().maxCoeff() - P.rowwise().minCoeff()).norm();
  const double abs_eps_sq = (1e-12 * diag) * (1e-12 * diag);

  // From 256k points on: larger blocks, rows in mappings of their own, and free heap pages
  // handed back between the stages from kReleaseMinBytesLarge free (repair.hpp).
  const bool large = n >= (std::size_t{1} << 18);
  const std::size_t release_min = large ? detail::kReleaseMinBytesLarge : detail::kReleaseMinBytes;
  std::vector<std::uint8_t> flags(n, 0);
  std::vector<std::uint32_t> rep(n);
  std::vector<double> spacing_sq(n, 0.0);
  const std::size_t maxc = options.max_candidates;
  std::vector<std::uint32_t> cand_count(n, 0);
  std::vector<std::uint8_t> truncated(n, 0);
  detail::CandidateGraph graph;
  // Fans: per block of points, p's neighbours at fan_ref[p] in its block's list.
  std::vector<std::vector<std::uint32_t>> block_fans;
  // Where p's fan triangles are in its block's list, and how many (one load for both: the
  // consistency rule looks up two or three other samples' fans per triangle).
  struct FanRef {
    std::uint32_t local = 0, count = 0;
  };
  // fan_ref and conflict are used from step 3 on: calloc maps large blocks as untouched zero
  // pages, which become resident only when written (12 bytes per point less under steps 1–2).
  auto free_block = [](void* block) { std::free(block); };
  std::unique_ptr<FanRef[], decltype(free_block)> fan_ref(static_cast<FanRef*>(std::calloc(n, sizeof(FanRef))), free_block);
  detail::CandidateTriangles tris;
  std::unique_ptr<std::uint32_t[], decltype(free_block)> conflict(static_cast<std::uint32_t*>(std::calloc(n, sizeof(std::uint32_t))),
                                                                  free_block);
  if (!fan_ref || !conflict) throw std::bad_alloc();

  detail::with_threads(options.threads, [&] {
    // ---- step 1: neighbours, duplicates, spacing L_p --------------------------------------
    // Steps 1–2 follow the first K = min(knn, n − 1) neighbours of each sample (the rules in
    // ldt.hpp), without a stored K-row per sample (K = 32 ids were the pipeline's largest
    // block of memory): step 1 reads a short row (the normals' k = 15 in the pipeline) and
    // fetches the K-row from the kd-tree only for a sample that the short row does not settle
    // (more duplicates than it holds); step 2 searches each candidate ball on a grid. The
    // sets are those a stored K-row gives.
    clock.begin("ldt.knn");
    const std::size_t K = std::min(options.knn, n - 1);
    std::optional<KnnIndex> own_index;
    KnnGraph own_graph;
    const bool reuse_rows = reuse.graph != nullptr && options.smoothing_iterations == 0;
    if (!reuse_rows) {
      own_index.emplace(P);
      const std::size_t short_k = std::min(K, std::max<std::size_t>(kShortRow, options.spacing_neighbors));
      own_graph = knn_graph(*own_index, {.k = short_k, .threads = options.threads, .distances = false});
    }
    const KnnGraph& knn = reuse_rows ? *reuse.graph : own_graph;
    const KnnIndex& tree = reuse_rows ? *reuse.index : *own_index;
    const std::size_t stride = knn.k;  // rows of a reused graph may be longer than they are read
    const std::size_t k = std::min(reuse_rows ? reuse.k : knn.k, K);  // entries of a stored row read
    auto radius_query = [&](const Eigen::Vector3d& q, double r, std::vector<std::uint32_t>& idx, std::vector<double>& d2) {
      tree.radius(q, r, idx, d2);
      if (reuse_rows && reuse.rank != nullptr) {
        for (auto& i : idx) i = (*reuse.rank)[i];
      }
    };
    // The K nearest other samples of p, as a stored K-row lists them (ties by the index the
    // graph was built on: the caller's for a reused one).
    auto full_row = [&](std::size_t p, std::vector<std::uint32_t>& row, std::vector<std::uint32_t>& idx,
                        std::vector<double>& d2) {
      tree.knn(P.col(static_cast<Eigen::Index>(p)), K + 1, idx, d2);
      row.clear();
      for (std::uint32_t i : idx) {
        const std::uint32_t q = reuse_rows && reuse.rank != nullptr ? (*reuse.rank)[i] : i;
        if (q != p && row.size() < K) row.push_back(q);
      }
      return row.data();
    };
    auto caller_id = [&](std::uint32_t q) { return reuse.caller != nullptr ? (*reuse.caller)[q] : q; };
    const std::size_t s_rank = std::min<std::size_t>((options.spacing_neighbors + 1) / 2, K) - 1;
    const std::size_t robust_at = std::min(options.spacing_neighbors, K) / 2;
    parallel_points(n, [&](std::size_t lo, std::size_t hi) {
      std::vector<std::uint32_t> long_row, idx;
      std::vector<double> d2;
      for (std::size_t p = lo; p < hi; ++p) {
        const std::uint32_t* row = &knn.indices[p * stride];
        std::size_t len = k;
        for (bool settled = false; !settled;) {
          if (robust_at >= len) {  // only a short row: the K-row holds that rank
            row = full_row(p, long_row, idx, d2);
            len = K;
          }
          const double robust_sq = row_dist_sq(P, p, row[robust_at]);
          const double tol_sq = std::max(options.duplicate_tolerance * options.duplicate_tolerance * robust_sq, abs_eps_sq);
          auto r = static_cast<std::uint32_t>(p);
          std::size_t j = 0;
          for (; j < len && row_dist_sq(P, p, row[j]) <= tol_sq; ++j) {
            if (caller_id(row[j]) < caller_id(r)) r = row[j];
          }
          settled = j < len || len == K;  // else the K-row may hold more duplicates
          if (settled) rep[p] = r;
          else len = 0;  // refetch the K-row above
        }
        if (rep[p] != p) flags[p] |= kFlagDuplicate;
      }
    });
    parallel_points(n, [&](std::size_t lo, std::size_t hi) {
      std::vector<double> vals;
      std::vector<std::uint32_t> long_row, idx;
      std::vector<double> d2;
      for (std::size_t p = lo; p < hi; ++p) {
        if (flags[p] & kFlagDuplicate) continue;
        const Eigen::Vector3d pp = P.col(static_cast<Eigen::Index>(p));
        const Eigen::Vector3d np = N.col(static_cast<Eigen::Index>(p));
        // kMedian looks at the s nearest distinct samples only (the rule in ldt.hpp), so the
        // spacing does not depend on how many neighbours were fetched.
        const std::size_t wanted = options.spacing == SpacingRule::kMedian ? options.spacing_neighbors : K;
        const std::uint32_t* row = &knn.indices[p * stride];
        std::size_t len = k;
        for (;;) {
          vals.clear();
          for (std::size_t j = 0; j < len && vals.size() < wanted; ++j) {
            const std::uint32_t q = row[j];
            if (flags[q] & kFlagDuplicate || rep[q] == rep[p]) continue;
            double v = row_dist_sq(P, p, q);
            if (anisotropic) {
              const double h = np.dot(P.col(q) - pp);
              v += h * h;
            }
            vals.push_back(v);
          }
          if (len == K) break;
          // The short row settles it when it holds the s distinct samples (kMedian), or when
          // the rest of the K-row, all at least as far as its last entry, cannot go below
          // the minimum (kNearest: Q_p(q) ≥ ‖q−p‖²).
          if (options.spacing == SpacingRule::kMedian ? vals.size() == wanted
                                                      : !vals.empty() && *std::min_element(vals.begin(), vals.end()) <=
                                                                             row_dist_sq(P, p, row[len - 1])) {
            break;
          }
          row = full_row(p, long_row, idx, d2);
          len = K;
        }
        if (vals.empty()) {
          flags[p] |= kFlagDegenerate;
          continue;
        }
        if (options.spacing == SpacingRule::kNearest) {
          spacing_sq[p] = *std::min_element(vals.begin(), vals.end());
        } else {
          const std::size_t r = std::min(s_rank, vals.size() - 1);
          std::nth_element(vals.begin(), vals.begin() + static_cast<std::ptrdiff_t>(r), vals.end());
          spacing_sq[p] = vals[r];
        }
      }
    });
    clock.end();

    // ---- step 2: candidates P_p (§6.7), then symmetric ------------------------------------
    // Rows are written compactly per block of points (a dense n × max_candidates table was
    // 128 bytes per point, most of it zeros), then joined in block order: the layout does
    // not depend on the schedule.
    clock.begin("ldt.candidates");
    // Nothing after step 1 reads the kNN rows: free the largest block of memory now.
    own_graph = KnnGraph{};
    if (reuse.release != nullptr) *reuse.release = KnnGraph{};
    // The candidate test of q for p (§6.7): Q_p(q) = ‖q−p‖² + (n_p·(q−p))² ≤ m²·L_p², and
    // eq. 6.23 when asked; d_sq = ‖q−p‖² as row_dist_sq(P, p, q) gives it. One function for
    // building P_p and for the symmetrisation's "p ∈ P_q?", so both decide bit for bit alike.
    auto passes = [&](std::size_t p, std::uint32_t q, double d_sq) {
      const double lp_sq = spacing_sq[p];
      const double limit = m_sq * lp_sq;
      const Eigen::Vector3d pp = P.col(static_cast<Eigen::Index>(p));
      const Eigen::Vector3d np = N.col(static_cast<Eigen::Index>(p));
      double v = d_sq;
      const Eigen::Vector3d dq = P.col(q) - pp;
      if (anisotropic) {
        const double h = np.dot(dq);
        v += h * h;
      }
      if (v > limit) return false;
      if (anisotropic && options.normal_angle_pruning) {
        // Eq. 6.23 with θ the angle between the normals.
        const double c = std::clamp(np.dot(N.col(q)), -1.0, 1.0);
        const double sn = std::sqrt(std::max(0.0, 1.0 - c * c));
        const double lq_sq = spacing_sq[q];
        const double lp = std::sqrt(lp_sq), lq = std::sqrt(lq_sq);
        const double bound = lq_sq + lq_sq * sn * sn + 1.5 * lp_sq + 2.0 * lp * lq * (sn + c);
        if (v > bound) return false;
      }
      return true;
    };
    // The balls are searched on a grid whose cell edge is a fraction of the typical ball
    // radius m·L_p (median over a fixed sample of the samples); points too unevenly spread
    // for one grid take the kd-tree's radius query instead (same sets, slower).
    // Eq. 6.23 needs q's normal and spacing: applied after the fused scan (below).
    const bool prune = anisotropic && options.normal_angle_pruning;
    detail::BallGrid ball_grid;
    {
      std::vector<double> sample;
      const std::size_t picks = std::min<std::size_t>(n, 1024);
      for (std::size_t t = 0; t < picks; ++t) {
        const std::size_t p = t * n / picks;
        if (!(flags[p] & (kFlagDuplicate | kFlagDegenerate))) sample.push_back(spacing_sq[p]);
      }
      if (!sample.empty()) {
        std::nth_element(sample.begin(), sample.begin() + static_cast<std::ptrdiff_t>(sample.size() / 2), sample.end());
        const double cell = kBallCellPerRadius * std::sqrt(m_sq * sample[sample.size() / 2]);
        ball_grid.build(P, {}, cell, kBallMaxOccupancy, options.threads);
      }
    }
    // exact_row[p]: P_p is every sample that passes p's test (no cap hit, no radius query,
    // whose ball boundary rounds its own way), so "p ∈ P_q?" is passes(q, p) without a search.
    std::vector<std::uint8_t> exact_row(n, 0);
    // Blocks of 4,096 points; of 1,024 below 256k points, so that small clouds still make
    // enough blocks to keep every thread busy (the bunny made nine). The output does not
    // depend on the block size: rows, fans and triangles are per point, joined in point order.
    const unsigned block_shift = large ? 12 : 10;
    const std::size_t block_size = std::size_t{1} << block_shift;
    const std::size_t blocks = (n + block_size - 1) >> block_shift;
    // Each block's rows in a mapping of its own, unmapped as soon as the symmetric graph holds
    // them: freed heap blocks of this size stayed resident, so the rows (~85 MB at 1M) and the
    // graph (~100 MB) were alive in full together, the stage's peak.
    // (In the heap below 256k points, as the block size: there the mappings cost more than
    // they save.)
    // Rows in 16 bits, as the graph's (candidate_graph.hpp: q − p, or an escape whose id is in
    // the block's row_far list; row p's escaped ids start at row_far_at[p] there): half the
    // bytes at the stage's peak, where the rows and the ball grid are alive together.
    std::vector<detail::MappedArray<std::int16_t>> block_rows;
    block_rows.reserve(blocks);
    for (std::size_t blk = 0; blk < blocks; ++blk) block_rows.emplace_back(large);
    std::vector<std::vector<std::uint32_t>> row_far(blocks);
    std::vector<std::uint32_t> row_far_at(n, 0);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      std::vector<std::uint32_t> ridx;
      std::vector<double> rd;
      detail::BallGrid::Hits hits;
      detail::BallGrid::Block ball_block;
      // A sample of the ball with its squared distance and the index ties are ranked by.
      struct Near {
        double d_sq;
        std::uint32_t key, q;
      };
      auto nearer = [](const Near& a, const Near& b) { return a.d_sq < b.d_sq || (a.d_sq == b.d_sq && a.key < b.key); };
      std::vector<Near> near;
      std::vector<std::uint32_t> passing;
      std::vector<std::uint32_t> out(maxc), sort_tmp(std::min(maxc, detail::kRankSortMax));
      auto& rows_out = block_rows[blk];
      auto& far = row_far[blk];
      auto append_row = [&](std::size_t p, const std::uint32_t* ids, std::uint32_t count) {
        std::int16_t* dst = rows_out.tail(count);
        for (std::uint32_t j = 0; j < count; ++j) dst[j] = detail::Row16::encode(static_cast<std::uint32_t>(p), ids[j], far);
        rows_out.commit(count);
      };
      // About what it will hold (~20 candidates per sample on clean samples), so that it
      // rarely moves: growing by copies from a small start was a tenth of the stage.
      rows_out.reserve((std::min(n, (blk + 1) * block_size) - blk * block_size) * std::min<std::size_t>(maxc, 24));
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) {
        row_far_at[p] = static_cast<std::uint32_t>(far.size());
        if (flags[p] & (kFlagDuplicate | kFlagDegenerate)) continue;
        const Eigen::Vector3d pp = P.col(static_cast<Eigen::Index>(p));
        const double limit = m_sq * spacing_sq[p];
        // The radius query's own ball (KnnIndex::radius squares the radius it is given).
        const double radius = std::sqrt(limit), radius_sq = radius * radius;
        const double reach_sq = std::max(limit, radius_sq);
        if (!ball_grid.empty()) {
          // The usual case in one scan: the ball ‖q−p‖² ≤ m²·L_p² with the Q test applied
          // lane by lane (Q_p(q) ≤ m²·L_p², the very arithmetic of passes()), and how many
          // samples the ball holds. Fewer than K others (or K = n − 1) and at most
          // max_candidates passing: P_p is every usable sample that passes (below).
          const std::size_t in_ball = ball_grid.ball_tested(pp.data(), anisotropic ? N.col(static_cast<Eigen::Index>(p)).data() : nullptr, limit, hits, ball_block) - 1;  // p itself is in
          if (in_ball < K || K == n - 1) {
            if (passing.size() < hits.count) passing.resize(2 * hits.count);
            std::uint32_t* const row = passing.data();
            std::uint32_t count = 0;
            for (std::size_t i = 0; i < hits.count; ++i) {
              const std::uint32_t q = hits.ids[i];
              row[count] = q;
              const bool ok = q != p && !(flags[q] & (kFlagDuplicate | kFlagDegenerate));
              count += (ok && (!prune || passes(p, q, hits.d_sq[i]))) ? 1 : 0;
            }
            if (count <= maxc) {
              exact_row[p] = 1;
              cand_count[p] = count;
              detail::sort_candidate_row(row, count, sort_tmp.data());
              append_row(p, row, count);
              continue;
            }
          }
        }
        const std::uint32_t* hit_id;
        const double* hit_d;
        std::size_t hit_count;
        if (!ball_grid.empty()) {
          ball_grid.ball_tested(pp.data(), nullptr, reach_sq, hits, ball_block);  // the plain ball, from the box above
          hit_id = hits.ids.data();
          hit_d = hits.d_sq.data();
          hit_count = hits.count;
        } else {
          radius_query(pp, std::sqrt(reach_sq) * (1.0 + 1e-12), ridx, rd);  // a superset: tested below
          hit_id = ridx.data();
          hit_d = rd.data();
          hit_count = ridx.size();
        }
        auto usable = [&](std::uint32_t q) { return q != p && !(flags[q] & (kFlagDuplicate | kFlagDegenerate)); };
        auto key = [&](std::uint32_t q) { return reuse_rows ? caller_id(q) : q; };
        // One pass: how many other samples lie within ‖q−p‖² ≤ m²·L_p², and those that pass.
        // That is P_p unless the K-row ends inside the ball or the cap is hit (rare; below).
        std::size_t in_ball = 0;
        if (passing.size() < hit_count) passing.resize(2 * hit_count);
        std::uint32_t count = 0;
        for (std::size_t i = 0; i < hit_count; ++i) {
          const std::uint32_t q = hit_id[i];
          const bool in = q != p && hit_d[i] <= limit;
          in_ball += in ? 1 : 0;
          passing[count] = q;
          count += (in && usable(q) && passes(p, q, hit_d[i])) ? 1 : 0;
        }
        if ((in_ball < K || K == n - 1) && count <= maxc) {
          // The K-row reaches beyond the Euclidean bound (or holds every sample), and
          // Q_p ≥ ‖q−p‖²: P_p is every sample of the ball that passes.
          exact_row[p] = 1;
          cand_count[p] = count;
          detail::sort_candidate_row(passing.data(), count, sort_tmp.data());
          append_row(p, passing.data(), count);
          continue;
        }
        near.clear();
        // Keeps the `keep` nearest of `near` (by `nearer`, a strict total order, so the set
        // kept is that of a sort followed by a cut; the row is sorted by id below anyway).
        auto keep_nearest = [&](std::size_t keep) {
          if (near.size() <= keep) return false;
          std::nth_element(near.begin(), near.begin() + static_cast<std::ptrdiff_t>(keep), near.end(), nearer);
          near.resize(keep);
          return true;
        };
        // The whole ball, as the radius query sees it (‖q−p‖² < radius², nanoflann's rule),
        // cut to the nearest max_candidates.
        auto whole_ball = [&] {
          near.clear();
          for (std::size_t i = 0; i < hit_count; ++i) {
            const std::uint32_t q = hit_id[i];
            if (hit_d[i] < radius_sq && usable(q) && passes(p, q, hit_d[i])) near.push_back({hit_d[i], key(q), q});
          }
          if (keep_nearest(maxc)) truncated[p] = 1;
        };
        if (in_ball < K || K == n - 1) {
          // The whole ball as above, but more pass than max_candidates: the nearest are kept.
          for (std::size_t i = 0; i < hit_count; ++i) {
            const std::uint32_t q = hit_id[i];
            if (hit_d[i] <= limit && usable(q) && passes(p, q, hit_d[i])) near.push_back({hit_d[i], key(q), q});
          }
          keep_nearest(maxc);
          truncated[p] = 1;
        } else if (options.complete_candidates && count < maxc) {
          // The K-row ends inside the ball, but fewer than max_candidates of the whole ball
          // pass, so fewer of its K nearest do: the whole ball completes P_p (as below).
          whole_ball();
        } else {
          // The K-row ends inside the ball: it is the ball's K nearest.
          for (std::size_t i = 0; i < hit_count; ++i) {
            if (hit_id[i] != p && hit_d[i] <= limit) near.push_back({hit_d[i], key(hit_id[i]), hit_id[i]});
          }
          keep_nearest(K);
          std::size_t kept = 0;
          for (const Near& c : near) {
            if (usable(c.q) && passes(p, c.q, c.d_sq)) near[kept++] = c;
          }
          near.resize(kept);
          if (kept >= maxc) {
            // Full already: the ball's further samples would only be cut off again.
            keep_nearest(maxc);
            truncated[p] = 1;
          } else if (!options.complete_candidates) {
            truncated[p] = 1;
          } else {
            whole_ball();
          }
        }
        count = static_cast<std::uint32_t>(near.size());
        for (std::uint32_t i = 0; i < count; ++i) out[i] = near[i].q;
        cand_count[p] = count;
        detail::sort_candidate_row(out.data(), count, sort_tmp.data());
        append_row(p, out.data(), count);
      }
      rows_out.release_unused();  // the reservation's pages that the rows did not fill
    });
    ball_grid = detail::BallGrid{};  // ~60 bytes per point, not read after this
    if (reuse.release_index != nullptr) reuse.release_index->reset();
    // The one-sided rows stay in their blocks' lists, addressed by global CSR offsets as if
    // joined (row q is at row_of(q)); the symmetric graph is then written once, each row at
    // its final place. (Joining first and widening the joined array in place took three
    // serial passes over it.)
    // row_at[p]: where row p starts in its block's list, summed per block in parallel.
    std::vector<std::uint32_t> row_at(n);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      std::uint32_t at = 0;
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) {
        row_at[p] = at;
        at += cand_count[p];
      }
    });
    auto row_of = [&](std::size_t q) { return block_rows[q >> block_shift].data() + row_at[q]; };
    // Row q's escaped ids and how many: up to the next row's start in its block's list.
    auto far_of = [&](std::size_t q) {
      const std::vector<std::uint32_t>& list = row_far[q >> block_shift];
      const bool last = q + 1 == n || ((q + 1) & (block_size - 1)) == 0;
      const std::size_t end = last ? list.size() : row_far_at[q + 1];
      return std::pair<const std::uint32_t*, std::size_t>(list.data() + row_far_at[q], end - row_far_at[q]);
    };
    // Symmetrise: q ∈ P_p ⇒ p ∈ P_q. Most pairs are mutual already (~3/4 at 1M, uniform
    // torus); the one-sided ones are collected per block of points and routed, in block order, to the block of the row
    // they widen, so each row's additions arrive in ascending order whatever the schedule.
    // "p ∈ P_q?" is decided by q's own test where q's row is exact (arithmetic on data
    // already near in memory), else by a search of q's row.
    std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> one_sided(blocks);  // (q, p): q needs p
    struct Span {
      std::uint32_t block, begin, end;  // one_sided[source][begin, end) all widen rows of `block`
    };
    std::vector<std::vector<Span>> spans_of(blocks);  // by source block
    // The check reads raw arrays and inlines passes() without eq. 6.23 (the same arithmetic,
    // so the same decisions): through the lambdas' captured references every entry reloaded
    // a dozen pointers, which was most of the check's time.
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      auto& list = one_sided[blk];
      const double* pos = P.data();
      const double* nor = anisotropic ? N.data() : nullptr;
      const double* lq_sq = spacing_sq.data();
      const std::uint8_t* exact = exact_row.data();
      const std::uint32_t* count = cand_count.data();
      const std::size_t lo = blk * block_size, hi = std::min(n, (blk + 1) * block_size);
      const std::int16_t* own = row_of(lo);  // a block's rows are contiguous, in order
      std::vector<std::uint32_t> needs(maxc);
      for (std::size_t p = lo; p < hi; own += count[p], ++p) {
        const auto pu = static_cast<std::uint32_t>(p);
        const double* pp = pos + 3 * p;
        const auto [own_far, own_far_count] = far_of(p);
        std::uint32_t k = 0;
        for (std::uint32_t j = 0; j < count[p]; ++j) {
          const std::uint32_t q = detail::Row16::at(pu, own, count[p], j, own_far, own_far_count);
          bool mutual;
          if (exact[q] && !prune) {
            // passes(q, p, row_dist_sq(P, q, p)), term by term.
            const double* qq = pos + 3 * static_cast<std::size_t>(q);
            double v = knn_dist_sq(qq, pp);
            if (nor != nullptr) {
              const double* nq = nor + 3 * static_cast<std::size_t>(q);
              const double h = (nq[0] * (pp[0] - qq[0]) + nq[1] * (pp[1] - qq[1])) + nq[2] * (pp[2] - qq[2]);
              v += h * h;
            }
            mutual = !(v > m_sq * lq_sq[q]);
          } else if (exact[q]) {
            mutual = passes(q, pu, row_dist_sq(P, q, pu));
          } else {
            const auto [q_far, q_far_count] = far_of(q);
            mutual = detail::Row16::find(q, row_of(q), count[q], pu, q_far, q_far_count) < count[q];
          }
          needs[k] = q;  // kept only when one-sided (a quarter at 1M: a branch mispredicted)
          k += mutual ? 0 : 1;
        }
        for (std::uint32_t t = 0; t < k; ++t) list.emplace_back(needs[t], pu);
      }
      // Grouped by the block of q, stably (p stays ascending in each group), so that each
      // target block reads its additions from every source block in turn: the serial
      // routing pass this replaces was ~0.03 s at 1M.
      if (list.empty()) return;
      std::uint32_t first = std::numeric_limits<std::uint32_t>::max(), last = 0;
      for (const auto& e : list) {
        first = std::min(first, static_cast<std::uint32_t>((e.first >> block_shift)));
        last = std::max(last, static_cast<std::uint32_t>((e.first >> block_shift)));
      }
      std::vector<std::uint32_t> at(last - first + 1, 0);
      for (const auto& e : list) ++at[(e.first >> block_shift) - first];
      std::uint32_t sum = 0;
      for (std::uint32_t t = 0; t < at.size(); ++t) {
        if (at[t] > 0) spans_of[blk].push_back({first + t, sum, sum + at[t]});
        sum += std::exchange(at[t], sum);
      }
      std::vector<std::pair<std::uint32_t, std::uint32_t>> grouped(list.size());
      for (const auto& e : list) grouped[at[(e.first >> block_shift) - first]++] = e;
      list.swap(grouped);
    });
    std::vector<std::uint8_t>().swap(exact_row);
    // Per target block, its spans in source block order: each row's additions then arrive
    // ascending, whatever the schedule.
    std::vector<std::vector<Span>> incoming(blocks);  // Span::block = the source block here
    std::vector<std::atomic<std::uint32_t>> readers(blocks);  // spans of a source block not yet read
    for (std::size_t src = 0; src < blocks; ++src) {
      readers[src].store(static_cast<std::uint32_t>(spans_of[src].size()), std::memory_order_relaxed);
      for (const Span& sp : spans_of[src]) incoming[sp.block].push_back({static_cast<std::uint32_t>(src), sp.begin, sp.end});
      std::vector<Span>().swap(spans_of[src]);
    }
    std::vector<std::uint32_t> extra(n, 0);  // additions per row, then the fill cursor
    std::vector<std::uint64_t> block_len(blocks + 1, 0);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      for (const Span& sp : incoming[blk]) {
        const auto& list = one_sided[sp.block];
        for (std::uint32_t i = sp.begin; i < sp.end; ++i) ++extra[list[i].first];
      }
      std::uint64_t len = 0;
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) len += cand_count[p] + extra[p];
      block_len[blk + 1] = len;
    });
    for (std::size_t blk = 0; blk < blocks; ++blk) block_len[blk + 1] += block_len[blk];
    graph.offsets.resize(n + 1);
    graph.offsets[0] = 0;
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      std::uint64_t at = block_len[blk];
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) {
        at += cand_count[p] + extra[p];
        graph.offsets[p + 1] = at;
      }
    });
    // Uninitialised (first touched below, in parallel), with the huge-page hint. Rows in
    // 16 bits (candidate_graph.hpp); each block's far ids in a list of its own, joined after.
    detail::resize_fresh(graph.deltas, graph.offsets[n]);
    graph.far_begin.resize(n + 1);
    graph.far_begin[0] = 0;
    std::vector<std::vector<std::uint32_t>> block_far(blocks);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      const std::size_t lo = blk * block_size, hi = std::min(n, (blk + 1) * block_size);
      // The block's additions grouped by row (a counting sort on extra[]; each row's stay
      // ascending: spans in source block order, p ascending in each), then each row written
      // once, the merge of its sorted one-sided part and its additions (copying the rows,
      // then merging the widened ones in place, wrote them twice).
      std::vector<std::uint32_t> add_at(hi - lo + 1);
      add_at[0] = 0;
      for (std::size_t p = lo; p < hi; ++p) add_at[p - lo + 1] = add_at[p - lo] + extra[p];
      for (std::size_t p = lo; p < hi; ++p) extra[p] = add_at[p - lo];  // the fill cursor
      std::vector<std::uint32_t> adds(add_at[hi - lo]);
      for (const Span& sp : incoming[blk]) {
        auto& list = one_sided[sp.block];
        for (std::uint32_t i = sp.begin; i < sp.end; ++i) {
          const auto [q, p] = list[i];
          adds[extra[q]++] = p;
        }
        // The last reader frees the list (memory only: the contents are not changed).
        if (readers[sp.block].fetch_sub(1, std::memory_order_acq_rel) == 1) {
          std::vector<std::pair<std::uint32_t, std::uint32_t>>().swap(list);
        }
      }
      std::vector<Span>().swap(incoming[blk]);
      std::vector<std::uint32_t> own_ids, merged;
      auto& far = block_far[blk];
      for (std::size_t p = lo; p < hi; ++p) {
        const auto pu = static_cast<std::uint32_t>(p);
        const std::int16_t* own = row_of(p);
        const auto [own_far, own_far_count] = far_of(p);
        const std::uint32_t* add = adds.data() + add_at[p - lo];
        const std::uint32_t* add_end = adds.data() + add_at[p - lo + 1];
        const std::size_t len = graph.offsets[p + 1] - graph.offsets[p];
        std::int16_t* out = graph.deltas.data() + graph.offsets[p];
        if (add == add_end) {  // the same row, in the same 16-bit form
          std::copy(own, own + len, out);
          far.insert(far.end(), own_far, own_far + own_far_count);
        } else {
          own_ids.resize(cand_count[p]);
          for (std::uint32_t j = 0; j < cand_count[p]; ++j) own_ids[j] = detail::Row16::at(pu, own, cand_count[p], j, own_far, own_far_count);
          merged.resize(len);
          if (std::is_sorted(add, add_end)) {
            std::merge(own_ids.begin(), own_ids.end(), add, add_end, merged.begin());  // distinct ids: a p ∈ P_q adds nothing
          } else {  // not expected (see above)
            std::copy(add, add_end, std::copy(own_ids.begin(), own_ids.end(), merged.begin()));
            std::sort(merged.begin(), merged.end());
          }
          for (std::size_t j = 0; j < len; ++j) out[j] = detail::Row16::encode(pu, merged[j], far);
        }
        graph.far_begin[p + 1] = static_cast<std::uint32_t>(far.size());  // within the block, for now
      }
      block_rows[blk].release();  // back to the system now (see block_rows)
      std::vector<std::uint32_t>().swap(row_far[blk]);
    });
    std::vector<std::uint32_t>().swap(row_far_at);
    {
      std::vector<std::uint64_t> far_at(blocks + 1, 0);
      for (std::size_t blk = 0; blk < blocks; ++blk) far_at[blk + 1] = far_at[blk] + block_far[blk].size();
      if (far_at[blocks] > std::numeric_limits<std::uint32_t>::max()) throw std::length_error("candidate graph: too many far candidates");
      graph.far.resize(far_at[blocks]);
      tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
        const auto base = static_cast<std::uint32_t>(far_at[blk]);
        for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) graph.far_begin[p + 1] += base;
        std::copy(block_far[blk].begin(), block_far[blk].end(), graph.far.begin() + static_cast<std::ptrdiff_t>(base));
        std::vector<std::uint32_t>().swap(block_far[blk]);
      });
    }
    clock.end();

    // ---- steps 3–5: rotation projection, angular order, Delaunay neighbours ---------------
    // Each point's fan goes to its block's list and stays there: its neighbours in order, one
    // id each (about six per point), kNoTriangle on a neighbour whose gap to the next spans no
    // triangle. The fan triangles (p, b, c) are the unmarked b and their successors c: half
    // the bytes of storing each triangle's two far corners. (Rows sized like the candidate
    // rows cost 8 bytes per candidate, a joined copy the lists' size again.)
    clock.begin("ldt.fans");
    detail::release_free_memory(release_min);  // what the candidate stage freed (repair.hpp)
    block_fans.resize(blocks);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      detail::LocalFanScratch scratch;
      detail::LocalFan fan;
      // The projected points, their ids, their ranks in the candidate order and the two
      // squared lengths of each: sized for the longest row seen (written without branches,
      // see below).
      std::vector<Eigen::Vector2d> pts;
      std::vector<std::uint32_t> ids, rank;
      std::vector<double> num, den;
      auto& fans_out = block_fans[blk];
      fans_out.reserve((std::min(n, (blk + 1) * block_size) - blk * block_size) * 7);  // ~6 per sample
      // Rotation onto the tangent plane: keep the direction, restore the length (§4.3).
      // A candidate is queued at a slot (tangent coordinates and both squared lengths),
      // project() scales slots [lo, hi) two at a time (the divisions and roots were a tenth
      // of the stage; divpd/sqrtpd round exactly as their scalar forms, so the points are
      // the same).
      auto project = [&](std::size_t lo, std::size_t hi) {
        std::size_t i = lo;
#if defined(__SSE2__)
        for (; i + 2 <= hi; i += 2) {
          const __m128d scale = _mm_sqrt_pd(_mm_div_pd(_mm_loadu_pd(num.data() + i), _mm_loadu_pd(den.data() + i)));
          double* a = pts[i].data();
          double* b = pts[i + 1].data();
          _mm_storeu_pd(a, _mm_mul_pd(_mm_loadu_pd(a), _mm_unpacklo_pd(scale, scale)));
          _mm_storeu_pd(b, _mm_mul_pd(_mm_loadu_pd(b), _mm_unpackhi_pd(scale, scale)));
        }
#endif
        for (; i < hi; ++i) pts[i] *= std::sqrt(num[i] / den[i]);
      };
      // The fan of slots [0, count); `from` slots were solved by the previous call (their
      // keys and angular order are reused, local_delaunay.hpp).
      auto solve = [&](std::size_t count, std::size_t from, std::uint32_t self) {
        detail::local_delaunay_grow(std::span<const Eigen::Vector2d>(pts.data(), count),
                                    std::span<const std::uint32_t>(rank.data(), count),
                                    std::span<const std::uint32_t>(ids.data(), count), self, from, scratch, fan);
      };
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) {
        if (flags[p] & (kFlagDuplicate | kFlagDegenerate)) continue;
        const Eigen::Vector3d pp = P.col(static_cast<Eigen::Index>(p));
        Eigen::Vector3d u, v;
        tangent_frame(N.col(static_cast<Eigen::Index>(p)), u, v);
        const std::size_t row_len = graph.offsets[p + 1] - graph.offsets[p];
        if (pts.size() < row_len) {
          pts.resize(row_len);
          ids.resize(row_len);
          rank.resize(row_len);
          num.resize(row_len);
          den.resize(row_len);
        }
        // Nearest candidates first: when their cell is closed and its farthest vertex is
        // nearer than half the distance to every other candidate, no other bisector reaches
        // the cell, so the Delaunay neighbours of all candidates are those of the near ones.
        // Most samples finish here with a third of the candidates; the rest take the full
        // pass. One difference: the cocircular tie rule (local_delaunay.hpp) now sees the
        // quad's own corners as A and C, not a far candidate the scan would pop later, so a
        // scan grid's quads are decided more consistently (srb_anchor 92 → 85 loops).
        // The near candidates go to the front slots and the far ones to the back, so the
        // full pass extends the near one (its keys, order and projections are reused); the
        // ranks keep the candidate order as the tie-break, so both passes see what a pass on
        // the candidates in their order would. Near or far is a coin flip per candidate:
        // each one is written to both cursors' slots and only one cursor moves (a branch
        // here mispredicted about once a candidate; the stray write is overwritten later).
        // A candidate straight along the normal is skipped (a predictable branch).
        const double near_sq = kNearFanSpacings * spacing_sq[p];
        constexpr double kInf = std::numeric_limits<double>::infinity();
        double far_min_sq = kInf;
        std::size_t near_end = 0, far_begin = row_len, total = 0;
        for (std::uint64_t s = graph.offsets[p]; s < graph.offsets[p + 1]; ++s) {
          const std::uint32_t q = graph.at(static_cast<std::uint32_t>(p), s);
          const Eigen::Vector3d d = P.col(q) - pp;
          const double x = d.dot(u), y = d.dot(v);
          const double t_sq = x * x + y * y;
          const double r_sq = d.squaredNorm();
          if (!(t_sq > 1e-12 * r_sq) || r_sq == 0.0) continue;  // straight along the normal
          const bool near = r_sq <= near_sq;
          for (const std::size_t slot : {near_end, far_begin - 1}) {
            pts[slot] = Eigen::Vector2d(x, y);
            ids[slot] = q;
            rank[slot] = static_cast<std::uint32_t>(total);
            num[slot] = r_sq;
            den[slot] = t_sq;
          }
          ++total;
          near_end += near ? 1 : 0;
          far_begin -= near ? 0 : 1;
          far_min_sq = std::min(far_min_sq, near ? kInf : r_sq);
        }
        if (total < 2) {
          flags[p] |= kFlagDegenerate;
          continue;
        }
        // Skipped candidates left a gap between the near and the far slots: close it.
        if (far_begin > near_end) {
          const std::size_t shift = far_begin - near_end;
          for (std::size_t i = far_begin; i < row_len; ++i) {
            pts[i - shift] = pts[i];
            ids[i - shift] = ids[i];
            rank[i - shift] = rank[i];
            num[i - shift] = num[i];
            den[i - shift] = den[i];
          }
        }
        const std::size_t cnt = near_end;
        project(0, cnt);
        bool done = false;
        std::size_t from = 0;
        if (cnt == total) {
          solve(total, 0, static_cast<std::uint32_t>(p));
          done = true;
        } else if (cnt >= 3) {
          solve(cnt, 0, static_cast<std::uint32_t>(p));
          from = cnt;
          if (!fan.open && fan.neighbors.size() >= 3) {
            double cell_sq = 0.0;  // farthest Voronoi vertex: circumcentre of (0, a, b)
            const std::size_t kk = fan.neighbors.size();
            for (std::size_t i = 0; i < kk; ++i) {
              const Eigen::Vector2d& a = pts[fan.neighbors[i]];
              const Eigen::Vector2d& b = pts[fan.neighbors[i + 1 == kk ? 0 : i + 1]];
              const double det = 2.0 * (a.x() * b.y() - a.y() * b.x());
              const double nx = a.squaredNorm() * b.y() - b.squaredNorm() * a.y();
              const double ny = b.squaredNorm() * a.x() - a.squaredNorm() * b.x();
#if defined(__SSE2__)
              // Both divisions in one divpd (each lane rounds as divsd).
              alignas(16) double c[2];
              _mm_store_pd(c, _mm_div_pd(_mm_set_pd(ny, nx), _mm_set1_pd(det)));
              const double cx = c[0], cy = c[1];
#else
              const double cx = nx / det, cy = ny / det;
#endif
              cell_sq = std::max(cell_sq, cx * cx + cy * cy);
            }
            done = 4.0 * cell_sq * (1.0 + 1e-6) < far_min_sq;
          }
        }
        if (!done) {
          project(cnt, total);
          solve(total, from, static_cast<std::uint32_t>(p));
        }
        if (fan.open) flags[p] |= kFlagOpen;
        fan_ref[p].local = static_cast<std::uint32_t>(fans_out.size());
        const std::size_t kk = fan.neighbors.size();
        for (std::size_t i = 0; i < kk; ++i) fans_out.push_back(ids[fan.neighbors[i]] | (fan.closes[i] ? 0u : kNoTriangle));
        fan_ref[p].count = static_cast<std::uint32_t>(kk);
      }
      // Padding after the last fan: the lookups below read four ids at a time.
      fans_out.insert(fans_out.end(), 4, ~0u);
    });
    clock.end();

    // Nothing after the fans reads the spacings or the one-sided row lengths.
    std::vector<double>().swap(spacing_sq);
    std::vector<std::uint32_t>().swap(cand_count);

    // ---- step 6: the consistency rule (§4.6) --------------------------------------------
    clock.begin("ldt.triangles");
    // Whether x's fan holds the triangle (x, b, c): b unmarked (ids occur once in a fan, and
    // a marked one never equals an id), c next.
    // Four ids at a time without a branch per id (the match position is unpredictable); lanes
    // past the fan (the next fan's ids, or the padding) are masked off.
    auto fan_has = [&](std::uint32_t x, std::uint32_t b, std::uint32_t c) {
      const FanRef ref = fan_ref[x];
      const std::uint32_t* f = block_fans[x >> block_shift].data() + ref.local;
#if defined(__SSE2__)
      const __m128i key = _mm_set1_epi32(static_cast<int>(b));
      for (std::uint32_t j = 0; j < ref.count; j += 4) {
        const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(f + j));
        const std::uint32_t left = ref.count - j;
        const int hit = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(v, key))) & (left >= 4 ? 0xf : (1 << left) - 1);
        if (hit != 0) {
          const std::uint32_t at = j + static_cast<std::uint32_t>(__builtin_ctz(static_cast<unsigned>(hit)));
          return (f[at + 1 == ref.count ? 0 : at + 1] & ~kNoTriangle) == c;
        }
      }
      return false;
#else
      for (std::uint32_t j = 0; j < ref.count; ++j) {
        if (f[j] == b) return (f[j + 1 == ref.count ? 0 : j + 1] & ~kNoTriangle) == c;
      }
      return false;
#endif
    };
    // Each triangle is emitted once, by its lowest corner among those that see it; blocks
    // are joined in order, so the list is the serial one.
    // Per block: the triangles (for the repair, which adopts their joined list as its faces)
    // and how many corners saw each.
    std::vector<detail::CandidateTriangles> block_tris(blocks);
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      auto& tris_out = block_tris[blk];
      // About what the block emits (two triangles per sample on a closed surface, plus those
      // seen by one or two corners), so that the lists rarely move: growing them by doubling
      // copied and faulted in twice their size.
      const std::size_t emitted = (std::min(n, (blk + 1) * block_size) - blk * block_size) * 9 / 4 + 16;
      tris_out.faces.reserve(emitted);
      tris_out.seen.reserve(emitted);
      for (std::size_t p = blk * block_size; p < std::min(n, (blk + 1) * block_size); ++p) {
        const auto pu = static_cast<std::uint32_t>(p);
        const FanRef ref = fan_ref[p];
        const std::uint32_t* f = block_fans[blk].data() + ref.local;
        for (std::uint32_t j = 0; j < ref.count; ++j) {
          if (f[j] & kNoTriangle) continue;
          const std::uint32_t b = f[j], c = f[j + 1 == ref.count ? 0 : j + 1] & ~kNoTriangle;
          // (p, b, c) counter-clockwise at p is (b, c, p) at b and (c, p, b) at c. A lower
          // corner that sees it emits it, so that corner is asked first and p stops there
          // (a third fewer fan lookups; the outcome is the same).
          bool seen_b = false, seen_c = false;
          if (b < pu && (seen_b = fan_has(b, c, pu))) continue;
          if (c < pu && (seen_c = fan_has(c, pu, b))) continue;
          if (b > pu) seen_b = fan_has(b, c, pu);
          if (c > pu) seen_c = fan_has(c, pu, b);
          // Seen by all three but with disagreeing orientations: the normals flip across this
          // triangle (a Möbius seam, or an orientation error): counted, never added.
          if (pu < b && pu < c && !(seen_b && seen_c)) {
            const bool flip_b = !seen_b && fan_has(b, pu, c);
            const bool flip_c = !seen_c && fan_has(c, b, pu);
            if ((seen_b || flip_b) && (seen_c || flip_c)) conflict[p] += 1;
          }
          std::uint32_t owner = pu;
          if (seen_b) owner = std::min(owner, b);
          if (seen_c) owner = std::min(owner, c);
          if (owner == pu) {
            tris_out.faces.push_back({pu, b, c});
            tris_out.seen.push_back(static_cast<std::uint8_t>(1 + (seen_b ? 1 : 0) + (seen_c ? 1 : 0)));
          }
        }
      }
    });
    // The fans are read for the last time: free them (and hand their pages back, they are
    // per-block lists in the heap) before the joined copy is made.
    std::vector<std::vector<std::uint32_t>>().swap(block_fans);
    fan_ref.reset();
    // The conflicts are summed now (an integer sum: any order) rather than held to the end.
    for (std::size_t p = 0; p < n; ++p) result.stats.orientation_conflicts += conflict[p];
    conflict.reset();
    detail::release_free_memory(release_min);
    // Joined in block order, each block copied in parallel to its place.
    std::vector<std::size_t> first(blocks + 1, 0);
    for (std::size_t blk = 0; blk < blocks; ++blk) first[blk + 1] = first[blk] + block_tris[blk].faces.size();
    tris.faces.reserve(detail::candidate_capacity(first[blocks]));
    tris.faces.resize(first[blocks]);
    tris.seen.resize(first[blocks]);
    tris.unique_directed_edges = true;  // see CandidateTriangles
    std::vector<std::array<std::size_t, 3>> seen_counts(blocks, {0, 0, 0});
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t blk) {
      auto& list = block_tris[blk];
      for (const std::uint8_t s : list.seen) ++seen_counts[blk][s - 1];
      std::copy(list.faces.begin(), list.faces.end(), tris.faces.begin() + static_cast<std::ptrdiff_t>(first[blk]));
      std::copy(list.seen.begin(), list.seen.end(), tris.seen.begin() + static_cast<std::ptrdiff_t>(first[blk]));
      list = detail::CandidateTriangles{};
    });
    for (const auto& c : seen_counts) {
      result.stats.triangles_seen_by_1 += c[0];
      result.stats.triangles_seen_by_2 += c[1];
      result.stats.triangles_seen_by_3 += c[2];
    }
  });
  clock.end();

  // ---- reconciliation: oriented 2-manifold (repair.cpp) ----------------------------------
  clock.begin("ldt.repair");
  detail::release_free_memory(release_min);  // the triangle stage's per-block lists
  std::vector<std::uint8_t> open_cell(n);
  for (std::size_t p = 0; p < n; ++p) open_cell[p] = (flags[p] & kFlagOpen) ? 1 : 0;
  // Under the repair (the pipeline's peak on noisy scans) only the duplicates' representatives
  // are kept (rep[p] = p for the others), and the truncation marks as a count.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> duplicate_of;
  for (std::size_t p = 0; p < n; ++p) {
    if (rep[p] != p) duplicate_of.emplace_back(static_cast<std::uint32_t>(p), rep[p]);
  }
  std::vector<std::uint32_t>().swap(rep);
  const auto truncated_count = static_cast<std::size_t>(std::count(truncated.begin(), truncated.end(), std::uint8_t{1}));
  std::vector<std::uint8_t>().swap(truncated);
  detail::RepairOutcome rep_out;
  detail::with_threads(options.threads, [&] {
    rep_out = detail::repair_mesh(graph, std::move(tris), P, N, open_cell,
                                  {.add_back = options.repair,
                                   .max_hole_edges = options.max_hole_edges,
                                   .remove_debris = options.smoothing_iterations > 0,
                                   .release_free_bytes = release_min});
  });
  clock.end();

  LdtStats& st = result.stats;
  st.points = n;
  st.added_back = rep_out.added_back;
  st.three_edge_holes = rep_out.three_edge_holes;
  st.holes_filled = rep_out.holes_filled;
  st.hole_triangles = rep_out.hole_triangles;
  st.removed_nonmanifold = rep_out.removed_nonmanifold;
  st.candidates = graph.entries();
  result.status.resize(n);
  result.representative.resize(n);
  std::iota(result.representative.begin(), result.representative.end(), std::uint32_t{0});
  for (const auto& [p, r] : duplicate_of) result.representative[p] = r;
  st.truncated_candidates = truncated_count;
  std::size_t open_edges = 0;
  for (std::size_t p = 0; p < n; ++p) {
    PointStatus s;
    if (flags[p] & kFlagDuplicate) s = PointStatus::kDuplicate, ++st.duplicates;
    else if (flags[p] & kFlagDegenerate) s = PointStatus::kDegenerate, ++st.degenerate;
    else if (rep_out.vertex_faces[p] == 0) s = PointStatus::kIsolated, ++st.isolated;
    else if (rep_out.vertex_open[p] > 0) s = PointStatus::kBoundary, ++st.boundary;
    else s = PointStatus::kInterior, ++st.interior;
    result.status[p] = s;
    if (flags[p] & kFlagOpen) ++st.open_cells;
    open_edges += rep_out.vertex_open[p];
  }
  st.boundary_edges = open_edges / 2;
  st.faces = rep_out.triangles.size();
  result.orientable = st.orientation_conflicts == 0;

  // Connectivity from the (possibly smoothed) copy; vertices are the samples unless asked.
  result.mesh.vertices = options.output_smoothed_positions && options.smoothing_iterations > 0 ? P : cloud.positions;
  result.mesh.normals = std::move(N);
  result.mesh.triangles = std::move(rep_out.triangles);
  std::vector<double> status_attr(n);
  for (std::size_t p = 0; p < n; ++p) status_attr[p] = static_cast<double>(result.status[p]);
  result.mesh.vertex_attributes["ldt_status"] = std::move(status_attr);
  return result;
}

void check_input(const PointCloud& cloud, const LdtOptions& options) {
  validate(cloud, "reconstruct_ldt input");
  check_options(options);
  if (cloud.size() < 3) throw Error(ErrorCode::kDegenerate, "reconstruct_ldt: need at least 3 points");
  if (!cloud.has_normals()) {
    throw Error(ErrorCode::kInvalidArgument,
                "reconstruct_ldt: the cloud has no normals (estimate and orient them first)");
  }
  if (cloud.size() >= std::numeric_limits<std::uint32_t>::max() / 2) {
    throw Error(ErrorCode::kInvalidArgument, "reconstruct_ldt: too many points");
  }
}

}  // namespace

LdtResult reconstruct_ldt(const PointCloud& cloud, const LdtOptions& options) {
  return reconstruct_ldt(cloud, options, LdtNeighborhoods{});
}

LdtResult reconstruct_ldt(const PointCloud& cloud, const LdtOptions& options, const LdtNeighborhoods& reuse) {
  return detail::reconstruct_ldt_consuming(cloud, options, reuse, nullptr);
}

LdtResult detail::reconstruct_ldt_consuming(const PointCloud& cloud, const LdtOptions& options,
                                            const LdtNeighborhoods& reuse, KnnGraph* consumable) {
  return reconstruct_ldt_consuming(cloud, options, reuse, consumable, nullptr, nullptr);
}

LdtResult detail::reconstruct_ldt_consuming(const PointCloud& cloud, const LdtOptions& options,
                                            const LdtNeighborhoods& reuse, KnnGraph* consumable,
                                            std::optional<KnnIndex>* index, Eigen::Matrix3Xd* normals) {
  check_input(cloud, options);
  const std::size_t n = cloud.size();
  if (reuse.graph != nullptr || reuse.index != nullptr) {
    if (reuse.graph == nullptr || reuse.index == nullptr || reuse.graph->size() != n || reuse.index->size() != n ||
        reuse.graph->k < 1) {
      throw Error(ErrorCode::kInvalidArgument,
                  "reconstruct_ldt: the reused neighbourhoods must hold both an index and a kNN graph of the cloud's positions");
    }
  }
  const auto t0 = Clock::now();
  // The fixed total order of the samples: Morton rank (the same order KnnIndex uses). The
  // index's own when there is one (not copied: in the pipeline it is the identity, and a copy
  // stayed alive through every stage).
  const std::vector<std::uint32_t> own_order = reuse.index != nullptr ? std::vector<std::uint32_t>{} : spatial_order(cloud.positions, options.threads);
  const std::vector<std::uint32_t>& order = reuse.index != nullptr ? reuse.index->spatial_order() : own_order;
  bool identity = true;
  for (std::size_t s = 0; s < n && identity; ++s) identity = order[s] == s;

  SortedRows rows;
  const std::size_t reuse_k = reuse.graph != nullptr ? std::min(reuse.graph->k, options.knn) : 0;
  if (identity) {
    rows = {.graph = reuse.graph, .k = reuse_k, .index = reuse.index, .rank = nullptr};
    rows.release = consumable;
    rows.release_index = index;
    rows.take_normals = normals;
    const double order_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    LdtResult r = reconstruct_sorted(cloud, options, rows);
    if (!r.stage_seconds.empty()) r.stage_seconds.front().second += order_seconds;
    return r;
  }
  // Permute into spatial order, solve there, map every id back.
  std::vector<std::uint32_t> rank(n);
  PointCloud sorted;
  sorted.positions.resize(3, static_cast<Eigen::Index>(n));
  sorted.normals.resize(3, static_cast<Eigen::Index>(n));
  KnnGraph sorted_graph;
  detail::with_threads(options.threads, [&] {
    parallel_points(n, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t s = lo; s < hi; ++s) {
        rank[order[s]] = static_cast<std::uint32_t>(s);
        sorted.positions.col(static_cast<Eigen::Index>(s)) = cloud.positions.col(order[s]);
        sorted.normals.col(static_cast<Eigen::Index>(s)) = cloud.normals.col(order[s]);
      }
    });
    if (reuse.graph != nullptr && options.smoothing_iterations == 0) {
      sorted_graph.k = reuse_k;
      sorted_graph.indices.resize(n * reuse_k);
      const std::size_t stride = reuse.graph->k;
      parallel_points(n, [&](std::size_t lo, std::size_t hi) {
        for (std::size_t s = lo; s < hi; ++s) {
          const std::size_t src = order[s] * stride;
          for (std::size_t j = 0; j < reuse_k; ++j) {
            sorted_graph.indices[s * reuse_k + j] = rank[reuse.graph->indices[src + j]];
          }
        }
      });
      rows = {.graph = &sorted_graph, .k = reuse_k, .index = reuse.index, .rank = &rank};
      rows.release = &sorted_graph;
      if (consumable != nullptr) *consumable = KnnGraph{};
    }
    rows.caller = &order;
  });
  const double permute_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  LdtResult r = reconstruct_sorted(sorted, options, rows);
  std::vector<std::uint32_t>().swap(sorted_graph.indices);

  LdtResult out;
  detail::with_threads(options.threads, [&] { out = detail::to_input_order(std::move(r), order); });
  if (!out.stage_seconds.empty()) out.stage_seconds.front().second += permute_seconds;
  return out;
}

namespace detail {

LdtResult to_input_order(LdtResult&& r, std::span<const std::uint32_t> order) {
  const std::size_t n = order.size();
  LdtResult out;
  out.stats = r.stats;
  out.multiplier = r.multiplier;
  out.orientable = r.orientable;
  out.stage_seconds = std::move(r.stage_seconds);
  out.status.resize(n);
  out.representative.resize(n);
  out.mesh.vertices.resize(3, static_cast<Eigen::Index>(n));
  out.mesh.normals.resize(3, static_cast<Eigen::Index>(n));
  // Pure permutations (each slot written once): parallel, with any schedule the same.
  auto each = [](std::size_t count, auto&& body) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 4096), [&](const tbb::blocked_range<std::size_t>& br) {
      for (std::size_t i = br.begin(); i < br.end(); ++i) body(i);
    });
  };
  each(n, [&](std::size_t s) {
    const auto dst = static_cast<Eigen::Index>(order[s]);
    out.status[order[s]] = r.status[s];
    out.representative[order[s]] = order[r.representative[s]];
    out.mesh.vertices.col(dst) = r.mesh.vertices.col(static_cast<Eigen::Index>(s));
    out.mesh.normals.col(dst) = r.mesh.normals.col(static_cast<Eigen::Index>(s));
  });
  out.mesh.triangles = std::move(r.mesh.triangles);
  each(out.mesh.triangles.size(), [&](std::size_t f) {
    for (auto& v : out.mesh.triangles[f]) v = order[v];
  });
  for (const auto& [name, values] : r.mesh.vertex_attributes) {
    std::vector<double>& dst = out.mesh.vertex_attributes[name];
    dst.resize(values.size());
    each(n, [&](std::size_t s) { dst[order[s]] = values[s]; });
  }
  return out;
}

}  // namespace detail

}  // namespace tessera
