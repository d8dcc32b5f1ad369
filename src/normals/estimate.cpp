// PCA normal estimation (DESIGN.md §1; dissertation §4.2, "minimise the variance of the
// dot products" = smallest principal axis of the neighbourhood covariance).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <string>

#include "core/parallel.hpp"
#include "neighbors/grid_knn_detail.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"

namespace tessera {

namespace detail {

// The jet normal may differ from the plane fit by at most this (cos 30°); beyond, the
// quadric is fitting noise rather than curvature.
constexpr double kMaxRefineCos = 0.8660254037844386;
// The jet is used where its residual is below this share of the plane fit's.
constexpr double kJetResidualShare = 0.25;
// λ_min / λ_mid above this: re-estimate on the kNN graph's 2-ring.
constexpr double kAmbiguous = 0.3;

bool is_identity(const std::vector<std::uint32_t>& order) {
  for (std::size_t s = 0; s < order.size(); ++s) {
    if (order[s] != s) return false;
  }
  return true;
}

std::vector<std::uint32_t> inverse_permutation(const std::vector<std::uint32_t>& order, int threads) {
  std::vector<std::uint32_t> rank(order.size());
  with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) rank[order[s]] = static_cast<std::uint32_t>(s);
    });
  });
  return rank;
}

Eigen::Matrix3Xd permuted_columns(const Eigen::Matrix3Xd& m, const std::vector<std::uint32_t>& order, int threads) {
  Eigen::Matrix3Xd out(3, static_cast<Eigen::Index>(order.size()));
  with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) out.col(static_cast<Eigen::Index>(s)) = m.col(order[s]);
    });
  });
  return out;
}

Eigen::Vector3d any_perpendicular(const Eigen::Vector3d& dir) {
  Eigen::Index axis = 0;
  dir.cwiseAbs().minCoeff(&axis);
  return dir.cross(Eigen::Vector3d::Unit(axis)).normalized();
}

void smallest_eigenvector(const Eigen::Matrix3d& cov, Eigen::Vector3d& vector, Eigen::Vector3d& values,
                          bool& used_fallback, Eigen::Vector3d* major) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver;
  solver.computeDirect(cov);
  values = solver.eigenvalues();
  vector = solver.eigenvectors().col(0);
  // The closed form loses accuracy when eigenvalues nearly coincide; its eigenvector is
  // then checked by its residual against the matrix scale and redone iteratively if poor.
  const double scale = std::max(std::abs(values(0)), std::abs(values(2)));
  const double residual = (cov * vector - values(0) * vector).norm();
  used_fallback = !(vector.allFinite() && std::abs(vector.norm() - 1.0) < 1e-9 && residual <= 1e-10 * scale);
  if (used_fallback) {
    solver.compute(cov);
    values = solver.eigenvalues();
    vector = solver.eigenvectors().col(0);
  }
  if (major != nullptr) *major = solver.eigenvectors().col(2);
}

namespace {

// Gathered offsets q − p of a neighbourhood: the point set is read once from memory (a
// random gather on unsorted input), every later pass runs on this small contiguous copy.
class Offsets {
 public:
  Offsets(const Eigen::Matrix3Xd& points, std::uint32_t self, const std::uint32_t* neighbours, std::size_t count)
      : count_(count) {
    if (count > kLocal) heap_.resize(3 * count);
    data_ = count > kLocal ? heap_.data() : local_.data();
    const Eigen::Vector3d p = points.col(self);
    for (std::size_t t = 0; t < count; ++t) {
      const Eigen::Vector3d d = points.col(neighbours[t]) - p;
      data_[3 * t] = d.x();
      data_[3 * t + 1] = d.y();
      data_[3 * t + 2] = d.z();
    }
  }
  Offsets(const Offsets&) = delete;
  Offsets& operator=(const Offsets&) = delete;
  const double* data() const { return data_; }
  std::size_t size() const { return count_; }

