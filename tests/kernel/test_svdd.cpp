// SVDD solver oracles: a dense reference SMO (maximal violating pair, exact dense kernel,
// no shrinking, no truncation) and LIBSVM's one-class SVM (-s 2, ν = 1/(nC)); KKT conditions
// checked against a dense gradient; determinism across thread counts; KernelModel vs brute force.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "kernel/svdd_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/kernel/svdd.hpp"
#include "tessera/neighbors/knn_index.hpp"

#ifdef TESSERA_HAVE_LIBSVM
#include <libsvm/svm.h>
#endif

namespace {

using tessera::SvddOptions;
using tessera::SvddSolution;
using tessera::SvddStatus;

// Points near a wavy closed surface plus some uniform clutter: a mix of surface-like and
// volume-like neighbourhoods, so the solutions have free SVs, zeros and (small C) outliers.
Eigen::Matrix3Xd random_problem(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    Eigen::Vector3d v;
    if (i % 5 == 4) {
      v = Eigen::Vector3d(u(rng), u(rng), u(rng));
    } else {
      v = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
      v *= 1.0 + 0.15 * std::sin(3.0 * v.x()) * std::cos(2.0 * v.y());
    }
    p.col(static_cast<Eigen::Index>(i)) = v;
  }
  return p;
}

Eigen::MatrixXd dense_kernel(const Eigen::Matrix3Xd& p, double gamma) {
  const Eigen::Index n = p.cols();
  Eigen::MatrixXd k(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) k(i, j) = std::exp(-gamma * (p.col(i) - p.col(j)).squaredNorm());
  return k;
}

double objective(const Eigen::MatrixXd& k, const std::vector<double>& a) {
  const Eigen::Map<const Eigen::VectorXd> v(a.data(), static_cast<Eigen::Index>(a.size()));
  return v.dot(k * v);
}

// The reference: plain dense SMO with the maximal violating pair (Keerthi et al.), exact
// line search, run to a very tight gap. Deliberately shares no code with the library.
std::vector<double> dense_reference(const Eigen::MatrixXd& k, double c, double tol) {
  const Eigen::Index n = k.rows();
  std::vector<double> a(static_cast<std::size_t>(n), 1.0 / static_cast<double>(n));
  Eigen::VectorXd g = k * Eigen::Map<Eigen::VectorXd>(a.data(), n);
  for (int it = 0; it < 50'000'000; ++it) {
    Eigen::Index i = -1, j = -1;
    double gi = std::numeric_limits<double>::infinity(), gj = -gi;
    for (Eigen::Index t = 0; t < n; ++t) {
      if (a[t] < c && g[t] < gi) gi = g[t], i = t;
      if (a[t] > 0 && g[t] > gj) gj = g[t], j = t;
    }
    if (i < 0 || j < 0 || gj - gi <= tol) break;
    const double curv = std::max(k(i, i) + k(j, j) - 2 * k(i, j), 1e-15);
    double d = std::min({(gj - gi) / curv, c - a[i], a[j]});
    a[i] += d;
    a[j] -= d;
    g += d * (k.col(i) - k.col(j));
  }
  return a;
}

struct Case {
  std::size_t n;
  double spacing_factor;
  double outlier_fraction;  // 0 → C = 1
  std::uint64_t seed;
};

class SvddOracle : public ::testing::TestWithParam<Case> {};

