#pragma once
// Kernel miniball / support vector data description (DESIGN.md §3; CCCG 2004 paper §2–3).
//
// The dual problem over the weights α of n samples x_i with the Gaussian kernel
// k(x, y) = exp(−γ‖x − y‖²):
//
//     minimise  W(α) = αᵀKα   subject to  Σ αᵢ = 1,  0 ≤ αᵢ ≤ C,
//
// which is the one-class SVM with ν = 1/(nC). It is solved by SMO (pairwise updates that keep
// Σα = 1 and the box), with second-order working-pair selection (Fan, Chen & Lin 2005),
// shrinking and a stopping rule on the maximal KKT violation.
//
// Sparsity and the error it introduces. The n × n matrix is never formed: the solver uses the
// truncated kernel k̃(x, y) = k(x, y) when ‖x − y‖ ≤ r_c and 0 otherwise, with the cut-off
// radius r_c = sqrt(ln(1/kernel_tolerance) / γ), so that every dropped entry is below
// kernel_tolerance (default 1e-12). Kernel rows are fixed-radius neighbour sets found on a grid of
// columns (r_c/4 wide, sorted by z) whose order the solver also uses for its variables, so a
// row is a few contiguous runs (see svdd.cpp).
// Because Σα = 1 and α ≥ 0, for any feasible α the truncation changes
//   - each gradient entry (Kα)_i by at most kernel_tolerance,
//   - the objective αᵀKα by at most kernel_tolerance,
//   - R²(x) below by at most 3 · kernel_tolerance,
// all far below the default KKT tolerance (1e-6), so the truncated problem's solution is
// the dense one's to within the stopping rule.
//
// Float rows. When the stopping rule is loose enough, kkt_tolerance ≥ kFloatRowsMinTolerance
// = 16·2⁻²⁴ ≈ 9.5e-7 (and kernel_tolerance ≥ 1e-30, so every kept entry is a normal float),
// the cached rows hold each entry rounded to float: |k_f − k̃| ≤ 2⁻²⁴ k̃ (plus the 1e-16
// relative error of the solver's exp, which double rows have too), still exactly symmetric.
// SMO then runs exactly on that matrix, in double; since all terms are positive and Σα = 1,
// this moves
//   - each gradient entry by at most 2⁻²⁴ Gᵢ ≤ 2⁻²⁴ (≤ 1/16 of the tolerance),
//   - the KKT violation measured with K̃ by at most 2·2⁻²⁴ (≤ 1/8 of the tolerance),
//   - the objective by at most 2⁻²⁴ ≈ 6e-8 relative.
// It halves the row cache's memory and the memory traffic of every pair step, which is what
// bounds the solver (SvddOptions::float_rows = false keeps double rows; the solution says
// which was used).

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "tessera/core/progress.hpp"