 private:
  static constexpr std::size_t kLocal = 64;
  std::size_t count_;
  std::array<double, 3 * kLocal> local_;
  std::vector<double> heap_;
  double* data_;
};

}  // namespace

bool solve_spd6(const std::array<double, 36>& a, const std::array<double, 6>& b, std::array<double, 6>& x) {
  // LDLᵀ without pivoting (the normal matrix is symmetric positive semidefinite). The
  // pivots D_j are the variances of each monomial left unexplained by the earlier ones, so
  // a tiny one means the samples cannot tell that monomial apart: ill-conditioned.
  std::array<double, 36> l{};
  std::array<double, 6> d{};
  double d_max = 0.0;
  for (std::size_t j = 0; j < 6; ++j) {
    double djj = a[j * 6 + j];
    for (std::size_t k = 0; k < j; ++k) djj -= l[j * 6 + k] * l[j * 6 + k] * d[k];
    if (!(djj > 0.0) || !std::isfinite(djj)) return false;
    d[j] = djj;
    d_max = std::max(d_max, djj);
    for (std::size_t i = j + 1; i < 6; ++i) {
      double lij = a[i * 6 + j];
      for (std::size_t k = 0; k < j; ++k) lij -= l[i * 6 + k] * l[j * 6 + k] * d[k];
      l[i * 6 + j] = lij / djj;
    }
  }
  for (std::size_t j = 0; j < 6; ++j) {
    if (!(d[j] > 1e-8 * d_max)) return false;
  }
  std::array<double, 6> y{};
  for (std::size_t i = 0; i < 6; ++i) {
    double s = b[i];
    for (std::size_t k = 0; k < i; ++k) s -= l[i * 6 + k] * y[k];
    y[i] = s;
  }
  for (std::size_t i = 6; i-- > 0;) {
    double s = y[i] / d[i];
    for (std::size_t k = i + 1; k < 6; ++k) s -= l[k * 6 + i] * x[k];
    x[i] = s;
  }
  return true;
}