TEST_P(SvddOracle, MatchesDenseReferenceAndKkt) {
  const Case cs = GetParam();
  std::printf("seed %llu, n %zu\n", static_cast<unsigned long long>(cs.seed), cs.n);
  const Eigen::Matrix3Xd p = random_problem(cs.n, cs.seed);
  tessera::KnnIndex index(p);
  const double s = tessera::median_spacing(index);
  SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(s, cs.spacing_factor);
  o.C = tessera::c_from_outlier_fraction(cs.outlier_fraction, cs.n);
  o.kkt_tolerance = 1e-10;
  const Eigen::MatrixXd k = dense_kernel(p, o.gamma);
  const std::vector<double> ref = dense_reference(k, std::min(o.C, 1.0), 1e-13);
  const double w_ref = objective(k, ref);
  // Both starting points (LIBSVM's and α = 1/n) must reach the same optimum.
  for (const bool uniform : {false, true}) {
    SCOPED_TRACE(uniform ? "uniform start" : "LIBSVM start");
    o.uniform_start = uniform;
    const SvddSolution sol = tessera::solve_svdd(index, o);
    ASSERT_TRUE(sol.converged);

    // Feasibility.
    double sum = 0;
    for (double a : sol.alpha) {
      EXPECT_GE(a, 0.0);
      EXPECT_LE(a, std::min(o.C, 1.0));
      sum += a;
    }
    EXPECT_NEAR(sum, 1.0, 1e-12);

    const double w = objective(k, sol.alpha);
    EXPECT_NEAR(w, sol.objective, 1e-11) << "truncation error above the stated bound";
    EXPECT_NEAR(w, w_ref, 1e-6 * w_ref) << "objective differs from the dense reference";
    EXPECT_GE(w, w_ref - 1e-12 - 1e-9 * w_ref) << "better than the optimum: the reference is wrong";

    // KKT on the dense gradient: max over α>0 of G − min over α<C of G within tolerance
    // (+ the truncation bound on each gradient entry).
    const Eigen::VectorXd g = k * Eigen::Map<const Eigen::VectorXd>(sol.alpha.data(), k.rows());
    double hi = -1e300, lo = 1e300;
    std::size_t free = 0;
    for (Eigen::Index t = 0; t < k.rows(); ++t) {
      const double a = sol.alpha[static_cast<std::size_t>(t)];
      if (a > 0) hi = std::max(hi, g[t]);
      if (a < std::min(o.C, 1.0)) lo = std::min(lo, g[t]);
      if (sol.status[static_cast<std::size_t>(t)] == SvddStatus::kFree) ++free;
    }
    EXPECT_LE(hi - lo, 1e-10 + 3e-12);
    EXPECT_EQ(free, sol.free_support_vectors);
    EXPECT_GT(sol.support_vectors, 0u);
    if (cs.outlier_fraction > 0) {
      EXPECT_LE(sol.outliers, static_cast<std::size_t>(std::floor(cs.outlier_fraction * cs.n + 1e-9)));
    }
  }
}

// At a stopping tolerance ≥ kFloatRowsMinTolerance the solver stores rows as float. Both row
// types must meet the stated bounds against the dense double kernel: KKT violation within
// tol + 2·2⁻²⁴ (float rounding of each gradient entry, G ≤ 1) + truncation, and, by convexity,
// W(α) − W* ≤ 2 × that violation (W − W* ≤ 2Gᵀ(α − α*) ≤ 2·gap since Σα = 1).
TEST_P(SvddOracle, FloatRowsMeetTheirBounds) {
  const Case cs = GetParam();
  std::printf("seed %llu, n %zu\n", static_cast<unsigned long long>(cs.seed), cs.n);
  const Eigen::Matrix3Xd p = random_problem(cs.n, cs.seed);
  tessera::KnnIndex index(p);
  SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(tessera::median_spacing(index), cs.spacing_factor);
  o.C = tessera::c_from_outlier_fraction(cs.outlier_fraction, cs.n);
  o.kkt_tolerance = 1e-6;
  ASSERT_GE(o.kkt_tolerance, tessera::kFloatRowsMinTolerance);
  const double c = std::min(o.C, 1.0);
  const Eigen::MatrixXd k = dense_kernel(p, o.gamma);
  const double w_ref = objective(k, dense_reference(k, c, 1e-13));
  const double float_eps = std::ldexp(1.0, -24);
  for (const bool allow_float : {true, false}) {
    SCOPED_TRACE(allow_float ? "float rows" : "double rows");
    o.float_rows = allow_float;
    const SvddSolution sol = tessera::solve_svdd(index, o);
    ASSERT_TRUE(sol.converged);
    EXPECT_EQ(sol.float_rows, allow_float);
    const double row_err = allow_float ? float_eps : 0.0;
    const Eigen::VectorXd g = k * Eigen::Map<const Eigen::VectorXd>(sol.alpha.data(), k.rows());
    double hi = -1e300, lo = 1e300;
    for (Eigen::Index t = 0; t < k.rows(); ++t) {
      const double a = sol.alpha[static_cast<std::size_t>(t)];
      if (a > 0) hi = std::max(hi, g[t]);
      if (a < c) lo = std::min(lo, g[t]);
      EXPECT_NEAR(g[t], sol.gradient[static_cast<std::size_t>(t)], row_err * g[t] + 1e-12);
    }
    const double gap_bound = o.kkt_tolerance + 2.0 * row_err + 3e-12;
    EXPECT_LE(hi - lo, gap_bound);
    const double w = objective(k, sol.alpha);
    EXPECT_NEAR(w, sol.objective, row_err * w + 1e-11);
    EXPECT_LE(w, w_ref + 2.0 * gap_bound);
    EXPECT_GE(w, w_ref - 1e-12 - 1e-9 * w_ref);
  }
}


