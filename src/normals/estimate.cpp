// PCA normal estimation (DESIGN.md §1; dissertation §4.2, "minimise the variance of the
// dot products" = smallest principal axis of the neighbourhood covariance).

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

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

Eigen::Matrix3Xd copied_columns(const Eigen::Matrix3Xd& m, int threads) {
  Eigen::Matrix3Xd out(3, m.cols());
  with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<Eigen::Index>(0, m.cols(), 16384), [&](const tbb::blocked_range<Eigen::Index>& r) {
      out.middleCols(r.begin(), r.size()) = m.middleCols(r.begin(), r.size());
    });
  });
  return out;
}

Eigen::Vector3d any_perpendicular(const Eigen::Vector3d& dir) {
  Eigen::Index axis = 0;
  dir.cwiseAbs().minCoeff(&axis);
  return dir.cross(Eigen::Vector3d::Unit(axis)).normalized();
}

namespace {

// Smallest eigenpair of a symmetric 3×3 matrix without trigonometry: Newton on the
// characteristic polynomial from 0, which lies left of the smallest root of a PSD matrix
// (there q(λ) = det(λI − B) is increasing and concave, so the iterates climb monotonically
// onto λ_min; the first step is already ≈ det / c₁ ≈ λ_min when λ_min ≪ λ_mid), then the
// eigenvector as the longest cross product of two rows of B − λ_min·I. On a matrix scaled
// to unit trace. False when it does not converge quickly or the rows are (nearly) parallel
// (λ_min ≈ λ_mid); the caller then takes Eigen's solver.
bool newton_smallest(const Eigen::Matrix3d& cov, Eigen::Vector3d& vector, Eigen::Vector3d& values) {
  const double trace = cov(0, 0) + cov(1, 1) + cov(2, 2);
  if (!(trace > 0.0) || !std::isfinite(trace)) return false;
  const double inv = 1.0 / trace;
  const double a = cov(0, 0) * inv, b = cov(1, 1) * inv, c = cov(2, 2) * inv;
  const double d = cov(0, 1) * inv, e = cov(0, 2) * inv, f = cov(1, 2) * inv;
  // q(λ) = λ³ − c2 λ² + c1 λ − c0: trace, sum of principal 2×2 minors, determinant.
  const double c2 = a + b + c;
  const double m_ab = a * b - d * d, m_ac = a * c - e * e, m_bc = b * c - f * f;
  const double c1 = m_ab + m_ac + m_bc;
  const double c0 = a * m_bc - d * (d * c - e * f) + e * (d * f - e * b);
  double x = 0.0;
  bool converged = false;
  // Near the root the error after a step of size s is ≈ |q''/(2q')|·s² ≈ s²/c1 (c2 = 1,
  // x small): stop once that is below 1e-17, i.e. at rounding level of the unit trace.
  const double stop_sq = 1e-17 * c1;
  for (int it = 0; it < 24; ++it) {
    const double q = ((x - c2) * x + c1) * x - c0;
    const double dq = (3.0 * x - 2.0 * c2) * x + c1;
    if (!(dq > 0.0)) return false;
    const double step = q / dq;
    x -= step;
    if (step * step <= stop_sq) {
      converged = true;
      break;
    }
  }
  if (!converged || !std::isfinite(x)) return false;
  const Eigen::Vector3d r0(a - x, d, e), r1(d, b - x, f), r2(e, f, c - x);
  const Eigen::Vector3d x01 = r0.cross(r1), x02 = r0.cross(r2), x12 = r1.cross(r2);
  const double n01 = x01.squaredNorm(), n02 = x02.squaredNorm(), n12 = x12.squaredNorm();
  Eigen::Vector3d v = x01;
  double best = n01;
  if (n02 > best) {
    v = x02;
    best = n02;
  }
  if (n12 > best) {
    v = x12;
    best = n12;
  }
  // Rows nearly parallel: B − λ·I has rank ≤ 1 up to rounding, the eigenvector is not
  // determined by one cross product (λ_min ≈ λ_mid).
  if (!(best > 1e-20)) return false;
  v /= std::sqrt(best);
  // The other two roots from the deflated quadratic λ² − (c2 − x) λ + (c1 − x (c2 − x)).
  const double sum23 = c2 - x;
  const double prod23 = c1 - x * sum23;
  const double disc = std::max(0.0, sum23 * sum23 - 4.0 * prod23);
  const double top = 0.5 * (sum23 + std::sqrt(disc));
  const double mid = top > 0.0 ? prod23 / top : 0.0;  // not (sum − √disc)/2: no cancellation when mid ≪ top
  // A cheap validity check of the pair: residual ‖B v − λ v‖ against the matrix scale.
  const Eigen::Vector3d bv(a * v.x() + d * v.y() + e * v.z(), d * v.x() + b * v.y() + f * v.z(),
                           e * v.x() + f * v.y() + c * v.z());
  if (!((bv - x * v).squaredNorm() <= 1e-20 * top * top) || !(mid >= x - 1e-12)) return false;
  vector = v;
  values = Eigen::Vector3d(x, std::max(x, mid), top) * trace;
  return true;
}

}  // namespace

