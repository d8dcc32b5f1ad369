// PCA normals on small hand-made neighbourhoods with exact answers, degeneracies, errors.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <random>

#include "normals/analytic.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"

namespace tessera {
namespace {

PointCloud cloud_of(const std::vector<Eigen::Vector3d>& pts) {
  PointCloud c;
  c.positions.resize(3, static_cast<Eigen::Index>(pts.size()));
  for (std::size_t i = 0; i < pts.size(); ++i) c.positions.col(static_cast<Eigen::Index>(i)) = pts[i];
  return c;
}

TEST(PcaNormal, PlanarGridGivesExactNormalAndFullConfidence) {
  // A 5×5 grid on the plane through o spanned by a, b: normal ±(a×b), λ_min = 0.
  const Eigen::Vector3d o(10.0, -3.0, 7.0), a = Eigen::Vector3d(1, 2, 0).normalized(),
                        b = Eigen::Vector3d(-2, 1, 3).normalized();
  const Eigen::Vector3d bb = (b - b.dot(a) * a).normalized();
  std::vector<Eigen::Vector3d> pts;
  for (int i = -2; i <= 2; ++i)
    for (int j = -2; j <= 2; ++j) pts.push_back(o + 0.1 * i * a + 0.07 * j * bb);
  const auto res = estimate_normals(cloud_of(pts), {.k = 24, .threads = 1, .progress = {}});
  const Eigen::Vector3d truth = a.cross(bb).normalized();
  for (Eigen::Index i = 0; i < res.normals.cols(); ++i) {
    EXPECT_NEAR(std::abs(res.normals.col(i).dot(truth)), 1.0, 1e-12);
    EXPECT_NEAR(res.confidence[static_cast<std::size_t>(i)], 1.0, 1e-12);
    EXPECT_EQ(res.status[static_cast<std::size_t>(i)], NormalStatus::kOk);
  }
  EXPECT_EQ(res.flagged, 0u);
}

TEST(PcaNormal, ConfidenceMatchesEigenvaluesOfAHandMadeCross) {
  // Centre + (±a,0,0), (0,±b,0), (0,0,±c): covariance diag(2a², 2b², 2c²)/7 exactly.
  const double a = 3.0, b = 2.0, c = 0.5;
  const std::vector<Eigen::Vector3d> pts = {{0, 0, 0},  {a, 0, 0},  {-a, 0, 0}, {0, b, 0},
                                            {0, -b, 0}, {0, 0, c}, {0, 0, -c}};
  std::vector<std::uint32_t> nb = {1, 2, 3, 4, 5, 6};
  const auto pca = detail::pca_normal(cloud_of(pts).positions, 0, nb.data(), nb.size());
  EXPECT_NEAR(std::abs(pca.normal.z()), 1.0, 1e-14);
  const double expected = 1.0 - 3.0 * c * c / (a * a + b * b + c * c);
  EXPECT_NEAR(pca.confidence, expected, 1e-14);
}

TEST(PcaNormal, CoincidentNeighboursAreFlaggedNotNaN) {
  std::vector<Eigen::Vector3d> pts(6, Eigen::Vector3d(1.5, 2.5, -0.5));
  pts.push_back({5, 5, 5});
  pts.push_back({5, 6, 5});
  pts.push_back({6, 5, 5});
  const auto res = estimate_normals(cloud_of(pts), {.k = 4, .threads = 1, .progress = {}});
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(res.status[i], NormalStatus::kCoincident) << i;
    EXPECT_EQ(res.confidence[i], 0.0);
    EXPECT_EQ(res.normals.col(static_cast<Eigen::Index>(i)), Eigen::Vector3d::UnitZ());
  }
  EXPECT_EQ(res.coincident, 6u);
  EXPECT_TRUE(res.normals.allFinite());
}

TEST(PcaNormal, CollinearNeighboursGetAPerpendicularAndAFlag) {
  const Eigen::Vector3d dir = Eigen::Vector3d(1, -2, 0.5).normalized();
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < 20; ++i) pts.push_back(Eigen::Vector3d(0.3, 0.1, -2) + 0.01 * i * dir);
  const auto res = estimate_normals(cloud_of(pts), {.k = 6, .threads = 2, .progress = {}});
  EXPECT_EQ(res.collinear, 20u);
  EXPECT_EQ(res.flagged, 20u);
  for (Eigen::Index i = 0; i < 20; ++i) {
    EXPECT_NEAR(res.normals.col(i).norm(), 1.0, 1e-12);
    EXPECT_NEAR(res.normals.col(i).dot(dir), 0.0, 1e-9);
    EXPECT_EQ(res.confidence[static_cast<std::size_t>(i)], 0.0);
  }
}