INSTANTIATE_TEST_SUITE_P(Random, SvddOracle,
                         ::testing::Values(Case{60, 2.0, 0.0, 11}, Case{300, 3.0, 0.0, 12}, Case{300, 2.0, 0.05, 13},
                                           Case{800, 4.0, 0.02, 14}, Case{2000, 2.0, 0.02, 15},
                                           Case{2000, 1.0, 0.1, 16}));

#ifdef TESSERA_HAVE_LIBSVM
TEST(SvddLibsvm, SameObjectiveAsOneClassSvm) {
  svm_set_print_string_function([](const char*) {});
  for (const Case cs : {Case{500, 3.0, 0.05, 21}, Case{2000, 4.0, 0.02, 22}, Case{2000, 2.0, 0.01, 23}}) {
    std::printf("seed %llu, n %zu\n", static_cast<unsigned long long>(cs.seed), cs.n);
    const Eigen::Matrix3Xd p = random_problem(cs.n, cs.seed);
    tessera::KnnIndex index(p);
    SvddOptions o;
    o.gamma = tessera::gamma_from_spacing(tessera::median_spacing(index), cs.spacing_factor);
    o.C = tessera::c_from_outlier_fraction(cs.outlier_fraction, cs.n);
    o.kkt_tolerance = 1e-10;
    const SvddSolution sol = tessera::solve_svdd(index, o);
    ASSERT_TRUE(sol.converged);

    const int n = static_cast<int>(cs.n);
    std::vector<svm_node> nodes(static_cast<std::size_t>(4 * n));
    std::vector<svm_node*> rows(static_cast<std::size_t>(n));
    std::vector<double> y(static_cast<std::size_t>(n), 1.0);
    for (int i = 0; i < n; ++i) {
      for (int d = 0; d < 3; ++d) nodes[4 * i + d] = svm_node{d + 1, p(d, i)};
      nodes[4 * i + 3] = svm_node{-1, 0.0};
      rows[static_cast<std::size_t>(i)] = &nodes[static_cast<std::size_t>(4 * i)];
    }
    svm_problem prob{n, y.data(), rows.data()};
    svm_parameter par{};
    par.svm_type = ONE_CLASS;
    par.kernel_type = RBF;
    par.gamma = o.gamma;
    par.nu = 1.0 / (cs.n * o.C);  // ν = 1/(nC)
    par.cache_size = 200;
    par.eps = 1e-10 * par.nu * n;  // LIBSVM's α is ours times νn, and so is its gradient
    par.shrinking = 1;
    ASSERT_EQ(svm_check_parameter(&prob, &par), nullptr);
    svm_model* model = svm_train(&prob, &par);
    std::vector<double> a(cs.n, 0.0);
    for (int k = 0; k < model->l; ++k) {
      const svm_node* sv = model->SV[k];
      // Recover the training index from the pointer into our node array.
      const auto idx = static_cast<std::size_t>((sv - nodes.data()) / 4);
      a[idx] = model->sv_coef[0][k] / (par.nu * n);
    }
    svm_free_and_destroy_model(&model);
    const Eigen::MatrixXd k = dense_kernel(p, o.gamma);
    const double w_lib = objective(k, a);
    const double w = objective(k, sol.alpha);
    EXPECT_NEAR(w, w_lib, 1e-6 * w_lib);
  }
}
#endif

