// bench_kernel — SVDD solver vs LIBSVM 3.24 one-class SVM (-s 2 -t 2) on bunny subsets at the
// same γ, ν and stopping tolerance (issue 4), then the whole kernel pipeline on the bunny.
// Usage: bench_kernel [--skip-libsvm] [--sizes 5000,20000,35947]
// Data: $TESSERA_DATA_DIR or <source>/../shared/data (bunny.points.ply, bunny.ply).

#include <chrono>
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

#ifdef TESSERA_BENCH_LIBSVM
#include <libsvm/svm.h>
#endif

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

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

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows appear as they finish
  bool skip_libsvm = false;
  std::vector<std::size_t> sizes = {5000, 20000, 35947};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--skip-libsvm")) skip_libsvm = true;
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
  std::printf("%8s %10s | %9s %9s %7s %14s | %9s %9s %7s %14s | %7s %9s\n", "n", "gamma", "tessera s", "iters", "SVs", "objective", "libsvm s",
              "iters", "SVs", "objective", "speedup", "rel.diff");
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
    const tessera::SvddSolution sol = tessera::solve_svdd(index, o);
    const double t_ours = seconds_since(t0);
    std::printf("%8zu %10.1f | %9.3f %9zu %7zu %14.10f |", n, gamma, t_ours, sol.iterations, sol.support_vectors, sol.objective);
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
      svm_model* model = svm_train(&prob, &par);
      const double t_lib = seconds_since(t0);
      std::vector<double> a(n, 0.0);
      for (int k = 0; k < model->l; ++k) a[static_cast<std::size_t>((model->SV[k] - nodes.data()) / 4)] = model->sv_coef[0][k] / (nu * static_cast<double>(n));
      const int lib_sv = model->l;
      svm_free_and_destroy_model(&model);
      const double w_lib = objective(p, a, gamma);
      std::printf(" %9.3f %9s %7d %14.10f | %6.1fx %9.2e\n", t_lib, "-", lib_sv, w_lib, t_lib / t_ours, std::abs(sol.objective - w_lib) / w_lib);
    } else {
      std::printf(" (skipped)\n");
    }
#else
    (void)skip_libsvm;
    std::printf(" (LIBSVM not found at build time)\n");
#endif
  }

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
  return 0;
}