TEST(PcaNormal, ClosedFormEigenvectorMatchesIterativeSolver) {
  // Random rotations of diag(λ) including nearly planar, nearly isotropic-in-plane and
  // large-offset-free cases; compare the smallest eigenvector with the QR-iterative solver.
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-1, 1);
  const double spectra[][3] = {{1e-12, 1, 1}, {1e-6, 0.5, 1}, {0.1, 0.5, 1}, {1e-9, 1, 1 + 1e-9},
                               {0.3, 0.3 + 1e-7, 1}, {1e-15, 1e-3, 1}};
  int fallbacks = 0;
  for (const auto& sp : spectra) {
    for (int trial = 0; trial < 200; ++trial) {
      const Eigen::Matrix3d q = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
      const Eigen::Matrix3d cov = q * Eigen::Vector3d(sp[0], sp[1], sp[2]).asDiagonal() * q.transpose();
      Eigen::Vector3d v, vals;
      bool fb = false;
      detail::smallest_eigenvector(cov, v, vals, fb);
      fallbacks += fb ? 1 : 0;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> ref(cov);
      const double gap = (sp[1] - sp[0]) / sp[2];
      // Eigenvector error ≲ ε / relative gap.
      EXPECT_NEAR(std::abs(v.dot(ref.eigenvectors().col(0))), 1.0, 1e-12 / (gap * gap) + 1e-13)
          << sp[0] << " " << sp[1] << " " << sp[2];
      EXPECT_NEAR(std::abs(v.dot(q.col(0))), 1.0, 1e-12 / (gap * gap) + 1e-13);
    }
  }
  std::printf("[normals] closed-form fallbacks: %d of 1200\n", fallbacks);
}

TEST(PcaNormal, Spd6SolverMatchesEigenLdltAndRejectsSingular) {
  // Random well-conditioned SPD systems (seed 7): same solution as Eigen's pivoted LDLT.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::Matrix<double, 6, 6> g;
    for (int i = 0; i < 36; ++i) g(i / 6, i % 6) = u(rng);
    const Eigen::Matrix<double, 6, 6> a = g * g.transpose() + 0.1 * Eigen::Matrix<double, 6, 6>::Identity();
    Eigen::Matrix<double, 6, 1> b;
    for (int i = 0; i < 6; ++i) b(i) = u(rng);
    std::array<double, 36> am{};
    std::array<double, 6> bm{}, x{};
    for (int i = 0; i < 36; ++i) am[static_cast<std::size_t>(i)] = a(i / 6, i % 6);
    for (int i = 0; i < 6; ++i) bm[static_cast<std::size_t>(i)] = b(i);
    ASSERT_TRUE(detail::solve_spd6(am, bm, x));
    const Eigen::Matrix<double, 6, 1> ref = a.ldlt().solve(b);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(x[static_cast<std::size_t>(i)], ref(i), 1e-9 * (1.0 + ref.norm()));
  }
  // Rank 5 (two equal columns/rows): rejected, not a huge garbage solution.
  Eigen::Matrix<double, 6, 6> g;
  for (int i = 0; i < 36; ++i) g(i / 6, i % 6) = u(rng);
  g.row(5) = g.row(2);
  const Eigen::Matrix<double, 6, 6> a = g * g.transpose();
  std::array<double, 36> am{};
  std::array<double, 6> bm{1, 2, 3, 4, 5, 6}, x{};
  for (int i = 0; i < 36; ++i) am[static_cast<std::size_t>(i)] = a(i / 6, i % 6);
  EXPECT_FALSE(detail::solve_spd6(am, bm, x));
}