void smallest_eigenvector(const Eigen::Matrix3d& cov, Eigen::Vector3d& vector, Eigen::Vector3d& values,
                          bool& used_fallback, Eigen::Vector3d* major) {
  used_fallback = false;
  if (major == nullptr && newton_smallest(cov, vector, values)) return;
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

// Symmetric 3 × 3 (diagonal a, b, c; off-diagonal d = (0,1), e = (0,2), f = (1,2)): the
// adjugate (upper triangle, row-major 00 01 02 11 12 22) and the determinant.
struct Sym3 {
  double a, b, c, d, e, f;
};
inline double adjugate(const Sym3& m, double (&adj)[6]) {
  adj[0] = m.b * m.c - m.f * m.f;
  adj[1] = m.e * m.f - m.d * m.c;
  adj[2] = m.d * m.f - m.b * m.e;
  adj[3] = m.a * m.c - m.e * m.e;
  adj[4] = m.d * m.e - m.a * m.f;
  adj[5] = m.a * m.b - m.d * m.d;
  return m.a * adj[0] + m.d * adj[1] + m.e * adj[2];
}

// The three LDLᵀ pivots of a symmetric 3 × 3 in closed form (leading minors' ratios);
// false when one is not positive and finite.
inline bool pivots3(const Sym3& m, double det, double (&piv)[3]) {
  const double minor2 = m.a * m.b - m.d * m.d;
  piv[0] = m.a;
  piv[1] = minor2 / m.a;
  piv[2] = det / minor2;
  for (double p : piv) {
    if (!(p > 0.0) || !(p <= std::numeric_limits<double>::max())) return false;
  }
  return true;
}

// Solves the symmetric positive definite 6 × 6 system a·x = b (row-major a) by 3 × 3 blocks:
// the Schur complement S = A22 − A12ᵀA11⁻¹A12, each 3 × 3 inverted by its adjugate. Same
// arithmetic depth as two 3 × 3 solves with two divisions, instead of LDLᵀ's chain of six
// pivots (this solve was a third of the jet's time). Also returns bᵀa⁻¹b = b1ᵀA11⁻¹b1 +
// r2ᵀS⁻¹r2 (r2 = b2 − A12ᵀA11⁻¹b1), the part of Σz² a least-squares fit explains. The six
// LDLᵀ pivots (in unknown order) are those of A11 and of S: a tiny one means the samples
// cannot tell that unknown's monomial apart, so false (ill-conditioned) when a pivot is
// ≤ 1e-8 × the largest, or not positive and finite.
inline bool block_solve6(const double* a, const double* b, double* x, double& explained) {
  const Sym3 a11{a[0], a[7], a[14], a[1], a[2], a[8]};
  double adj11[6];
  const double det11 = adjugate(a11, adj11);
  double piv[6];
  double piv11[3];
  if (!pivots3(a11, det11, piv11)) return false;
  const double inv11 = 1.0 / det11;
  // A11⁻¹ rows (symmetric).
  const double i00 = adj11[0] * inv11, i01 = adj11[1] * inv11, i02 = adj11[2] * inv11;
  const double i11 = adj11[3] * inv11, i12 = adj11[4] * inv11, i22 = adj11[5] * inv11;
  // A12 (rows 0–2, columns 3–5) and G = A11⁻¹A12.
  double g[3][3];
  for (int j = 0; j < 3; ++j) {
    const double p0 = a[3 + j], p1 = a[9 + j], p2 = a[15 + j];
    g[0][j] = i00 * p0 + i01 * p1 + i02 * p2;
    g[1][j] = i01 * p0 + i11 * p1 + i12 * p2;
    g[2][j] = i02 * p0 + i12 * p1 + i22 * p2;
  }
  auto schur = [&](int r, int c) {
    return a[(3 + r) * 6 + 3 + c] - (a[3 + r] * g[0][c] + a[9 + r] * g[1][c] + a[15 + r] * g[2][c]);
  };
  const Sym3 s{schur(0, 0), schur(1, 1), schur(2, 2), schur(0, 1), schur(0, 2), schur(1, 2)};
  double adj_s[6];
  const double det_s = adjugate(s, adj_s);
  double piv_s[3];
  if (!pivots3(s, det_s, piv_s)) return false;
  for (int j = 0; j < 3; ++j) {
    piv[j] = piv11[j];
    piv[3 + j] = piv_s[j];
  }
  double piv_max = 0.0;
  for (double p : piv) piv_max = std::max(piv_max, p);
  for (double p : piv) {
    if (!(p > 1e-8 * piv_max)) return false;
  }
  const double h0 = i00 * b[0] + i01 * b[1] + i02 * b[2];
  const double h1 = i01 * b[0] + i11 * b[1] + i12 * b[2];
  const double h2 = i02 * b[0] + i12 * b[1] + i22 * b[2];
  double r2[3];
  for (int j = 0; j < 3; ++j) r2[j] = b[3 + j] - (a[3 + j] * h0 + a[9 + j] * h1 + a[15 + j] * h2);
  const double inv_s = 1.0 / det_s;
  x[3] = (adj_s[0] * r2[0] + adj_s[1] * r2[1] + adj_s[2] * r2[2]) * inv_s;
  x[4] = (adj_s[1] * r2[0] + adj_s[3] * r2[1] + adj_s[4] * r2[2]) * inv_s;
  x[5] = (adj_s[2] * r2[0] + adj_s[4] * r2[1] + adj_s[5] * r2[2]) * inv_s;
  for (int i = 0; i < 3; ++i) x[i] = (i == 0 ? h0 : i == 1 ? h1 : h2) - (g[i][0] * x[3] + g[i][1] * x[4] + g[i][2] * x[5]);
  explained = (b[0] * h0 + b[1] * h1 + b[2] * h2) + (r2[0] * x[3] + r2[1] * x[4] + r2[2] * x[5]);
  return true;
}

}  // namespace

