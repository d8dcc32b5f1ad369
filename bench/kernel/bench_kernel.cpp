// bench_kernel — SVDD solver vs LIBSVM 3.24 one-class SVM (-s 2 -t 2) on bunny subsets at the
// same γ, ν and stopping tolerance (issue 4), then the whole kernel pipeline on the bunny.
// Then tessera's kernel pipeline vs CGAL 5.5's Poisson reconstruction
// (poisson_surface_reconstruction_delaunay, default parameters, normals from tessera's
// estimator or the scan's own) on the bunny and the SRB scans with ground truth: time and
// Hausdorff distance to the truth for both, in the same run.
// Finally, with --torus N, the whole pipeline on an N-point blue-noise torus (issue 4's 1M case;
// not part of the default run: it takes minutes) with mesh statistics and Hausdorff distance.
// Solve times are wall and CPU (this thread's) seconds, both solvers on one thread: on this
// shared machine the CPU time is the fairer comparison.
// Usage: bench_kernel [--skip-libsvm] [--skip-poisson] [--sizes 5000,20000,35947] [--torus 1000000]
// Data: $TESSERA_DATA_DIR or <source>/../shared/data (bunny.points.ply, bunny.ply).

#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/kernel/reconstruct_kernel.hpp"
#include "tessera/kernel/svdd.hpp"
#include "tessera/neighbors/knn_index.hpp"

#include "tessera/normals/normals.hpp"
#include "tessera/synth/shapes.hpp"

#ifdef TESSERA_BENCH_LIBSVM
#include <libsvm/svm.h>
#endif
#ifdef TESSERA_BENCH_CGAL
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/compute_average_spacing.h>
#include <CGAL/poisson_surface_reconstruction.h>
#endif

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

std::filesystem::path data_dir() {
  if (const char* d = std::getenv("TESSERA_DATA_DIR")) return d;
  return std::filesystem::path(TESSERA_SOURCE_DIR) / ".." / "shared" / "data";
}

// αᵀK̃α with the truncated kernel (error ≤ 1e-12 for Σα = 1), over the support vectors only.
double objective(const Eigen::Matrix3Xd& p, const std::vector<double>& a, double gamma) {
  const tessera::KnnIndex index(p);
  const double r = std::sqrt(std::log(1e12) / gamma);
  std::vector<std::uint32_t> idx;
  std::vector<double> d;
  double w = 0;
  for (Eigen::Index i = 0; i < p.cols(); ++i) {
    if (a[static_cast<std::size_t>(i)] == 0.0) continue;
    index.radius(p.col(i), r, idx, d);
    double s = 0;
    for (std::size_t k = 0; k < idx.size(); ++k) s += a[idx[k]] * std::exp(-gamma * d[k]);
    w += a[static_cast<std::size_t>(i)] * s;
  }
  return w;
}

#ifdef TESSERA_BENCH_CGAL
// CGAL Poisson on points + oriented normals; returns the mesh as a TriangleMesh.
tessera::TriangleMesh cgal_poisson(const tessera::PointCloud& cloud) {
  using K = CGAL::Exact_predicates_inexact_constructions_kernel;
  using Pwn = std::pair<K::Point_3, K::Vector_3>;
  std::vector<Pwn> pts(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto c = static_cast<Eigen::Index>(i);
    pts[i] = {K::Point_3(cloud.positions(0, c), cloud.positions(1, c), cloud.positions(2, c)),
              K::Vector_3(cloud.normals(0, c), cloud.normals(1, c), cloud.normals(2, c))};
  }
  const double spacing = CGAL::compute_average_spacing<CGAL::Sequential_tag>(pts, 6, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<Pwn>()));
  CGAL::Surface_mesh<K::Point_3> sm;
  if (!CGAL::poisson_surface_reconstruction_delaunay(pts.begin(), pts.end(), CGAL::First_of_pair_property_map<Pwn>(),
                                                     CGAL::Second_of_pair_property_map<Pwn>(), sm, spacing))
    return {};
  tessera::TriangleMesh m;
  m.vertices.resize(3, static_cast<Eigen::Index>(sm.number_of_vertices()));
  std::vector<std::uint32_t> remap(sm.num_vertices());
  std::uint32_t k = 0;
  for (auto v : sm.vertices()) {
    const auto& p = sm.point(v);
    m.vertices.col(k) = Eigen::Vector3d(p.x(), p.y(), p.z());
    remap[static_cast<std::size_t>(v)] = k++;
  }
  for (auto f : sm.faces()) {
    tessera::Triangle t{};
    int c = 0;
    for (auto v : sm.vertices_around_face(sm.halfedge(f))) if (c < 3) t[static_cast<std::size_t>(c++)] = remap[static_cast<std::size_t>(v)];
    if (c == 3) m.triangles.push_back(t);
  }
  return m;
}
#endif