TEST(PcaNormal, QuadricNormalIsExactOnAQuadricHeightField) {
  // Samples of h(x, y) = 0.05 + 0.2x − 0.1y + 0.8x² − 0.5xy + 0.3y² in a rotated frame (seed
  // 11). The jet reproduces h exactly, so its normal at the origin is ∝ (−0.2, 0.1, 1) in
  // that frame whatever (slightly wrong) plane-fit normal it starts from.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const Eigen::Matrix3d q = Eigen::Quaterniond(0.3, -0.5, 0.7, 0.2).normalized().toRotationMatrix();
  auto h = [](double x, double y) { return 0.05 + 0.2 * x - 0.1 * y + 0.8 * x * x - 0.5 * x * y + 0.3 * y * y; };
  // The self point is the frame origin; it must lie on the surface: shift so h(0,0) = 0.
  std::vector<double> offsets;
  for (int t = 0; t < 20; ++t) {
    const double x = 0.1 * u(rng), y = 0.1 * u(rng);
    const Eigen::Vector3d local(x, y, h(x, y) - h(0, 0));
    const Eigen::Vector3d world = q * local;
    offsets.insert(offsets.end(), {world.x(), world.y(), world.z()});
  }
  const Eigen::Vector3d truth = (q * Eigen::Vector3d(-0.2, 0.1, 1.0)).normalized();
  // Start from the plane-fit-like normal (13° from the truth), a major axis not in its plane.
  const Eigen::Vector3d start = (q * Eigen::Vector3d(0.0, 0.0, 1.0)).normalized();
  const Eigen::Vector3d major = q * Eigen::Vector3d(1.0, 0.05, 0.02);
  const Eigen::Vector3d got = detail::quadric_normal(offsets.data(), 20, start, major, 1.0);
  // The start normal's tangent plane is the height field's base plane (the major axis only
  // turns x, y within it), so the fit is exact up to rounding.
  EXPECT_LT((got - truth).norm(), 1e-9) << got.transpose() << " vs " << truth.transpose();
  // With a plane residual that the jet cannot beat by 4×, the plane normal is kept.
  EXPECT_EQ(detail::quadric_normal(offsets.data(), 20, start, major, 0.0), start);
  // Too few samples: kept.
  EXPECT_EQ(detail::quadric_normal(offsets.data(), 8, start, major, 1.0), start);
}

TEST(PcaNormal, NewtonEigenpairMatchesEigenOnNeighbourhoodCovariances) {
  // Covariances of 16 random points (seed 23) stretched along random axes by random
  // factors (down to 1e-9 across, 1e-2.7 along the middle axis: nearly collinear), against
  // Eigen's iterative solver. A characteristic-polynomial method loses accuracy on the small
  // eigenvalues there; the bounds are 4× below what Eigen's closed form (the method used
  // before) reaches on the same set: 4.4e-11 × trace, sin θ 3.8e-5.
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1, 1);
  std::uniform_real_distribution<double> expo(-9, 0);
  int fallbacks = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const Eigen::Matrix3d q = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    const Eigen::Vector3d stretch(1.0, std::pow(10.0, 0.3 * expo(rng)), std::pow(10.0, expo(rng)));
    Eigen::Matrix3Xd pts(3, 16);
    for (int j = 0; j < 16; ++j) pts.col(j) = q * stretch.cwiseProduct(Eigen::Vector3d(u(rng), u(rng), u(rng)));
    const Eigen::Vector3d mean = pts.rowwise().mean();
    const Eigen::Matrix3Xd centred = pts.colwise() - mean;
    const Eigen::Matrix3d cov = centred * centred.transpose() / 16.0;
    Eigen::Vector3d v, vals;
    bool fb = false;
    detail::smallest_eigenvector(cov, v, vals, fb);
    fallbacks += fb ? 1 : 0;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> ref(cov);
    const Eigen::Vector3d rv = ref.eigenvalues();
    const double trace = cov.trace();
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(vals(i), rv(i), 1e-11 * trace) << trial;
    const double sin = v.cross(ref.eigenvectors().col(0)).norm();  // (1 − cos² would round away 1e-8)
    EXPECT_LT(sin, 1e-5) << trial;
    // Where the patch is a patch (middle axis ≥ 1% of the trace), to rounding.
    if (rv(1) >= 0.01 * trace) {
      EXPECT_LT(sin, 1e-12) << trial;
    }
    EXPECT_NEAR(v.norm(), 1.0, 1e-14);
  }
  std::printf("[normals] iterative fallbacks on neighbourhood covariances: %d of 2000\n", fallbacks);
}

