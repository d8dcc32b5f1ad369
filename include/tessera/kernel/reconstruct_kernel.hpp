#pragma once
// Surface reconstruction as the preimage of the smallest enclosing ball in a Gaussian feature
// space (DESIGN.md §3, CCCG 2004): solve the SVDD dual (svdd.hpp), then mesh the level set
// R²(x) = R_SV² with marching cubes on a sparse narrow band of grid blocks.
//
// Pipeline (each step names what was chosen in the result):
//  1. s = median nearest-neighbour spacing (over distinct positions if that median is 0); γ = 1/(2(c·s)²) unless given (c = spacing_factor);
//     C = 1/(outlier_fraction·n) unless given.
//  2. SMO solve; KernelModel over the support vectors; R_SV² = mean R² over free SVs.
//  3. Grid: the points' bounding box grown by a margin of 3σ (σ = 1/sqrt(2γ)), `resolution`
//     cells along its longest side. Active blocks: those within 1σ of a sample, grown
//     while the inside region f < 0 reaches the band's edge (so the band never cuts the
//     surface open).
//  4. marching_cubes on f(x) = R²(x) − R_SV² (f < 0 inside), oriented outward.
//  5. When the kernel is narrow relative to the curvature, {f < 0} is a shell around the
//     samples whose boundary has an outer sheet and an inner sheet facing an enclosed pocket
//     of f > 0. Those inner sheets are the components of negative signed volume; with
//     fill_cavities (default) they are dropped, leaving the outer surface. (The paper renders
//     only the outside and does not discuss this.)
//  6. Optional (off by default; `--fill-holes`): where the scan has holes the pocket of step 5
//     joins the outside through them and every hole beyond the first adds a handle. On the dense
//     lattice (up to 2^25 points, else skipped and reported) the inside is first closed by a
//     ball of close_radius·σ, then the outside's points deeper than pocket_radius·σ that are cut
//     off from the grid boundary seed pockets, which take every outside point nearer to them
//     than to the exterior; those become inside (values negated), capping each mouth halfway.

#include <cstddef>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"
#include "tessera/kernel/svdd.hpp"
#include "tessera/mc/marching_cubes.hpp"