void poisson_comparison(bool skip_peer) {
  struct Case {
    const char* points;
    const char* truth;
  };
  const Case cases[] = {{"bunny.points.ply", "bunny.ply"},
                        {"srb_anchor_scan.points.ply", "srb_anchor.ply"},
                        {"srb_dc_scan.points.ply", "srb_dc.ply"}};
  std::printf("\nKernel pipeline (defaults, all cores) vs CGAL Poisson (poisson_surface_reconstruction_delaunay, defaults,\n"
              "one thread, normals from the scan or tessera's estimator; normal time not counted); Hausdorff / mean relative to\n"
              "the truth's bounding-box diagonal, 100k samples each way\n");
  std::printf("%-28s %8s | %8s %9s %5s %5s %8s %8s | %8s %9s %5s %5s %8s %8s\n", "cloud", "n", "kernel s", "faces", "comp", "genus", "Hausd.",
              "mean", "CGAL s", "faces", "comp", "genus", "Hausd.", "mean");
  std::vector<std::string> fill_rows;
  for (const Case& c : cases) {
    const auto pp = data_dir() / c.points, tp = data_dir() / c.truth;
    if (!std::filesystem::exists(pp) || !std::filesystem::exists(tp)) continue;
    const tessera::PointCloud cloud = tessera::read_point_cloud(pp);
    const tessera::TriangleMesh truth = tessera::read_mesh(tp);
    auto t0 = Clock::now();
    const tessera::KernelResult r = tessera::reconstruct_kernel(cloud, {});
    const double t_k = seconds_since(t0);
    const tessera::MeshStats sk = tessera::mesh_stats(r.mesh);
    const tessera::DistanceStats dk = tessera::surface_distance(r.mesh, truth, {.samples = 100000});
    std::printf("%-28s %8zu | %8.2f %9zu %5zu %5ld %8.4f %8.5f |", c.points, cloud.size(), t_k, sk.faces, sk.components, sk.genus, dk.hausdorff_relative,
                dk.mean_relative);
    {
      // The same cloud with --fill-holes (docs/kernel.md, "Handles from the scan's holes"), printed
      // after the Poisson columns so the table keeps its shape.
      tessera::KernelOptions fo;
      fo.close_radius = tessera::kHoleFillCloseRadius;
      fo.pocket_radius = tessera::kHoleFillPocketRadius;
      const auto tf = Clock::now();
      const tessera::KernelResult rf = tessera::reconstruct_kernel(cloud, fo);
      const double t_f = seconds_since(tf);
      const tessera::MeshStats sf = tessera::mesh_stats(rf.mesh);
      const tessera::DistanceStats df = tessera::surface_distance(rf.mesh, truth, {.samples = 100000});
      fill_rows.push_back(std::string(c.points) + ": kernel --fill-holes " + std::to_string(t_f).substr(0, 5) + " s, " + std::to_string(sf.faces) +
                          " faces, " + std::to_string(sf.components) + " comp, genus " + std::to_string(sf.genus) + ", Hausdorff " +
                          std::to_string(df.hausdorff_relative).substr(0, 6) + ", mean " + std::to_string(df.mean_relative).substr(0, 7));
    }
#ifdef TESSERA_BENCH_CGAL
    if (!skip_peer) {
      const tessera::PointCloud oriented = tessera::with_oriented_normals(cloud);
      t0 = Clock::now();
      const tessera::TriangleMesh pm = cgal_poisson(oriented);
      const double t_p = seconds_since(t0);
      if (pm.triangles.empty()) {
        std::printf(" %8.2f (failed)\n", t_p);
        continue;
      }
      const tessera::MeshStats sp = tessera::mesh_stats(pm);
      const tessera::DistanceStats dp = tessera::surface_distance(pm, truth, {.samples = 100000});
      std::printf(" %8.2f %9zu %5zu %5ld %8.4f %8.5f\n", t_p, sp.faces, sp.components, sp.genus, dp.hausdorff_relative, dp.mean_relative);
    } else {
      std::printf(" (skipped)\n");
    }
#else
    (void)skip_peer;
    std::printf(" (CGAL not found at build time)\n");
#endif
  }
  for (const std::string& row : fill_rows) std::printf("  %s\n", row.c_str());
}