// The estimation loop runs two points side by side, stage by stage, on a sorted copy when
// the cloud is not in the graph's order: every point must get exactly what pca_normal
// alone gives it (where no 2-ring is taken), for any thread count and either path.
TEST(PcaNormal, InterleavedSortedEstimationEqualsThePerPointFunction) {
  for (double noise : {0.0, 0.004}) {
    const auto truth = test::analytic_cloud(test::Analytic::kHemisphere, 6001, 29, noise);  // odd: a lone last point
    std::vector<std::uint32_t> perm(truth.size());
    std::iota(perm.begin(), perm.end(), 0u);
    std::shuffle(perm.begin(), perm.end(), std::mt19937_64(31));  // seed 31
    PointCloud in;
    in.positions.resize(3, static_cast<Eigen::Index>(perm.size()));
    for (std::size_t i = 0; i < perm.size(); ++i) in.positions.col(static_cast<Eigen::Index>(i)) = truth.positions.col(perm[i]);
    const KnnIndex index(in.positions);
    const KnnGraph graph = knn_graph(index, {.k = 15, .threads = 1});
    const NormalOptions plain{.k = 15, .threads = 1, .progress = {}, .replace_outliers = false};
    // In place, in the graph's visiting order (no sorted copy) …
    const auto in_place = detail::estimate_on_graph(in, graph, plain);
    std::size_t compared = 0, ring = 0;
    for (std::uint32_t i = 0; i < in.size(); ++i) {
      const auto one = detail::pca_normal(in.positions, i, graph.indices.data() + std::size_t{i} * graph.k, 15, true);
      if (one.ambiguity > detail::kAmbiguous) {
        ++ring;
        continue;
      }
      ++compared;
      ASSERT_EQ(in_place.normals.col(i), one.normal) << i;
      ASSERT_EQ(in_place.confidence[i], one.confidence) << i;
      ASSERT_EQ(in_place.status[i], one.status) << i;
    }
    EXPECT_GT(compared, in.size() / 2);
    if (noise > 0.0) {
      EXPECT_GT(ring, 0u);  // the 2-ring path is exercised too
    }
    // … equals the sorted copy, for 1 and 2 threads, with and without the outlier pass.
    for (bool outliers : {false, true}) {
      NormalOptions options = plain;
      options.replace_outliers = outliers;
      const auto reference = detail::estimate_on_graph(in, graph, options);
      for (int threads : {1, 2}) {
        options.threads = threads;
        const auto sorted = estimate_normals_with_graph(in, graph, options);
        EXPECT_EQ(sorted.normals, reference.normals) << noise << " threads " << threads;
        EXPECT_EQ(sorted.confidence, reference.confidence);
        EXPECT_EQ(sorted.status, reference.status);
        EXPECT_EQ(sorted.outliers, reference.outliers);
      }
    }
    std::printf("[normals] hemisphere noise %.3f: %zu points equal to pca_normal, %zu took the 2-ring\n", noise, compared, ring);
  }
}

// estimate_normals builds its graph without an index (and without distances): equal bit
// for bit to estimating on knn_graph of a KnnIndex, on a cloud already in Morton order (no
// sorted copy) and on a shuffled one whose far outliers make the grid decline it (the
// kd-tree path), for 1 and 2 threads.
TEST(PcaNormal, EstimateNormalsEqualsTheIndexGraphPath) {
  std::mt19937_64 rng(37);  // seed 37
  std::normal_distribution<double> gauss(0.0, 1.0);
  Eigen::Matrix3Xd sphere(3, 8000);
  for (Eigen::Index j = 0; j < sphere.cols(); ++j) {
    Eigen::Vector3d v(gauss(rng), gauss(rng), gauss(rng));
    sphere.col(j) = v.normalized() * (1.0 + 0.003 * gauss(rng));
  }
  PointCloud sorted;
  const auto order = spatial_order(sphere, 1);
  sorted.positions.resize(3, sphere.cols());
  for (std::size_t s = 0; s < order.size(); ++s) sorted.positions.col(static_cast<Eigen::Index>(s)) = sphere.col(order[s]);
  PointCloud outliers;
  outliers.positions = sphere;
  for (Eigen::Index j = 0; j < 4; ++j) outliers.positions.col(j * 1999) *= 1e7;
  for (const PointCloud* in : {&sorted, &outliers}) {
    const KnnIndex index(in->positions);
    const auto given = estimate_normals_with_graph(*in, knn_graph(index, {.k = 15, .threads = 1}), {.k = 15, .threads = 1, .progress = {}});
    for (int threads : {1, 2}) {
      const auto fast = estimate_normals(*in, {.k = 15, .threads = threads, .progress = {}});
      EXPECT_EQ(fast.normals, given.normals) << "threads " << threads;
      EXPECT_EQ(fast.confidence, given.confidence);
      EXPECT_EQ(fast.status, given.status);
      EXPECT_EQ(fast.flagged, given.flagged);
    }
  }
}