bool solve_spd6(const std::array<double, 36>& a, const std::array<double, 6>& b, std::array<double, 6>& x) {
  double explained = 0.0;
  return block_solve6(a.data(), b.data(), x.data(), explained);
}

namespace {

// The jet's least-squares system, built from the moments of one neighbourhood.
struct JetSystem {
  double ata[36];
  double atb[6];
  double b_zz = 0.0;  // Σz², unit-size coordinates
  double inv2 = 0.0;  // 1 / (farthest offset)²: unit-size ← true squared lengths
  Eigen::Vector3d t1, t2;
};

// Order-2 jet (Cazals & Pouget 2003) in the PCA frame centred at the point:
// h(x, y) = f + d x + e y + a x² + b xy + c y² by least squares; the normal at the point is
// ∝ (−d, −e, 1). A plane fit tilts towards the side where the patch has more samples on a
// curved surface; the quadratic terms absorb that bias. The fit does not depend on the
// tangent axes chosen (the monomials of degree ≤ 2 span a rotation-invariant space), so
// `axis` (any direction off the normal) only fixes the frame. `offsets` holds `count`
// samples q − p padded by a zero sample to an even count. False when the fit cannot be set
// up (fewer than 9 samples, all at the point).
bool jet_system(const double* offsets, std::size_t count, const Eigen::Vector3d& normal, const Eigen::Vector3d& axis,
                JetSystem& js) {
  if (count < 9) return false;
  js.t1 = (axis - axis.dot(normal) * normal).normalized();
  js.t2 = normal.cross(js.t1);
  // The normal equations need only the moments Σ xⁱyʲ (i + j ≤ 4) and Σ z xⁱyʲ (i + j ≤ 2),
  // accumulated in one pass (two samples per step, one in each SIMD lane; the zero pad adds
  // nothing) instead of a 6 × 6 outer product per sample. Unscaled here; scaled to unit
  // size (the farthest sample at distance 1) afterwards, which keeps the system well scaled
  // for the pivot test.
  using A2 = Eigen::Array2d;
  const A2 u0(js.t1.x()), u1(js.t1.y()), u2(js.t1.z()), v0(js.t2.x()), v1(js.t2.y()), v2(js.t2.z());
  const A2 w0(normal.x()), w1(normal.y()), w2(normal.z());
  A2 r_sq = A2::Zero();
  A2 s_x = A2::Zero(), s_y = A2::Zero(), s_xx = A2::Zero(), s_xy = A2::Zero(), s_yy = A2::Zero();
  A2 s_xxx = A2::Zero(), s_xxy = A2::Zero(), s_xyy = A2::Zero(), s_yyy = A2::Zero();
  A2 s_xxxx = A2::Zero(), s_xxxy = A2::Zero(), s_xxyy = A2::Zero(), s_xyyy = A2::Zero(), s_yyyy = A2::Zero();
  A2 z_1 = A2::Zero(), z_x = A2::Zero(), z_y = A2::Zero(), z_xx = A2::Zero(), z_xy = A2::Zero(), z_yy = A2::Zero();
  A2 z_z = A2::Zero();
  for (std::size_t t = 0; t < count; t += 2) {
    const double* o = offsets + 3 * t;
    const A2 ox(o[0], o[3]), oy(o[1], o[4]), oz(o[2], o[5]);
    const A2 x = u0 * ox + u1 * oy + u2 * oz;
    const A2 y = v0 * ox + v1 * oy + v2 * oz;
    const A2 z = w0 * ox + w1 * oy + w2 * oz;
    const A2 xx = x * x, xy = x * y, yy = y * y, zz = z * z;
    r_sq = r_sq.max(xx + yy + zz);  // |q − p|² in the orthonormal frame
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
    z_z += zz;
  }
  const double scale_sq = r_sq.maxCoeff();
  if (!(scale_sq > 0.0)) return false;
  const double inv = 1.0 / std::sqrt(scale_sq);
  const double inv2 = inv * inv, inv3 = inv2 * inv, inv4 = inv2 * inv2;
  // A moment of degree g scales by inv^g.
  const double m_x = s_x.sum() * inv, m_y = s_y.sum() * inv;
  const double m_xx = s_xx.sum() * inv2, m_xy = s_xy.sum() * inv2, m_yy = s_yy.sum() * inv2;
  const double m_xxx = s_xxx.sum() * inv3, m_xxy = s_xxy.sum() * inv3, m_xyy = s_xyy.sum() * inv3,
               m_yyy = s_yyy.sum() * inv3;
  const double m_xxxx = s_xxxx.sum() * inv4, m_xxxy = s_xxxy.sum() * inv4, m_xxyy = s_xxyy.sum() * inv4,
               m_xyyy = s_xyyy.sum() * inv4, m_yyyy = s_yyyy.sum() * inv4;
  // The point itself is the sample (0, 0, 0): it adds only to the count.
  const double s_1 = static_cast<double>(count + 1);
  // Unknowns in order of degree: f, d, e, a, b, c (monomials 1, x, y, x², xy, y²).
  const double ata[36] = {
      s_1,  m_x,   m_y,   m_xx,   m_xy,   m_yy,    //
      m_x,  m_xx,  m_xy,  m_xxx,  m_xxy,  m_xyy,   //
      m_y,  m_xy,  m_yy,  m_xxy,  m_xyy,  m_yyy,   //
      m_xx, m_xxx, m_xxy, m_xxxx, m_xxxy, m_xxyy,  //
      m_xy, m_xxy, m_xyy, m_xxxy, m_xxyy, m_xyyy,  //
      m_yy, m_xyy, m_yyy, m_xxyy, m_xyyy, m_yyyy};
  std::copy(std::begin(ata), std::end(ata), js.ata);
  js.atb[0] = z_1.sum() * inv;
  js.atb[1] = z_x.sum() * inv2;
  js.atb[2] = z_y.sum() * inv2;
  js.atb[3] = z_xx.sum() * inv3;
  js.atb[4] = z_xy.sum() * inv3;
  js.atb[5] = z_yy.sum() * inv3;
  js.b_zz = z_z.sum() * inv2;
  js.inv2 = inv2;
  return true;
}

// The jet's normal from its system, or `normal` (the plane fit's) when the fit is
// ill-conditioned, does not remove most of `plane_residual`, or turns too far.
Eigen::Vector3d jet_normal(const JetSystem& js, const Eigen::Vector3d& normal, double plane_residual) {
  double coef[6];
  double explained = 0.0;
  // Ill-conditioned (samples nearly on a curve in the tangent plane): keep the plane fit.
  if (!block_solve6(js.ata, js.atb, coef, explained)) return normal;
  // Use the jet only where curvature, not noise, dominates the plane fit's residual: the
  // quadric must remove most of it. With noise the jet's 6 unknowns fit the noise and its
  // normal is worse than the plane's.
  const double quad_residual = std::max(0.0, js.b_zz - explained);
  if (!(quad_residual < kJetResidualShare * plane_residual * js.inv2)) return normal;
  // In unit-size coordinates the slopes d, e are dimensionless already.
  const Eigen::Vector3d refined = (normal - coef[1] * js.t1 - coef[2] * js.t2).normalized();
  if (!refined.allFinite() || refined.dot(normal) < kMaxRefineCos) return normal;
  return refined;
}

}  // namespace

