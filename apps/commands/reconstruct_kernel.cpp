// The kernel-miniball branch of `tessera reconstruct --method kernel` (DESIGN.md §3):
// options, the call to reconstruct_kernel, --save-weights, and the JSON summary.

#include "commands/reconstruct_kernel.hpp"

#include <cstdio>
#include <string>

#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"
#include "tessera/kernel/reconstruct_kernel.hpp"

namespace tessera::cli {

struct KernelCliOptions {
  double gamma = 0.0;
  double spacing_factor = kDefaultSpacingFactor;
  double C = 0.0;
  double outlier_fraction = kDefaultOutlierFraction;
  int resolution = 0;
  double kkt_tolerance = 0.0;
  double kernel_tolerance = 1e-12;
  double level_offset = kDefaultLevelOffset;
  bool keep_cavities = false;
  double pocket_radius = kDefaultPocketRadius;
  double close_radius = kDefaultCloseRadius;
  bool fill_holes = false;
  std::string start = "uniform";
  std::string save_weights;
};

std::shared_ptr<KernelCliOptions> add_kernel_options(CLI::App& sub) {
  auto o = std::make_shared<KernelCliOptions>();
  auto* g = sub.add_option("--gamma", o->gamma, "Kernel: Gaussian width gamma in exp(-gamma r^2), in 1/length^2 (default: from --spacing-factor)")
                ->check(CLI::PositiveNumber);
  auto* sf = sub.add_option("--spacing-factor", o->spacing_factor,
                            "Kernel: sigma = F x median sample spacing, gamma = 1/(2 sigma^2) (default " + std::to_string(kDefaultSpacingFactor).substr(0, 3) + ")")
                 ->check(CLI::PositiveNumber);
  g->excludes(sf);
  auto* c = sub.add_option("--C", o->C, "Kernel: upper bound on the weights, n*C >= 1 (default: from --outlier-fraction)")->check(CLI::PositiveNumber);
  auto* of = sub.add_option("--outlier-fraction", o->outlier_fraction, "Kernel: target share of outliers, C = 1/(F n) (default 0.02)")
                 ->check(CLI::Range(0.0, 1.0));
  c->excludes(of);
  sub.add_option("--resolution", o->resolution, "Kernel: marching-cubes cells along the longest side (default: sigma/2 per cell)")
      ->check(CLI::Range(8, 4096));
  sub.add_option("--kkt-tolerance", o->kkt_tolerance, "Kernel: solver stopping rule on the KKT violation (default min(1e-6, 0.1/n))")->check(CLI::PositiveNumber);
  sub.add_option("--kernel-tolerance", o->kernel_tolerance, "Kernel: kernel values below this are dropped (default 1e-12)")
      ->check(CLI::Range(1e-300, 0.5));
  sub.add_option("--level-offset", o->level_offset, "Kernel: mesh the kernel sum at (1 - E) of its value on the sphere; 0 = the paper's level set (default 0.05)")
      ->check(CLI::Range(0.0, 0.99));
  sub.add_flag("--keep-cavities", o->keep_cavities, "Kernel: keep inner sheets around enclosed pockets");
  sub.add_option("--close-radius", o->close_radius,
                 "Kernel: close gaps and tunnels of the outside narrower than 2 R sigma before meshing; 0 = off (default " +
                     std::to_string(kDefaultCloseRadius).substr(0, 3) + ")")
      ->check(CLI::Range(0.0, 1000.0));
  sub.add_option("--pocket-radius", o->pocket_radius,
                 "Kernel: fill pockets of the outside reached only through mouths narrower than 2 R sigma (the scan's holes), capping the mouths; 0 = off (default " +
                     std::to_string(kDefaultPocketRadius).substr(0, 3) + ")")
      ->check(CLI::Range(0.0, 1000.0));
  sub.add_flag("--fill-holes", o->fill_holes,
               "Kernel: cap the scan's holes so the surface gets the topology of a closed object (--close-radius " +
                   std::to_string(kHoleFillCloseRadius).substr(0, 3) + " --pocket-radius " + std::to_string(kHoleFillPocketRadius).substr(0, 3) +
                   " unless given); the caps lie up to a hole's half-width from the samples");
  sub.add_option("--start", o->start, "Kernel: solver start, uniform (alpha = 1/n, default; libsvm when over half the points are duplicates) or libsvm (mass C on 1/C points)")
      ->check(CLI::IsMember({"uniform", "libsvm"}));
  sub.add_option("--save-weights", o->save_weights, "Kernel: write the points with 'alpha' and 'status' (0 inside, 1 free SV, 2 outlier) to this PLY");
  return o;
}

MethodOutput run_kernel_method(const KernelCliOptions& opts, const PointCloud& cloud, const GlobalOptions& global, Progress& progress) {
  if (!opts.save_weights.empty()) (void)format_from_extension(opts.save_weights);  // fail before the long run
  KernelOptions ko;
  ko.gamma = opts.gamma;
  ko.spacing_factor = opts.spacing_factor;
  ko.C = opts.C;
  ko.outlier_fraction = opts.outlier_fraction;
  ko.resolution = opts.resolution;
  ko.kkt_tolerance = opts.kkt_tolerance;
  ko.kernel_tolerance = opts.kernel_tolerance;
  ko.level_offset = opts.level_offset;
  ko.fill_cavities = !opts.keep_cavities;
  ko.pocket_radius = opts.fill_holes && opts.pocket_radius == 0.0 ? kHoleFillPocketRadius : opts.pocket_radius;
  ko.close_radius = opts.fill_holes && opts.close_radius == 0.0 ? kHoleFillCloseRadius : opts.close_radius;
  ko.uniform_start = opts.start == "uniform";
  ko.threads = global.threads;
  ko.progress = progress.callback();
  KernelResult r = reconstruct_kernel(cloud, ko);

  if (!opts.save_weights.empty()) {
    PointCloud weights;
    weights.positions = cloud.positions;
    weights.normals = cloud.normals;
    std::vector<double> status(cloud.size());
    for (std::size_t i = 0; i < cloud.size(); ++i) status[i] = static_cast<double>(r.solution.status[i]);
    weights.attributes["alpha"] = r.solution.alpha;
    weights.attributes["status"] = std::move(status);
    write_point_cloud(weights, opts.save_weights);
  }

  const SvddSolution& s = r.solution;
  nlohmann::json summary = {
      {"parameters",
       {{"spacing", r.spacing},
        {"spacing_factor", opts.gamma > 0 ? r.sigma / r.spacing : opts.spacing_factor},
        {"gamma", r.gamma},
        {"sigma", r.sigma},
        {"C", r.C},
        {"nu", 1.0 / (static_cast<double>(cloud.size()) * r.C)},
        {"outlier_fraction", opts.C > 0 ? 1.0 / (static_cast<double>(cloud.size()) * r.C) : opts.outlier_fraction},
        {"kkt_tolerance", r.kkt_tolerance},
        {"kernel_tolerance", opts.kernel_tolerance},
        {"cutoff_radius", s.cutoff_radius},
        {"level_offset", opts.level_offset},
        {"resolution", r.resolution},
        {"cell_size", r.grid.cell_size},
        {"fill_cavities", !opts.keep_cavities},
        {"pocket_radius", r.pocket_radius},
        {"close_radius", r.close_radius},
        {"start", r.uniform_start ? "uniform" : "libsvm"}}},
      {"solver",
       {{"iterations", s.iterations},
        {"converged", s.converged},
        {"kkt_violation", s.kkt_violation},
        {"objective", s.objective},
        {"kernel_rows", s.kernel_rows_computed},
        {"float_rows", s.float_rows},
        {"mean_row_size", s.mean_row_size}}},
      {"support_vectors", s.support_vectors},
      {"free_support_vectors", s.free_support_vectors},
      {"outliers", s.outliers},
      {"radius_sq", r.radius_sq},
      {"radius_sq_free_min", r.radius_sq_min},
      {"radius_sq_free_max", r.radius_sq_max},
      {"iso_radius_sq", r.iso_r_sq},
      {"active_blocks", r.active_blocks},
      {"band_growth_rounds", r.band_growth_rounds},
      {"cavity_components_removed", r.cavity_components_removed},
      {"pockets", {{"cores", r.pocket_cores}, {"lattice_points", r.pocket_points}, {"blocks_added", r.pocket_blocks_added}, {"closed_points", r.closed_points}, {"skipped", r.pocket_search_skipped}}}};
  if (!opts.save_weights.empty()) summary["weights"] = opts.save_weights;
  if (r.pocket_search_skipped && !global.quiet)
    std::fprintf(stderr, "tessera: note: the lattice is over 2^25 points, so --fill-holes/--close-radius/--pocket-radius were not applied; try a lower --resolution\n");
  // A surface in hundreds of pieces means the kernel is narrower than the gaps of an unevenly
  // sampled cloud (the median spacing is set by its dense parts): say so and what to try.
  const std::size_t pieces = r.components_before_fill - r.cavity_components_removed;
  if (pieces > 20 && pieces * 200 > cloud.size()) {
    const double factor = (opts.gamma > 0 ? r.sigma / r.spacing : opts.spacing_factor) * 2.0;
    char hint[256];
    std::snprintf(hint, sizeof hint, "the surface fell apart into %zu pieces: the kernel is narrow for this cloud's uneven sampling; try --spacing-factor %.3g",
                  pieces, factor);
    summary["hint"] = hint;
    if (!global.quiet) std::fprintf(stderr, "tessera: note: %s\n", hint);
  }
  if (!global.quiet && !global.json) {
    std::printf("kernel: spacing %.4g, gamma %.4g (sigma %.4g), C %.4g; %zu iterations%s, %zu support vectors (%zu free, %zu outliers), "
                "R_SV^2 %.6g (free SVs %.6g..%.6g), grid %d cells, %zu blocks, %zu cavit%s removed\n",
                r.spacing, r.gamma, r.sigma, r.C, s.iterations, s.converged ? "" : " (NOT converged)", s.support_vectors,
                s.free_support_vectors, s.outliers, r.radius_sq, r.radius_sq_min, r.radius_sq_max, r.resolution, r.active_blocks,
                r.cavity_components_removed, r.cavity_components_removed == 1 ? "y" : "ies");
  }
  return MethodOutput{std::move(r.mesh), std::move(summary)};
}

}  // namespace tessera::cli