namespace tessera {

/// Default c in γ = 1/(2(c·s)²), chosen by experiment (docs/kernel.md).
inline constexpr double kDefaultSpacingFactor = 1.75;
/// Default target share of outliers (α = C), i.e. the one-class SVM's ν.
inline constexpr double kDefaultOutlierFraction = 0.02;
/// Default relative level offset ε (docs/kernel.md).
inline constexpr double kDefaultLevelOffset = 0.05;
/// Default pocket radius in σ (KernelOptions::pocket_radius, docs/kernel.md).
inline constexpr double kDefaultPocketRadius = 0.0;
/// Default closing radius in σ (KernelOptions::close_radius, docs/kernel.md).
inline constexpr double kDefaultCloseRadius = 0.0;
/// `--fill-holes`: the pair of radii (σ) that made the bunny one genus-0 piece (docs/kernel.md).
inline constexpr double kHoleFillCloseRadius = 1.5;
inline constexpr double kHoleFillPocketRadius = 5.0;

struct KernelOptions {
  double gamma = 0.0;                                ///< > 0: use it; 0: from spacing_factor
  double spacing_factor = kDefaultSpacingFactor;     ///< c > 0 (kernel σ = c · spacing)
  double C = 0.0;                                    ///< > 0: use it (n·C ≥ 1); 0: from outlier_fraction
  double outlier_fraction = kDefaultOutlierFraction; ///< in [0, 1]; 0 → C = 1
  int resolution = 0;           ///< cells along the longest side, 8..4096; 0: σ/2 per cell (clamped to 32..1024)
  /// Solver stopping rule (SvddOptions). > 0: use it; 0: min(1e-6, 0.1/n). The gradient
  /// (the kernel sum ρ̄ ≈ Σα·k) scales as 1/n, so a fixed 1e-6 that is 0.2% of ρ̄ on the
  /// 36k-point bunny is ~5% of it at 1M points, comparable to the level offset 2ε·ρ̄, and the
  /// surface falls apart there (measured: 1M torus, 169 components; 1e-7: one genus-1 piece).
  double kkt_tolerance = 0.0;
  double kernel_tolerance = 1e-12;  ///< see SvddOptions
  /// SvddOptions::uniform_start: at the default spacing factor nearly every point is a
  /// support vector, so starting from α = 1/n saves most pair steps (docs/kernel.md).
  /// Not used when over half the points are duplicates (see KernelResult::uniform_start).
  bool uniform_start = true;
  /// ε ≥ 0: mesh R² = R_SV² + 2ε·ρ̄ instead of R_SV² (ρ̄ = Σαk at the free SVs), i.e. the
  /// kernel sum at (1 − ε) of its value on the sphere. 0 is the paper's surface; see step 4b.
  double level_offset = kDefaultLevelOffset;
  bool fill_cavities = true;    ///< drop inner sheets (negative signed volume), see step 5
  /// Pockets behind narrow mouths (step 6), in σ: the outside region's points at least this far
  /// from the inside form its deep part; parts of it cut off from the grid boundary are pockets
  /// and become inside, capped halfway along their mouths. 0 disables.
  double pocket_radius = kDefaultPocketRadius;
  /// Closing of the inside region by a ball of this radius in σ (step 6), before the pockets:
  /// outside gaps and tunnels narrower than 2·close_radius·σ become inside. 0 disables.
  double close_radius = kDefaultCloseRadius;
  int threads = 0;              ///< 0 = all cores; the mesh does not depend on it
  ProgressCallback progress;    ///< stages "solve", "evaluate", "mesh"
};

struct KernelResult {
  TriangleMesh mesh;        ///< the surface, oriented outward
  SvddSolution solution;    ///< per-point α and status, iterations, objective, γ and C used
  double spacing = 0.0;     ///< median nearest-neighbour distance s
  /// true when over half the points had an exact duplicate, so s was taken over the
  /// distinct positions (a spacing of 0 cannot set γ)
  bool spacing_over_distinct_points = false;
  double gamma = 0.0;       ///< γ used
  double sigma = 0.0;       ///< 1/sqrt(2γ)
  double C = 0.0;           ///< C used
  double kkt_tolerance = 0.0;  ///< solver stopping rule used
  bool uniform_start = false;  ///< the solver started from α = 1/n (else LIBSVM's start)
  double radius_sq = 0.0;   ///< R_SV²
  double radius_sq_min = 0.0;  ///< spread of R² over the free support vectors
  double radius_sq_max = 0.0;
  double iso_r_sq = 0.0;    ///< the meshed level R² = R_SV² + 2ε·ρ̄
  GridSpec grid;            ///< lattice used for marching cubes
  int resolution = 0;       ///< cells along the longest side
  std::size_t active_blocks = 0;
  std::size_t band_growth_rounds = 0;  ///< times the band was grown because f < 0 reached it
  std::size_t cavity_components_removed = 0;
  std::size_t components_before_fill = 0;
  double close_radius = 0.0;            ///< step 6 radii used (σ)
  double pocket_radius = 0.0;
  std::size_t pocket_cores = 0;         ///< pockets found (step 6)
  std::size_t pocket_points = 0;        ///< lattice points made inside
  std::size_t closed_points = 0;        ///< lattice points made inside by the closing
  std::size_t pocket_blocks_added = 0;  ///< blocks evaluated for the caps
  bool pocket_search_skipped = false;   ///< lattice over 2^25 points: step 6 not run
};

/// Throws Error(kInvalidArgument) for invalid options, with a suggested value when γ is so
/// large that every sample would become its own component (σ < spacing/2) or so small that
/// the kernel is wider than the cloud (σ > its bounding-box diagonal); Error(kDegenerate)
/// for fewer than 2 distinct points.
KernelResult reconstruct_kernel(const PointCloud& cloud, const KernelOptions& options = {});

}  // namespace tessera