Eigen::Vector3d quadric_normal(const double* offsets, std::size_t count, const Eigen::Vector3d& normal,
                               const Eigen::Vector3d& major, double plane_residual) {
  // Order-2 jet (Cazals & Pouget 2003) in the PCA frame centred at the point:
  // h(x, y) = f + d x + e y + a x² + b xy + c y² by least squares; the normal at the point
  // is ∝ (−d, −e, 1). A plane fit tilts towards the side where the patch has more samples on
  // a curved surface; the quadratic terms absorb that bias.
  if (count < 9) return normal;
  const Eigen::Vector3d t1 = (major - major.dot(normal) * normal).normalized();
  const Eigen::Vector3d t2 = normal.cross(t1);
  double scale_sq = 0.0;
  for (std::size_t t = 0; t < count; ++t) {
    const double* o = offsets + 3 * t;
    scale_sq = std::max(scale_sq, o[0] * o[0] + o[1] * o[1] + o[2] * o[2]);
  }
  if (!(scale_sq > 0.0)) return normal;
  const double inv = 1.0 / std::sqrt(scale_sq);  // unit-size coordinates keep the system well scaled
  // The normal equations need only the moments Σ xⁱyʲ (i + j ≤ 4) and Σ z xⁱyʲ (i + j ≤ 2),
  // accumulated in one pass, instead of a 6 × 6 outer product per sample.
  const Eigen::Vector3d u = t1 * inv, v = t2 * inv, w = normal * inv;
  double s_x = 0, s_y = 0, s_xx = 0, s_xy = 0, s_yy = 0, s_xxx = 0, s_xxy = 0, s_xyy = 0, s_yyy = 0;
  double s_xxxx = 0, s_xxxy = 0, s_xxyy = 0, s_xyyy = 0, s_yyyy = 0;
  double z_1 = 0, z_x = 0, z_y = 0, z_xx = 0, z_xy = 0, z_yy = 0, z_z = 0;
  for (std::size_t t = 0; t < count; ++t) {
    const double* o = offsets + 3 * t;
    const double x = u.x() * o[0] + u.y() * o[1] + u.z() * o[2];
    const double y = v.x() * o[0] + v.y() * o[1] + v.z() * o[2];
    const double z = w.x() * o[0] + w.y() * o[1] + w.z() * o[2];
    const double xx = x * x, xy = x * y, yy = y * y;
    s_x += x;
    s_y += y;
    s_xx += xx;
    s_xy += xy;
    s_yy += yy;
    s_xxx += xx * x;
    s_xxy += xx * y;
    s_xyy += xy * y;
    s_yyy += yy * y;
    s_xxxx += xx * xx;
    s_xxxy += xx * xy;
    s_xxyy += xx * yy;
    s_xyyy += xy * yy;
    s_yyyy += yy * yy;
    z_1 += z;
    z_x += z * x;
    z_y += z * y;
    z_xx += z * xx;
    z_xy += z * xy;
    z_yy += z * yy;
    z_z += z * z;
  }
  // The point itself is the sample (0, 0, 0): it adds only to the count.
  const double s_1 = static_cast<double>(count + 1);
  // Unknowns in order of degree: f, d, e, a, b, c (monomials 1, x, y, x², xy, y²).
  const std::array<double, 36> ata = {
      s_1,  s_x,   s_y,   s_xx,   s_xy,   s_yy,    //
      s_x,  s_xx,  s_xy,  s_xxx,  s_xxy,  s_xyy,   //
      s_y,  s_xy,  s_yy,  s_xxy,  s_xyy,  s_yyy,   //
      s_xx, s_xxx, s_xxy, s_xxxx, s_xxxy, s_xxyy,  //
      s_xy, s_xxy, s_xyy, s_xxxy, s_xxyy, s_xyyy,  //
      s_yy, s_xyy, s_yyy, s_xxyy, s_xyyy, s_yyyy};
  const std::array<double, 6> atb = {z_1, z_x, z_y, z_xx, z_xy, z_yy};
  std::array<double, 6> coef{};
  // Ill-conditioned (samples nearly on a curve in the tangent plane): keep the plane fit.
  if (!solve_spd6(ata, atb, coef)) return normal;
  // Use the jet only where curvature, not noise, dominates the plane fit's residual: the
  // quadric must remove most of it. With noise the jet's 6 unknowns fit the noise and its
  // normal is worse than the plane's.
  double explained = 0.0;
  for (std::size_t i = 0; i < 6; ++i) explained += coef[i] * atb[i];
  const double quad_residual = std::max(0.0, z_z - explained);
  if (!(quad_residual < kJetResidualShare * plane_residual * inv * inv)) return normal;
  const Eigen::Vector3d refined = (normal - coef[1] * t1 - coef[2] * t2).normalized();
  if (!refined.allFinite() || refined.dot(normal) < kMaxRefineCos) return normal;
  return refined;
}