// The whole kernel pipeline on a large sampled torus, stage by stage.
void torus_pipeline(std::size_t n) {
  std::printf("\nWhole pipeline on a %zu-point blue-noise torus (seed 1), defaults, all cores\n", n);
  auto t0 = Clock::now();
  const tessera::PointCloud cloud = tessera::sample_shape(tessera::Shape::kTorus, {.n = n, .seed = 1});
  std::printf("  sampling %.1f s (not counted)\n", seconds_since(t0));
  tessera::KernelOptions ko;
  double last = 0.0;
  std::string stage;
  auto t_stage = Clock::now();
  ko.progress = [&](std::string_view s, double f) {
    if (s != stage) {
      if (!stage.empty()) std::printf("  %-10s %.1f s\n", stage.c_str(), seconds_since(t_stage));
      stage = std::string(s);
      t_stage = Clock::now();
    }
    last = f;
  };
  t0 = Clock::now();
  const tessera::KernelResult r = tessera::reconstruct_kernel(cloud, ko);
  const double t_all = seconds_since(t0);
  if (!stage.empty()) std::printf("  %-10s %.1f s\n", stage.c_str(), seconds_since(t_stage));
  (void)last;
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  std::printf("  total %.1f s: %zu iterations (converged %s), %zu SVs, %zu blocks, %zu faces, %zu components, genus %ld, manifold %s\n", t_all,
              r.solution.iterations, r.solution.converged ? "yes" : "no", r.solution.support_vectors, r.active_blocks, st.faces, st.components,
              st.genus, st.manifold ? "yes" : "no");
  const tessera::DistanceStats d = tessera::surface_distance(r.mesh, tessera::truth_mesh(tessera::Shape::kTorus, {.target_faces = 400000}),
                                                             {.samples = 200000});
  std::printf("  Hausdorff to the true torus %.4f of the diagonal, mean %.5f\n", d.hausdorff_relative, d.mean_relative);
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows appear as they finish
  bool skip_libsvm = false, skip_poisson = false;
  std::size_t torus_n = 0;
  std::vector<std::size_t> sizes = {5000, 20000, 35947};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--skip-libsvm")) skip_libsvm = true;
    if (!std::strcmp(argv[i], "--skip-poisson")) skip_poisson = true;
    if (!std::strcmp(argv[i], "--torus") && i + 1 < argc) torus_n = std::strtoul(argv[++i], nullptr, 10);
    if (!std::strcmp(argv[i], "--sizes") && i + 1 < argc) {
      sizes.clear();
      for (char* tok = std::strtok(argv[++i], ","); tok; tok = std::strtok(nullptr, ",")) sizes.push_back(std::strtoul(tok, nullptr, 10));
    }
  }
  const auto points_path = data_dir() / "bunny.points.ply";
  const auto truth_path = data_dir() / "bunny.ply";
  if (!std::filesystem::exists(points_path)) {
    std::printf("bench_kernel: %s not found, nothing to do (set TESSERA_DATA_DIR)\n", points_path.string().c_str());
    return 0;
  }
  const tessera::PointCloud bunny = tessera::read_point_cloud(points_path);
  const double nu = 0.02, libsvm_eps = 1e-3;
  std::printf("SVDD solve, Stanford bunny subsets (every k-th point), gamma = 1/(2 (4 s)^2), nu = %.2f, LIBSVM -e %.0e\n", nu, libsvm_eps);
  std::printf("(the full-size row uses the issue's exact gamma 31250); tessera's KKT tolerance = eps/(nu n), the same rule on its scale\n");
  std::printf("%8s %10s | %9s %8s %9s %7s %14s | %9s %8s %7s %14s | %7s %7s %9s\n", "n", "gamma", "tessera s", "cpu s", "iters", "SVs", "objective",
              "libsvm s", "cpu s", "SVs", "objective", "speedup", "cpu", "rel.diff");
  std::string row_types;
  for (std::size_t n : sizes) {
    n = std::min<std::size_t>(n, bunny.size());
    const std::size_t stride = bunny.size() / n;
    Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(n));
    for (std::size_t i = 0; i < n; ++i) p.col(static_cast<Eigen::Index>(i)) = bunny.positions.col(static_cast<Eigen::Index>(i * stride));
    const tessera::KnnIndex index(p);
    const double s = tessera::median_spacing(index);
    const double gamma = n == bunny.size() ? 31250.0 : tessera::gamma_from_spacing(s, 4.0);
    tessera::SvddOptions o;
    o.gamma = gamma;
    o.C = 1.0 / (nu * static_cast<double>(n));
    o.kkt_tolerance = libsvm_eps / (nu * static_cast<double>(n));
    o.threads = 1;
    auto t0 = Clock::now();
    double c0 = thread_cpu_seconds();
    const tessera::SvddSolution sol = tessera::solve_svdd(index, o);
    const double t_ours = seconds_since(t0), c_ours = thread_cpu_seconds() - c0;
    std::printf("%8zu %10.1f | %9.3f %8.3f %9zu %7zu %14.10f |", n, gamma, t_ours, c_ours, sol.iterations, sol.support_vectors, sol.objective);
    row_types += " " + std::to_string(n) + (sol.float_rows ? ": float" : ": double");