Eigen::Vector3d quadric_normal(const double* offsets, std::size_t count, const Eigen::Vector3d& normal,
                               const Eigen::Vector3d& major, double plane_residual) {
  std::vector<double> padded(offsets, offsets + 3 * count);
  padded.resize(3 * (count + count % 2), 0.0);
  JetSystem js;
  if (!jet_system(padded.data(), count, normal, major, js)) return normal;
  return jet_normal(js, normal, plane_residual);
}

namespace {

// One point's PCA normal in stages (gather, eigen, jet), so that the caller can run two
// points' stages interleaved: their long dependency chains (Newton's divisions, the 6 × 6
// solve) then overlap in the core instead of running back to back. Reused across points.
struct PcaWork {
  std::vector<double> offsets;  // q − p, 3 × count, padded by a zero sample to an even count
  std::size_t count = 0;
  Eigen::Matrix3d cov;
  double m = 0.0;       // samples, the point included
  double lmin = 0.0;
  Eigen::Vector3d major;
  bool have_major = false;
  bool decided = false;  // coincident or collinear: status final, no jet
  PcaNormal out;
  JetSystem jet;

  // Gathered offsets and one pass of sums over them (the point itself contributes 0): they
  // are of the neighbourhood's size, so Σd and Σddᵀ lose nothing to the coordinates'
  // magnitude and the centring Σddᵀ − m·μμᵀ cancels only at the scale of the patch.
  void gather(const Eigen::Matrix3Xd& points, std::uint32_t self, const std::uint32_t* neighbours, std::size_t n) {
    count = n;
    offsets.resize(3 * (n + 1));
    double* o = offsets.data();
    const Eigen::Vector3d p = points.col(self);
    using A2 = Eigen::Array2d;  // two samples per step, one in each SIMD lane
    A2 ax = A2::Zero(), ay = A2::Zero(), az = A2::Zero(), axx = A2::Zero(), axy = A2::Zero(), axz = A2::Zero(),
       ayy = A2::Zero(), ayz = A2::Zero(), azz = A2::Zero();
    for (std::size_t t = 0; t < n; t += 2) {
      const Eigen::Vector3d da = points.col(neighbours[t]) - p;
      const Eigen::Vector3d db = t + 1 < n ? Eigen::Vector3d(points.col(neighbours[t + 1]) - p) : Eigen::Vector3d::Zero();
      double* q = o + 3 * t;
      q[0] = da.x();
      q[1] = da.y();
      q[2] = da.z();
      q[3] = db.x();
      q[4] = db.y();
      q[5] = db.z();
      const A2 x(da.x(), db.x()), y(da.y(), db.y()), z(da.z(), db.z());
      ax += x;
      ay += y;
      az += z;
      axx += x * x;
      axy += x * y;
      axz += x * z;
      ayy += y * y;
      ayz += y * z;
      azz += z * z;
    }
    const double sx = ax.sum(), sy = ay.sum(), sz = az.sum();
    m = static_cast<double>(n + 1);
    const double inv_m = 1.0 / m;
    const double mx = sx * inv_m, my = sy * inv_m, mz = sz * inv_m;
    // Centred sums m·Σ.
    const double xx = axx.sum() - sx * mx, xy = axy.sum() - sx * my, xz = axz.sum() - sx * mz;
    const double yy = ayy.sum() - sy * my, yz = ayz.sum() - sy * mz, zz = azz.sum() - sz * mz;
    cov << xx, xy, xz, xy, yy, yz, xz, yz, zz;
    cov *= inv_m;
    out.normal = Eigen::Vector3d::UnitZ();
    out.confidence = 0.0;
    out.status = NormalStatus::kOk;
    out.ambiguity = 0.0;
    have_major = false;
    decided = false;
    // Coincident: the spread is at rounding level of the coordinates.
    const double coord = 1.0 + p.cwiseAbs().maxCoeff();
    if (!((xx + yy + zz) * inv_m > (1e-12 * coord) * (1e-12 * coord))) {
      out.normal = Eigen::Vector3d::UnitZ();
      out.status = NormalStatus::kCoincident;
      decided = true;
    }
  }