namespace tessera {

class KnnIndex;

/// Per-point role at the solution (written as the `status` PLY attribute).
enum class SvddStatus : std::uint8_t {
  kInside = 0,   ///< α = 0: strictly inside the ball (not a support vector)
  kFree = 1,     ///< 0 < α < C: on the sphere; these define R_SV
  kOutlier = 2,  ///< α = C: outside the ball (the paper: marks boundaries)
};

/// Smallest kkt_tolerance at which kernel rows may be stored as float (16·2⁻²⁴).
inline constexpr double kFloatRowsMinTolerance = 16.0 / 16777216.0;

struct SvddOptions {
  double gamma = 0.0;              ///< kernel width γ > 0, in 1/length² of the input
  double C = 1.0;                  ///< upper bound on α, needs n·C ≥ 1 (C ≥ 1: no outliers)
  double kkt_tolerance = 1e-6;     ///< stop when max_{α>0} (Kα)ᵢ − min_{α<C} (Kα)ᵢ ≤ this, > 0
  double kernel_tolerance = 1e-12; ///< kernel entries below this are dropped, in [1e-300, 1)
  std::size_t max_iterations = 0;  ///< 0 = 100·n + 1,000,000
  bool shrinking = true;           ///< drop bound variables from the working-set scan
  /// true: start from α = 1/n everywhere (needs every kernel row once, computed in parallel);
  /// pays off when most points end up support vectors (narrow kernels, σ ≲ 2 spacings: 1M
  /// torus 5× fewer pair steps), costs n extra rows when few do (σ = 4 spacings on the bunny:
  /// the same pair steps, 2× the time). false: LIBSVM's start, mass C on ⌈1/C⌉ points
  /// (spread evenly over space here).
  bool uniform_start = false;
  std::size_t cache_mb = 1024;     ///< memory for cached kernel rows
  bool float_rows = true;          ///< float rows when kkt_tolerance ≥ kFloatRowsMinTolerance
  int threads = 0;                 ///< 0 = all cores; the result does not depend on it
  ProgressCallback progress;       ///< stage "solve"
};

struct SvddSolution {
  std::vector<double> alpha;        ///< n weights, Σ = 1, 0 ≤ α ≤ C
  std::vector<double> gradient;     ///< n values (K̃α)ᵢ at the solution
  std::vector<SvddStatus> status;   ///< n roles (α ≤ 1e-12·C counts as 0, α ≥ C(1 − 1e-12) as C)
  double objective = 0.0;           ///< αᵀK̃α (= Σ αᵢ gradientᵢ)
  double kkt_violation = 0.0;       ///< max_{α>0} gradient − min_{α<C} gradient at the end
  std::size_t iterations = 0;       ///< pair updates
  bool converged = false;           ///< kkt_violation ≤ kkt_tolerance within max_iterations
  double gamma = 0.0;               ///< the γ used
  double C = 0.0;                   ///< the C used
  double cutoff_radius = 0.0;       ///< r_c used for kernel rows
  bool float_rows = false;          ///< rows were stored as float (see the note above)
  std::size_t support_vectors = 0;  ///< α > 0
  std::size_t free_support_vectors = 0;
  std::size_t outliers = 0;         ///< α = C
  std::size_t kernel_rows_computed = 0;  ///< radius queries made (a cache miss each)
  double mean_row_size = 0.0;       ///< mean neighbours per kernel row (incl. the point itself)
};

/// Solves the SVDD dual on `points` (3 × n). Builds its own KnnIndex over the points.
/// Deterministic: the same points and options give the same α bit for bit for any thread
/// count. A run that hits max_iterations returns its best point with converged = false.
/// Throws Error(kInvalidArgument) for n = 0, γ ≤ 0 or not finite, n·C < 1, a tolerance out of
/// range, or non-finite coordinates.
SvddSolution solve_svdd(const Eigen::Matrix3Xd& points, const SvddOptions& options);

/// Same, using an existing index over exactly these points (index.points() == points).
SvddSolution solve_svdd(const KnnIndex& index, const SvddOptions& options);

/// Median over points of the distance to the nearest other sample (the "spacing" s).
/// Duplicates (distance 0) count. Throws Error(kDegenerate) for fewer than 2 points.
double median_spacing(const KnnIndex& index, int threads = 0);

/// γ = 1/(2 (factor·spacing)²): a Gaussian of standard deviation factor·spacing.
double gamma_from_spacing(double spacing, double factor);

/// C for a target share of outliers (α = C): since Σα = 1, at most 1/C points can reach C,
/// so C = 1/(fraction·n) bounds the share by `fraction` (the one-class SVM's ν = fraction).
/// fraction ≤ 0 gives C = 1 (no outliers unless n = 1). Throws for fraction > 1 or n = 0.
double c_from_outlier_fraction(double fraction, std::size_t n);

/// A fitted model: evaluates R²(x) = 1 − 2 Σ αᵢ k̃(x, xᵢ) + αᵀK̃α with truncated sums over the
/// support vectors near x (DESIGN.md §3). Fit once, evaluate many times; const methods are
/// thread-safe.
class KernelModel {
 public:
  /// Keeps the support vectors (α > 0) of `solution` for `points` (the points it was solved on).
  KernelModel(const Eigen::Matrix3Xd& points, const SvddSolution& solution);
  ~KernelModel();
  KernelModel(KernelModel&&) noexcept;
  KernelModel& operator=(KernelModel&&) noexcept;
  KernelModel(const KernelModel&) = delete;
  KernelModel& operator=(const KernelModel&) = delete;

  /// R²(x), the squared feature-space distance of x's image from the ball's centre.
  double r_sq(const Eigen::Vector3d& x) const;
  /// R² at many points (3 × m), parallel, deterministic.
  std::vector<double> r_sq(const Eigen::Matrix3Xd& x, int threads = 0) const;

  /// R_SV² = mean of R²(xᵢ) over free support vectors (all support vectors if none is
  /// free); the surface is R²(x) = R_SV².
  double radius_sq() const noexcept { return radius_sq_; }
  double radius_sq_min() const noexcept { return radius_sq_min_; }  ///< spread over free SVs
  double radius_sq_max() const noexcept { return radius_sq_max_; }
  double gamma() const noexcept { return gamma_; }
  double cutoff_radius() const noexcept { return cutoff_; }
  double objective() const noexcept { return objective_; }  ///< αᵀK̃α
  const Eigen::Matrix3Xd& support_vectors() const noexcept;  ///< 3 × m, α > 0 only
  const std::vector<double>& support_alpha() const noexcept { return sv_alpha_; }
  /// Support vectors within `radius` of `center`, ascending by support-vector index
  /// (sums in that order are reproducible bit for bit).
  void support_vectors_near(const Eigen::Vector3d& center, double radius,
                            std::vector<std::uint32_t>& out) const;

 private:
  std::unique_ptr<KnnIndex> index_;
  std::vector<double> sv_alpha_;
  double gamma_ = 0.0;
  double cutoff_ = 0.0;
  double objective_ = 0.0;
  double radius_sq_ = 0.0;
  double radius_sq_min_ = 0.0;
  double radius_sq_max_ = 0.0;
};

}  // namespace tessera