#ifdef TESSERA_BENCH_LIBSVM
    if (!skip_libsvm) {
      svm_set_print_string_function([](const char*) {});
      std::vector<svm_node> nodes(4 * n);
      std::vector<svm_node*> rows(n);
      std::vector<double> y(n, 1.0);
      for (std::size_t i = 0; i < n; ++i) {
        for (int d = 0; d < 3; ++d) nodes[4 * i + d] = svm_node{d + 1, p(d, static_cast<Eigen::Index>(i))};
        nodes[4 * i + 3] = svm_node{-1, 0.0};
        rows[i] = &nodes[4 * i];
      }
      svm_problem prob{static_cast<int>(n), y.data(), rows.data()};
      svm_parameter par{};
      par.svm_type = ONE_CLASS;
      par.kernel_type = RBF;
      par.gamma = gamma;
      par.nu = nu;
      par.cache_size = 2000;
      par.eps = libsvm_eps;
      par.shrinking = 1;
      t0 = Clock::now();
      c0 = thread_cpu_seconds();
      svm_model* model = svm_train(&prob, &par);
      const double t_lib = seconds_since(t0), c_lib = thread_cpu_seconds() - c0;
      std::vector<double> a(n, 0.0);
      for (int k = 0; k < model->l; ++k) a[static_cast<std::size_t>((model->SV[k] - nodes.data()) / 4)] = model->sv_coef[0][k] / (nu * static_cast<double>(n));
      const int lib_sv = model->l;
      svm_free_and_destroy_model(&model);
      const double w_lib = objective(p, a, gamma);
      std::printf(" %9.3f %8.3f %7d %14.10f | %6.1fx %6.1fx %9.2e\n", t_lib, c_lib, lib_sv, w_lib, t_lib / t_ours, c_lib / c_ours,
                  std::abs(sol.objective - w_lib) / w_lib);
    } else {
      std::printf(" (skipped)\n");
    }
#else
    (void)skip_libsvm;
    std::printf(" (LIBSVM not found at build time)\n");
#endif
  }

  std::printf("tessera's kernel rows (float when the KKT tolerance >= %.2g, svdd.hpp):%s\n", tessera::kFloatRowsMinTolerance,
              row_types.c_str());

  std::printf("\nWhole pipeline on the bunny (%zu points), default parameters, resolution 256, all cores\n", bunny.size());
  tessera::KernelOptions ko;
  ko.resolution = 256;
  auto t0 = Clock::now();
  const tessera::KernelResult r = tessera::reconstruct_kernel(bunny, ko);
  const double t_all = seconds_since(t0);
  const tessera::MeshStats st = tessera::mesh_stats(r.mesh);
  std::printf("  %.2f s: gamma %.5g, C %.4g, %zu iterations, %zu SVs, %zu blocks, %zu faces, %zu components, genus %ld, manifold %s\n", t_all,
              r.gamma, r.C, r.solution.iterations, r.solution.support_vectors, r.active_blocks, st.faces, st.components, st.genus,
              st.manifold ? "yes" : "no");
  if (std::filesystem::exists(truth_path)) {
    const tessera::DistanceStats d = tessera::surface_distance(r.mesh, tessera::read_mesh(truth_path), {.samples = 100000});
    std::printf("  Hausdorff to bunny.ply %.4f of the diagonal, mean %.5f\n", d.hausdorff_relative, d.mean_relative);
  }
  poisson_comparison(skip_poisson);
  if (torus_n > 0) torus_pipeline(torus_n);
  return 0;
}