  void eigen() {
    if (decided) return;
    Eigen::Vector3d vec, values;
    if (!newton_smallest(cov, vec, values)) {
      bool fallback = false;
      smallest_eigenvector(cov, vec, values, fallback, &major);
      have_major = true;
    }
    lmin = std::max(0.0, values(0));
    const double lmid = std::max(0.0, values(1));
    const double lmax = std::max(0.0, values(2));
    if (lmid <= kCollinearRatio * lmax) {
      // The line direction is the principal axis; any perpendicular is as good as another.
      if (!have_major) {
        bool fallback = false;
        smallest_eigenvector(cov, vec, values, fallback, &major);
        have_major = true;
      }
      out.normal = any_perpendicular(major.normalized());
      out.status = NormalStatus::kCollinear;
      decided = true;
      return;
    }
    out.normal = have_major ? vec.normalized() : vec;  // Newton's vector is unit already
    out.ambiguity = lmid > 0.0 ? lmin / lmid : 1.0;
    out.confidence = std::clamp(1.0 - 3.0 * lmin / (lmin + lmid + lmax), 0.0, 1.0);
  }

  bool wants_jet(double max_ambiguity) const { return !decided && out.ambiguity <= max_ambiguity; }

  // Sets up the jet; the frame's first axis is Eigen's major axis when at hand, else the
  // coordinate axis farthest from the normal (any will do, see jet_system).
  bool jet_setup() {
    Eigen::Index axis = 0;
    out.normal.cwiseAbs().minCoeff(&axis);
    return jet_system(offsets.data(), count, out.normal, have_major ? major : Eigen::Vector3d::Unit(axis), jet);
  }
  void jet_apply() { out.normal = jet_normal(jet, out.normal, lmin * m); }
};

}  // namespace