PcaNormal pca_normal(const Eigen::Matrix3Xd& points, std::uint32_t self, const std::uint32_t* neighbours,
                     std::size_t count, bool refine) {
  const Eigen::Vector3d p = points.col(self);
  const Offsets offsets(points, self, neighbours, count);
  const double* o = offsets.data();
  // Pass 1: centroid of the offsets q − p (the point itself contributes 0).
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (std::size_t t = 0; t < count; ++t) mean += Eigen::Vector3d(o[3 * t], o[3 * t + 1], o[3 * t + 2]);
  const double m = static_cast<double>(count + 1);
  mean /= m;
  // Pass 2: covariance about the centroid (upper triangle).
  double xx = mean.x() * mean.x(), xy = mean.x() * mean.y(), xz = mean.x() * mean.z();
  double yy = mean.y() * mean.y(), yz = mean.y() * mean.z(), zz = mean.z() * mean.z();
  for (std::size_t t = 0; t < count; ++t) {
    const Eigen::Vector3d d = Eigen::Vector3d(o[3 * t], o[3 * t + 1], o[3 * t + 2]) - mean;
    xx += d.x() * d.x();
    xy += d.x() * d.y();
    xz += d.x() * d.z();
    yy += d.y() * d.y();
    yz += d.y() * d.z();
    zz += d.z() * d.z();
  }
  Eigen::Matrix3d cov;
  cov << xx, xy, xz, xy, yy, yz, xz, yz, zz;
  cov /= m;

  PcaNormal out;
  const double trace = xx + yy + zz;
  // Coincident: the spread is at rounding level of the coordinates.
  const double coord = 1.0 + p.cwiseAbs().maxCoeff();
  if (!(trace / m > (1e-12 * coord) * (1e-12 * coord))) {
    out.normal = Eigen::Vector3d::UnitZ();
    out.status = NormalStatus::kCoincident;
    return out;
  }
  Eigen::Vector3d vec, values, major;
  bool fallback = false;
  smallest_eigenvector(cov, vec, values, fallback, &major);
  const double lmin = std::max(0.0, values(0));
  const double lmid = std::max(0.0, values(1));
  const double lmax = std::max(0.0, values(2));
  if (lmid <= kCollinearRatio * lmax) {
    // The line direction is the principal axis; any perpendicular is as good as another.
    out.normal = any_perpendicular(major.normalized());
    out.status = NormalStatus::kCollinear;
    return out;
  }
  out.normal = vec.normalized();
  out.ambiguity = lmid > 0.0 ? lmin / lmid : 1.0;
  if (refine) out.normal = quadric_normal(o, count, out.normal, major, lmin * m);
  const double sum = lmin + lmid + lmax;
  out.confidence = std::clamp(1.0 - 3.0 * lmin / sum, 0.0, 1.0);
  return out;
}

}  // namespace detail

namespace {

constexpr double kOutlierCos = 0.5;         // > 60° from the consensus
constexpr double kConsensusStrength = 0.7;  // λ_max / trace of Σ n_j n_jᵀ
constexpr double kQuickAgreement = 0.8;     // mean |n_i·n_j| above this: clearly no outlier

// Consensus of the neighbours' unoriented normals: the principal axis of Σ n_j n_jᵀ (sign
// free, so it runs before orientation). A PCA normal far from a strong consensus is an
// estimation outlier; its neighbours know the surface better than its own thin patch.
void replace_outliers(const KnnGraph& graph, std::size_t k, NormalResult& result) {
  const std::size_t n = result.status.size();
  const std::size_t stride = graph.k;
  // Read-only copies: every point sees the PCA result only, so the pass is order-free.
  const Eigen::Matrix3Xd pca = result.normals;
  const std::vector<NormalStatus> pca_status = result.status;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      const std::size_t i = graph.order.size() == n ? graph.order[s] : s;  // spatial order: cache-friendly
      if (pca_status[i] != NormalStatus::kOk) continue;
      const Eigen::Vector3d ni = pca.col(static_cast<Eigen::Index>(i));
      const std::uint32_t* nb = graph.indices.data() + i * stride;
      double agree = 0.0;
      for (std::size_t t = 0; t < k; ++t) agree += std::abs(ni.dot(pca.col(nb[t])));
      if (agree >= kQuickAgreement * static_cast<double>(k)) continue;
      Eigen::Matrix3d tensor = Eigen::Matrix3d::Zero();
      std::size_t used = 0;
      for (std::size_t t = 0; t < k; ++t) {
        if (pca_status[nb[t]] != NormalStatus::kOk) continue;
        const Eigen::Vector3d nj = pca.col(nb[t]);
        tensor += nj * nj.transpose();
        ++used;
      }
      if (used < 3) continue;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver;
      solver.computeDirect(tensor);
      const double trace = tensor.trace();
      const Eigen::Vector3d axis = solver.eigenvectors().col(2).normalized();
      if (!(solver.eigenvalues()(2) >= kConsensusStrength * trace) || !axis.allFinite()) continue;
      if (std::abs(axis.dot(ni)) >= kOutlierCos) continue;
      result.normals.col(static_cast<Eigen::Index>(i)) = axis;
      result.status[i] = NormalStatus::kOutlier;
    }
  });
}