TEST(PcaNormal, CopiedColumnsEqualTheInput) {
  std::mt19937_64 rng(41);  // seed 41; sizes around the 16384-column chunk
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const Eigen::Index n : {Eigen::Index{0}, Eigen::Index{1}, Eigen::Index{16385}, Eigen::Index{100001}}) {
    Eigen::Matrix3Xd m(3, n);
    for (Eigen::Index j = 0; j < m.size(); ++j) m.data()[j] = u(rng);
    for (int threads : {1, 2}) EXPECT_EQ(detail::copied_columns(m, threads), m) << n << " columns";
  }
}

TEST(PcaNormal, OrientedNormalsLendTheEstimateWithoutChangingIt) {
  // compute_oriented_normals hands the estimate to the orientation without a copy: the
  // estimate it returns is still estimate_normals' (bit for bit), and the cloud's normals
  // are the orientation's, on a sorted and on a shuffled cloud, with and without input
  // normals to replace (kEstimate over present normals).
  std::mt19937_64 rng(43);  // seed 43
  std::normal_distribution<double> gauss(0.0, 1.0);
  PointCloud shuffled;
  shuffled.positions.resize(3, 6000);
  for (Eigen::Index j = 0; j < shuffled.positions.cols(); ++j) {
    const Eigen::Vector3d v(gauss(rng), gauss(rng), gauss(rng));
    shuffled.positions.col(j) = v.normalized() * (1.0 + 0.002 * gauss(rng));
  }
  PointCloud sorted;
  sorted.positions = detail::permuted_columns(shuffled.positions, spatial_order(shuffled.positions, 1), 1);
  PointCloud with_input = sorted;
  with_input.normals = Eigen::Matrix3Xd::Constant(3, sorted.positions.cols(), 0.0);
  with_input.normals.row(0).setOnes();
  for (const PointCloud* in : {&sorted, &shuffled, &with_input}) {
    const auto est = estimate_normals(*in, {.k = 15, .threads = 1, .progress = {}});
    for (int threads : {1, 2}) {
      const auto out = compute_oriented_normals(*in, {.policy = NormalsPolicy::kEstimate, .k = 15, .graph_k = 0, .threads = threads, .progress = {}});
      ASSERT_TRUE(out.estimated);
      EXPECT_EQ(out.estimate.normals, est.normals) << "threads " << threads;
      EXPECT_EQ(out.estimate.confidence, est.confidence);
      EXPECT_EQ(out.cloud.normals, out.orientation.normals);
      EXPECT_EQ(out.cloud.positions, in->positions);
      if (in == &shuffled) continue;  // (oriented on the sorted copy: ties may go another way)
      // The orientation saw exactly the estimate: the same as orienting a cloud that
      // carries it.
      PointCloud carrying;
      carrying.positions = in->positions;
      carrying.normals = est.normals;
      const auto ori = orient_normals_with_graph(carrying, out.graph, {.k = 15, .max_normal_alignment = 0.25, .bridge_factor = 2.0, .threads = 1, .progress = {}});
      EXPECT_EQ(out.orientation.normals, ori.normals);
    }
  }
}

TEST(PcaNormal, BadInputThrows) {
  const auto tiny = cloud_of({{0, 0, 0}, {1, 0, 0}});
  EXPECT_THROW(estimate_normals(tiny), Error);
  const auto ok = cloud_of({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}});
  EXPECT_THROW(estimate_normals(ok, {.k = 1, .threads = 1, .progress = {}}), Error);
  auto bad = ok;
  bad.positions(1, 2) = std::nan("");
  try {
    estimate_normals(bad);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
  }
  // k larger than the cloud: all other points are used.
  const auto res = estimate_normals(ok, {.k = 15, .threads = 1, .progress = {}});
  EXPECT_NEAR(std::abs(res.normals(2, 0)), 1.0, 1e-12);
}

}  // namespace
}  // namespace tessera