PcaNormal pca_normal(const Eigen::Matrix3Xd& points, std::uint32_t self, const std::uint32_t* neighbours,
                     std::size_t count, bool refine, double refine_max_ambiguity) {
  PcaWork w;
  w.gather(points, self, neighbours, count);
  w.eigen();
  if (refine && w.wants_jet(refine_max_ambiguity) && w.jet_setup()) w.jet_apply();
  return w.out;
}

}  // namespace detail

namespace {

// Points estimated side by side (see estimate_on_graph).
constexpr std::size_t kInterleave = 2;
// The neighbours' positions of the point this many ahead are prefetched: on a 1M cloud the
// positions (24 MB) do not fit the cache, and the gathers at Morton-order jumps wait for
// memory (about 5% of the stage on the 1M sorted torus; 4 and 16 ahead measured no better).
constexpr std::size_t kPrefetchAhead = 8;

constexpr double kOutlierCos = 0.5;         // > 60° from the consensus
constexpr double kConsensusStrength = 0.7;  // λ_max / trace of Σ n_j n_jᵀ
constexpr double kQuickAgreement = 0.8;     // mean |n_i·n_j| above this: clearly no outlier

// Consensus of the neighbours' unoriented normals: the principal axis of Σ n_j n_jᵀ (sign
// free, so it runs before orientation). A PCA normal far from a strong consensus is an
// estimation outlier; its neighbours know the surface better than its own thin patch.
void replace_outliers(const KnnGraph& graph, std::size_t k, NormalResult& result) {
  const std::size_t n = result.status.size();
  const std::size_t stride = graph.k;
  // Every point sees the PCA result only, so the pass is order-free: the (rare)
  // replacements are collected per thread and written after the parallel pass.
  const Eigen::Matrix3Xd& pca = result.normals;
  const std::vector<NormalStatus>& pca_status = result.status;
  tbb::enumerable_thread_specific<std::vector<std::pair<std::uint32_t, Eigen::Vector3d>>> found;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    auto& mine = found.local();
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      if (const std::size_t ahead = s + kPrefetchAhead; ahead < r.end()) {  // as in estimate_on_graph
        const std::uint32_t* nb = graph.indices.data() + (graph.order.size() == n ? graph.order[ahead] : ahead) * stride;
        for (std::size_t t = 0; t < k; ++t) __builtin_prefetch(pca.col(nb[t]).data());
      }
      const std::size_t i = graph.order.size() == n ? graph.order[s] : s;  // spatial order: cache-friendly
      if (pca_status[i] != NormalStatus::kOk) continue;
      const Eigen::Vector3d ni = pca.col(static_cast<Eigen::Index>(i));
      const std::uint32_t* nb = graph.indices.data() + i * stride;
      // Two neighbours per step, one in each SIMD lane, without an early exit (a branch per
      // step costs more than the few steps it could save).
      const double bar = kQuickAgreement * static_cast<double>(k);
      const Eigen::Array2d nx(ni.x()), ny(ni.y()), nz(ni.z());
      Eigen::Array2d sum2 = Eigen::Array2d::Zero();
      std::size_t t = 0;
      for (; t + 1 < k; t += 2) {
        const double* a = pca.col(nb[t]).data();
        const double* b = pca.col(nb[t + 1]).data();
        sum2 += (nx * Eigen::Array2d(a[0], b[0]) + ny * Eigen::Array2d(a[1], b[1]) + nz * Eigen::Array2d(a[2], b[2])).abs();
      }
      double agree = sum2.sum();
      if (t < k) agree += std::abs(ni.dot(pca.col(nb[t])));
      if (agree >= bar) continue;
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
      mine.emplace_back(static_cast<std::uint32_t>(i), axis);
    }
  });
  for (const auto& list : found) {
    for (const auto& [i, axis] : list) {
      result.normals.col(static_cast<Eigen::Index>(i)) = axis;
      result.status[i] = NormalStatus::kOutlier;
    }
  }
}