// A set of point ids for one 2-ring at a time: open addressing, entries of older rings
// told apart by a generation stamp, so a reset costs nothing.
class RingSet {
 public:
  void reset(std::size_t capacity) {
    const std::size_t want = std::bit_ceil(2 * capacity + 1);
    if (id_.size() < want) {
      id_.assign(want, 0);
      gen_.assign(want, 0);
      current_ = 0;
    }
    mask_ = id_.size() - 1;
    if (++current_ == 0) {  // the stamp wrapped: forget everything once
      std::fill(gen_.begin(), gen_.end(), 0);
      current_ = 1;
    }
  }
  bool insert(std::uint32_t x) {
    std::size_t h = (std::size_t{x} * 2654435761u) & mask_;
    while (gen_[h] == current_) {
      if (id_[h] == x) return false;
      h = (h + 1) & mask_;
    }
    gen_[h] = current_;
    id_[h] = x;
    return true;
  }

 private:
  std::vector<std::uint32_t> id_, gen_;
  std::uint32_t current_ = 0;
  std::size_t mask_ = 0;
};

}  // namespace

NormalResult detail::estimate_on_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options,
                               const std::uint32_t* caller) {
  const std::size_t n = cloud.size();
  if (n < 3) {
    throw Error(ErrorCode::kInvalidArgument,
                "estimate_normals: need at least 3 points, got " + std::to_string(n));
  }
  if (graph.size() != n) {
    throw Error(ErrorCode::kInvalidArgument, "estimate_normals: kNN graph has " + std::to_string(graph.size()) +
                                                 " rows for " + std::to_string(n) + " points");
  }
  if (graph.k < 2 || options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "estimate_normals: k must be at least 2, got " +
                                                 std::to_string(std::min(graph.k, options.k)));
  }
  NormalResult result;
  result.normals.resize(3, static_cast<Eigen::Index>(n));
  result.confidence.assign(n, 0.0);
  result.status.assign(n, NormalStatus::kOk);
  report(options.progress, "pca", 0.0);
  // The first k entries of each row are the k-nearest graph (KnnGraph's prefix property).
  const std::size_t stride = graph.k;
  const std::size_t k = std::min(options.k, stride);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<std::uint32_t> ring;
      std::vector<std::uint64_t> keyed;
      RingSet seen;
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::size_t i = graph.order.size() == n ? graph.order[s] : s;  // spatial order: cache-friendly
        const auto pca = detail::pca_normal(cloud.positions, static_cast<std::uint32_t>(i),
                                            graph.indices.data() + i * stride, k, options.quadric_refine);
        auto best = pca;
        if (pca.status == NormalStatus::kOk && pca.ambiguity > detail::kAmbiguous) {
          // λ_min close to λ_mid: the patch is about as thin across one tangent direction
          // (e.g. a one-sided neighbourhood at an open boundary) as the noise is deep, so the
          // plane is ill-defined. The graph's 2-ring is wider; keep it if it is less ambiguous.
          // The ring's distinct points other than i, ascending by (caller) index: duplicates
          // dropped by a small hash set first, so only the ~k·k/3 distinct ones are sorted.
          ring.clear();
          seen.reset(k + k * k);
          const std::uint32_t* nb = graph.indices.data() + i * stride;
          auto add = [&](std::uint32_t x) {
            if (x != i && seen.insert(x)) ring.push_back(x);
          };
          for (std::size_t t = 0; t < k; ++t) {
            add(nb[t]);
            const std::uint32_t* nb2 = graph.indices.data() + std::size_t{nb[t]} * stride;
            for (std::size_t u = 0; u < k; ++u) add(nb2[u]);
          }
          if (caller != nullptr) {
            keyed.resize(ring.size());
            for (std::size_t t = 0; t < ring.size(); ++t) keyed[t] = std::uint64_t{caller[ring[t]]} << 32 | ring[t];
            std::sort(keyed.begin(), keyed.end());
            for (std::size_t t = 0; t < ring.size(); ++t) ring[t] = static_cast<std::uint32_t>(keyed[t]);
          } else {
            std::sort(ring.begin(), ring.end());
          }
          const auto wide = detail::pca_normal(cloud.positions, static_cast<std::uint32_t>(i), ring.data(), ring.size());
          if (wide.status == NormalStatus::kOk && wide.ambiguity < pca.ambiguity) best = wide;
        }
        result.normals.col(static_cast<Eigen::Index>(i)) = best.normal;
        result.confidence[i] = best.confidence;
        result.status[i] = best.status;
      }
    });
  });
  if (options.replace_outliers) detail::with_threads(options.threads, [&] { replace_outliers(graph, k, result); });
  for (NormalStatus s : result.status) {
    result.coincident += s == NormalStatus::kCoincident ? 1 : 0;
    result.collinear += s == NormalStatus::kCollinear ? 1 : 0;
    result.outliers += s == NormalStatus::kOutlier ? 1 : 0;
  }
  result.flagged = result.coincident + result.collinear + result.outliers;
  report(options.progress, "pca", 1.0);
  return result;
}