TEST(Svdd, DeterministicAcrossThreadsAndRepeatable) {
  const Eigen::Matrix3Xd p = random_problem(1500, 31);
  SvddOptions o;
  tessera::KnnIndex index(p);
  o.gamma = tessera::gamma_from_spacing(tessera::median_spacing(index), 3.0);
  o.C = tessera::c_from_outlier_fraction(0.03, 1500);
  o.threads = 1;
  const SvddSolution a = tessera::solve_svdd(p, o);
  o.threads = 2;
  const SvddSolution b = tessera::solve_svdd(p, o);
  ASSERT_EQ(a.alpha, b.alpha);
  EXPECT_EQ(a.iterations, b.iterations);
  // The uniform start sums its rows in parallel: still the same α for any thread count.
  o.uniform_start = true;
  const SvddSolution u2 = tessera::solve_svdd(p, o);
  o.threads = 1;
  const SvddSolution u1 = tessera::solve_svdd(p, o);
  ASSERT_EQ(u1.alpha, u2.alpha);
  EXPECT_EQ(u1.iterations, u2.iterations);
  const tessera::KernelModel m(p, a);
  const Eigen::Matrix3Xd q = random_problem(500, 32);
  EXPECT_EQ(m.r_sq(q, 1), m.r_sq(q, 2));
}

TEST(Svdd, ShrinkingDoesNotChangeTheOptimum) {
  const Eigen::Matrix3Xd p = random_problem(400, 41);
  tessera::KnnIndex index(p);
  SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(tessera::median_spacing(index), 3.0);
  o.C = tessera::c_from_outlier_fraction(0.05, 400);
  o.kkt_tolerance = 1e-10;
  const SvddSolution a = tessera::solve_svdd(index, o);
  o.shrinking = false;
  const SvddSolution b = tessera::solve_svdd(index, o);
  EXPECT_NEAR(a.objective, b.objective, 1e-8 * b.objective);
  // A tiny row cache forces flushes and recomputation: same iterates exactly.
  o.shrinking = true;
  o.cache_mb = 0;
  const SvddSolution c = tessera::solve_svdd(index, o);
  EXPECT_EQ(a.alpha, c.alpha);
}

TEST(KernelModel, MatchesBruteForceR2) {
  const Eigen::Matrix3Xd p = random_problem(700, 51);
  tessera::KnnIndex index(p);
  SvddOptions o;
  o.gamma = tessera::gamma_from_spacing(tessera::median_spacing(index), 2.5);
  o.C = tessera::c_from_outlier_fraction(0.05, 700);
  o.kkt_tolerance = 1e-9;
  const SvddSolution sol = tessera::solve_svdd(index, o);
  const tessera::KernelModel m(p, sol);
  const Eigen::MatrixXd k = dense_kernel(p, o.gamma);
  const double w = objective(k, sol.alpha);
  auto brute = [&](const Eigen::Vector3d& x) {
    double s = 0;
    for (Eigen::Index i = 0; i < p.cols(); ++i) s += sol.alpha[static_cast<std::size_t>(i)] * std::exp(-o.gamma * (p.col(i) - x).squaredNorm());
    return 1.0 - 2.0 * s + w;
  };
  const Eigen::Matrix3Xd q = random_problem(300, 52) * 1.1;
  for (Eigen::Index c = 0; c < q.cols(); ++c) EXPECT_NEAR(m.r_sq(Eigen::Vector3d(q.col(c))), brute(q.col(c)), 1e-11);
  // Free support vectors sit on the sphere: R²(xᵢ) = R_SV² up to the KKT tolerance (×2).
  for (std::size_t i = 0; i < sol.alpha.size(); ++i) {
    const double r = brute(p.col(static_cast<Eigen::Index>(i)));
    if (sol.status[i] == SvddStatus::kFree) {
      EXPECT_NEAR(r, m.radius_sq(), 2e-9 + 1e-11);
    } else if (sol.status[i] == SvddStatus::kInside) {
      EXPECT_LE(r, m.radius_sq() + 2e-9 + 1e-11);
    } else {
      EXPECT_GE(r, m.radius_sq() - 2e-9 - 1e-11);
    }
  }
  EXPECT_LE(m.radius_sq_max() - m.radius_sq_min(), 2e-9);
}

TEST(Svdd, ParameterHelpers) {
  EXPECT_DOUBLE_EQ(tessera::gamma_from_spacing(0.5, 2.0), 0.5);
  EXPECT_DOUBLE_EQ(tessera::c_from_outlier_fraction(0.1, 100), 0.1);
  EXPECT_DOUBLE_EQ(tessera::c_from_outlier_fraction(0.0, 100), 1.0);
  Eigen::Matrix3Xd p(3, 4);
  p << 0, 1, 3, 6, 0, 0, 0, 0, 0, 0, 0, 0;  // nearest distances 1, 1, 2, 3 → lower median 1
  tessera::KnnIndex index(p);
  EXPECT_DOUBLE_EQ(tessera::median_spacing(index), 1.0);
}