// A set of point ids for one 2-ring at a time: open addressing, entries of older rings
// told apart by a generation stamp kept in the same 64-bit slot, so a reset costs nothing.
class RingSet {
 public:
  void reset(std::size_t capacity) {
    const std::size_t want = std::bit_ceil(2 * capacity + 1);
    if (slot_.size() < want) {
      slot_.assign(want, 0);
      current_ = 0;
    }
    mask_ = slot_.size() - 1;
    if (++current_ == 0) {  // the stamp wrapped: forget everything once
      std::fill(slot_.begin(), slot_.end(), 0);
      current_ = 1;
    }
  }
  /// True when x was not in the set yet. The probe loop stops at once at an empty slot or
  /// at x itself (the table is at most half full), so the caller can append without a
  /// data-dependent branch.
  bool insert(std::uint32_t x) {
    const std::uint64_t entry = std::uint64_t{current_} << 32 | x;
    std::size_t h = (std::size_t{x} * 2654435761u) & mask_;
    while ((slot_[h] >> 32) == current_ && slot_[h] != entry) h = (h + 1) & mask_;
    const bool fresh = slot_[h] != entry;
    slot_[h] = entry;
    return fresh;
  }

 private:
  std::vector<std::uint64_t> slot_;
  std::uint32_t current_ = 0;
  std::size_t mask_ = 0;
};

}  // namespace