NormalResult estimate_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options) {
  return detail::estimate_on_graph(cloud, graph, options, nullptr);
}

NormalResult estimate_normals(const PointCloud& cloud, const NormalOptions& options) {
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument,
                "estimate_normals: k must be at least 2, got " + std::to_string(options.k));
  }
  if (cloud.size() < 3) {
    throw Error(ErrorCode::kInvalidArgument,
                "estimate_normals: need at least 3 points, got " + std::to_string(cloud.size()));
  }
  validate(cloud, "estimate_normals");
  report(options.progress, "knn", 0.0);
  const KnnIndex index(cloud.positions);
  const std::vector<std::uint32_t>& order = index.spatial_order();
  if (detail::is_identity(order)) {
    const KnnGraph graph = knn_graph(index, {.k = options.k, .threads = options.threads});
    report(options.progress, "knn", 1.0);
    return estimate_normals_with_graph(cloud, graph, options);
  }
  // Unsorted input: work on the spatially sorted copy, where a point's neighbours lie near
  // it in memory (the PCA gathers ~k of them per point; 2–3× less time on a shuffled
  // cloud), and map the results back. Same rows in the same order, ties by the caller's
  // indices: bit-identical to estimating on the cloud as given.
  const std::size_t n = cloud.size();
  const std::vector<std::uint32_t> rank = detail::inverse_permutation(order, options.threads);
  const KnnGraph graph = detail::knn_graph_relabelled(index, rank, {.k = options.k, .threads = options.threads});
  report(options.progress, "knn", 1.0);
  PointCloud sorted;
  sorted.positions = detail::permuted_columns(cloud.positions, order, options.threads);
  NormalResult sorted_result = detail::estimate_on_graph(sorted, graph, options, order.data());
  NormalResult result;
  result.normals.resize(3, static_cast<Eigen::Index>(n));
  result.confidence.resize(n);
  result.status.resize(n);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::uint32_t i = order[s];
        result.normals.col(i) = sorted_result.normals.col(static_cast<Eigen::Index>(s));
        result.confidence[i] = sorted_result.confidence[s];
        result.status[i] = sorted_result.status[s];
      }
    });
  });
  result.flagged = sorted_result.flagged;
  result.coincident = sorted_result.coincident;
  result.collinear = sorted_result.collinear;
  result.outliers = sorted_result.outliers;
  return result;
}

}  // namespace tessera