TEST(Svdd, RejectsBadParameters) {
  const Eigen::Matrix3Xd p = random_problem(10, 61);
  auto opts = [](double gamma, double c, double kkt) {
    SvddOptions o;
    o.gamma = gamma;
    o.C = c;
    o.kkt_tolerance = kkt;
    return o;
  };
  EXPECT_THROW(tessera::solve_svdd(p, opts(0.0, 1.0, 1e-6)), tessera::Error);
  EXPECT_THROW(tessera::solve_svdd(p, opts(1.0, 0.05, 1e-6)), tessera::Error);  // n·C < 1
  EXPECT_THROW(tessera::solve_svdd(p, opts(1.0, 1.0, -1.0)), tessera::Error);
  EXPECT_THROW(tessera::solve_svdd(Eigen::Matrix3Xd(3, 0), opts(1.0, 1.0, 1e-6)), tessera::Error);
  EXPECT_THROW(tessera::c_from_outlier_fraction(1.5, 10), tessera::Error);
  SvddOptions tiny = opts(1.0, 1.0, 1e-6);
  tiny.kernel_tolerance = 1e-310;  // exp(−γ r_c²) would be subnormal
  EXPECT_THROW(tessera::solve_svdd(p, tiny), tessera::Error);
  // Every α = C when n·C = 1: the only feasible point.
  const SvddSolution s = tessera::solve_svdd(p, opts(1.0, 0.1, 1e-6));
  for (double a : s.alpha) EXPECT_NEAR(a, 0.1, 1e-15);
}

// The solver's own exp (kernel rows): within 2 ulp of std::exp over its whole range, on a
// fixed grid, near the reduction boundaries ±ln2/2 and at random points (seed 71).
TEST(KernelExp, MatchesStdExp) {
  double worst = 0.0;
  auto check = [&](double x) {
    const double e = std::exp(x);
    const double rel = std::abs(tessera::detail::exp_nonpositive(x) - e) / e;
    worst = std::max(worst, rel);
  };
  for (int i = 0; i <= 700000; ++i) check(-0.001 * i);
  for (int k = 0; k <= 1000; ++k)
    for (double d : {-1e-12, 0.0, 1e-12}) check(std::min(0.0, -(k + 0.5) * std::log(2.0) + d));
  std::mt19937_64 rng(71);
  std::uniform_real_distribution<double> u(-700.0, 0.0), small(-1.0, 0.0);
  for (int i = 0; i < 200000; ++i) {
    check(u(rng));
    check(small(rng));
  }
  std::printf("worst relative error %.3g (%.2f ulp)\n", worst, worst / std::numeric_limits<double>::epsilon());
  EXPECT_LE(worst, 2.0 * std::numeric_limits<double>::epsilon());
  EXPECT_EQ(tessera::detail::exp_nonpositive(0.0), 1.0);
}

// Kernel values from squared distances: exact 0 beyond the cut-off (also for huge d², where
// the unmasked exp would be garbage), exp(−γ d²) within it, and the count of entries inside.
TEST(KernelExp, GaussianFromDistSqMasksTheCutoff) {
  const double gamma = 2.5, cut_sq = 4.0;
  std::vector<double> d_sq = {0.0, 1e-300, 0.5, 3.999999, 4.0, std::nextafter(4.0, 5.0), 5.0, 1e6, 1e300};
  const std::vector<double> in = d_sq;
  const std::size_t inside = tessera::detail::gaussian_from_dist_sq(d_sq.data(), d_sq.size(), gamma, cut_sq);
  EXPECT_EQ(inside, 5u);
  for (std::size_t q = 0; q < in.size(); ++q) {
    if (in[q] <= cut_sq) {
      EXPECT_NEAR(d_sq[q], std::exp(-gamma * in[q]), 2.0 * std::numeric_limits<double>::epsilon() * std::exp(-gamma * in[q])) << q;
    } else {
      EXPECT_EQ(d_sq[q], 0.0) << q;
      EXPECT_FALSE(std::signbit(d_sq[q])) << q;
    }
  }
}

}  // namespace