NormalResult detail::estimate_on_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options) {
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
  // Every entry is written below; zero (kOk, 0.0) pages faulted in on all threads first.
  resize_fresh(result.confidence, n, options.threads);
  resize_fresh(result.status, n, options.threads);
  report(options.progress, "pca", 0.0);
  // The first k entries of each row are the k-nearest graph (KnnGraph's prefix property).
  const std::size_t stride = graph.k;
  const std::size_t k = std::min(options.k, stride);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<std::uint32_t> ring;
      RingSet seen;
      detail::PcaWork work[kInterleave], wide;
      auto row = [&](std::size_t i) { return graph.indices.data() + i * stride; };
      // The 2-ring refit of one point whose plane is ambiguous, then its result stored.
      auto finish = [&](std::size_t i, detail::PcaWork& w) {
        PcaNormal best = w.out;
        if (best.status == NormalStatus::kOk && best.ambiguity > detail::kAmbiguous) {
          // λ_min close to λ_mid: the patch is about as thin across one tangent direction
          // (e.g. a one-sided neighbourhood at an open boundary) as the noise is deep, so the
          // plane is ill-defined. The graph's 2-ring is wider; keep it if it is less ambiguous.
          // The ring's distinct points other than i in order of first appearance along the
          // rows (duplicates dropped by a small hash set): the rows list the same points in
          // the same order however the cloud is labelled (knn_graph_relabelled breaks ties
          // by the caller's indices), so the sums run in the same order on a permuted copy.
          ring.resize(k + k * k);
          std::size_t size = 0;
          seen.reset(k + k * k);
          auto add = [&](std::uint32_t x) {
            const bool fresh = seen.insert(x);
            ring[size] = x;
            size += fresh && x != i ? 1 : 0;
          };
          const std::uint32_t* nb = row(i);
          for (std::size_t t = 0; t < k; ++t) {
            add(nb[t]);
            const std::uint32_t* nb2 = row(nb[t]);
            for (std::size_t u = 0; u < k; ++u) add(nb2[u]);
          }
          wide.gather(cloud.positions, static_cast<std::uint32_t>(i), ring.data(), size);
          wide.eigen();
          if (wide.out.status == NormalStatus::kOk && wide.out.ambiguity < best.ambiguity) {
            best = wide.out;
          } else if (options.quadric_refine && w.jet_setup()) {
            // The jet was left out while the 2-ring might replace this estimate.
            w.jet_apply();
            best = w.out;
          }
        }
        result.normals.col(static_cast<Eigen::Index>(i)) = best.normal;
        result.confidence[i] = best.confidence;
        result.status[i] = best.status;
      };
      // Two points at a time, stage by stage: each point's arithmetic is exactly
      // detail::pca_normal's, only the two independent chains are interleaved.
      for (std::size_t s = r.begin(); s < r.end(); s += kInterleave) {
        const std::size_t lanes = std::min(kInterleave, r.end() - s);
        std::size_t ids[kInterleave] = {};
        if (const std::size_t ahead = s + kPrefetchAhead; ahead < r.end()) {
          const std::size_t a = graph.order.size() == n ? graph.order[ahead] : ahead;
          const std::uint32_t* nb = row(a);
          for (std::size_t t = 0; t < k; ++t) __builtin_prefetch(cloud.positions.col(nb[t]).data());
        }
        for (std::size_t l = 0; l < lanes; ++l) {
          ids[l] = graph.order.size() == n ? graph.order[s + l] : s + l;  // spatial order: cache-friendly
          work[l].gather(cloud.positions, static_cast<std::uint32_t>(ids[l]), row(ids[l]), k);
        }
        for (std::size_t l = 0; l < lanes; ++l) work[l].eigen();
        bool jet[kInterleave] = {};
        for (std::size_t l = 0; l < lanes; ++l) {
          jet[l] = options.quadric_refine && work[l].wants_jet(detail::kAmbiguous) && work[l].jet_setup();
        }
        for (std::size_t l = 0; l < lanes; ++l) {
          if (jet[l]) work[l].jet_apply();
        }
        for (std::size_t l = 0; l < lanes; ++l) finish(ids[l], work[l]);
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

NormalResult detail::map_back(const NormalResult& sorted_result, const std::vector<std::uint32_t>& order, int threads) {
  const std::size_t n = order.size();
  NormalResult result;
  result.normals.resize(3, static_cast<Eigen::Index>(n));
  result.confidence.resize(n);
  result.status.resize(n);
  detail::with_threads(threads, [&] {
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


NormalResult estimate_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const NormalOptions& options) {
  const std::size_t n = cloud.size();
  const std::size_t k = std::min(options.k, graph.k);
  if (n < 3 || graph.size() != n || k < 2 || graph.order.size() != n || detail::is_identity(graph.order)) {
    return detail::estimate_on_graph(cloud, graph, options);  // (it throws on bad input)
  }
  // The cloud is not in the graph's spatial order: on a shuffled cloud each point's ~k
  // neighbours lie anywhere in memory, and the gathers (here, in the 2-ring and in the
  // outlier pass) miss the cache about every time (half the stage's time on a shuffled
  // 200k torus). So estimate on a copy in spatial order with the graph's first k columns
  // relabelled, and map back: the rows list the same points in the same order, so the
  // result is bit-identical (see estimate_on_graph).
  const std::vector<std::uint32_t>& order = graph.order;
  const std::vector<std::uint32_t> rank = detail::inverse_permutation(order, options.threads);
  KnnGraph sorted_graph;
  sorted_graph.k = k;
  sorted_graph.indices.resize(n * k);
  const std::size_t stride = graph.k;
  PointCloud sorted;
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t s = r.begin(); s != r.end(); ++s) {
        const std::uint32_t* row = graph.indices.data() + std::size_t{order[s]} * stride;
        std::uint32_t* out = sorted_graph.indices.data() + s * k;
        for (std::size_t t = 0; t < k; ++t) out[t] = rank[row[t]];
      }
    });
  });
  sorted.positions = detail::permuted_columns(cloud.positions, order, options.threads);
  NormalOptions sorted_options = options;
  sorted_options.k = k;
  const NormalResult sorted_result = detail::estimate_on_graph(sorted, sorted_graph, sorted_options);
  return detail::map_back(sorted_result, order, options.threads);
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
  // Only the graph is wanted, not an index: the grid kNN works from the points and their
  // spatial order, so the index's copy and sorted copy of the points are skipped (a
  // KnnIndex is built only if the grid declines the cloud), and the graph keeps no
  // distances (nothing here reads them).
  const std::vector<std::uint32_t> order = spatial_order(cloud.positions, options.threads);
  const KnnGraphOptions graph_options{.k = options.k, .threads = options.threads, .distances = false};
  if (detail::is_identity(order)) {
    const KnnGraph graph = detail::knn_graph_relabelled(cloud.positions, order, order, graph_options);
    report(options.progress, "knn", 1.0);
    return detail::estimate_on_graph(cloud, graph, options);
  }
  // Unsorted input: work on the spatially sorted copy, where a point's neighbours lie near
  // it in memory (the PCA gathers ~k of them per point; 2–3× less time on a shuffled
  // cloud), and map the results back. Same rows in the same order, ties by the caller's
  // indices: bit-identical to estimating on the cloud as given.
  const std::vector<std::uint32_t> rank = detail::inverse_permutation(order, options.threads);
  const KnnGraph graph = detail::knn_graph_relabelled(cloud.positions, order, rank, graph_options);
  report(options.progress, "knn", 1.0);
  PointCloud sorted;
  sorted.positions = detail::permuted_columns(cloud.positions, order, options.threads);
  return detail::map_back(detail::estimate_on_graph(sorted, graph, options), order, options.threads);
}

}  // namespace tessera
