// bench_normals: tessera normals (index, kNN, PCA, orientation) against PCL's
// NormalEstimationOMP (k = 15) and CGAL's pca_estimate_normals + mst_orient_normals on the
// same inputs in the same run. Prints per-stage medians, ratios and orientation quality.
//
//   bench_normals [--reps N] [--threads T] [--big N] [--no-peers-big] [--no-peers] [--big-only] [--knn-k K]
//                 [--inputs LIST]
//
// --inputs picks inputs by name, comma-separated: torus (200k), scans (bunny_scans_aligned),
// big (the 1M torus as generated and Morton-sorted); default all three. The last lines
// summarise the estimation ratios against PCL.
//
// Each stage prints its wall-time median and, in brackets, the process CPU time median
// (all threads; compare variants by CPU with --threads 1 on a loaded machine).
//
// Inputs: sample_shape torus (uniform, 200k points; exact normals → orientation share),
// the aligned Stanford bunny scans (362k, when ../shared/data exists), and a 1M-point torus
// for the "1M points in under 1.5 s" target (peers run on it too unless --no-peers-big).

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "tessera/io/io.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"
#include "tessera/synth/shapes.hpp"

#ifdef TESSERA_BENCH_PCL
#include <pcl/features/normal_3d_omp.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#endif

#ifdef TESSERA_BENCH_CGAL
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/mst_orient_normals.h>
#include <CGAL/pca_estimate_normals.h>
#include <CGAL/property_map.h>

#include <tuple>
#endif

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n == 0 ? 0.0 : (n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

struct Input {
  std::string name;
  tessera::PointCloud cloud;  // normals = truth (outward) when known, else empty
};

// Share of normals agreeing (n·t > 0) with the truth, over the first `count` entries.
double agree_share(const Eigen::Matrix3Xd& normals, const Eigen::Matrix3Xd& truth) {
  if (truth.cols() == 0) return -1.0;
  std::size_t ok = 0;
  for (Eigen::Index i = 0; i < truth.cols(); ++i) ok += normals.col(i).dot(truth.col(i)) > 0.0 ? 1 : 0;
  return static_cast<double>(ok) / static_cast<double>(truth.cols());
}

void print_machine(int threads) {
  std::string model = "unknown CPU";
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);) {
    if (line.rfind("model name", 0) == 0) {
      model = line.substr(line.find(':') + 2);
      break;
    }
  }
  double load = -1.0;
  std::ifstream la("/proc/loadavg");
  la >> load;
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char date[64];
  std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
  std::printf("machine: %s, %u hardware threads, load average %.2f, %s; threads used: %d\n", model.c_str(),
              std::thread::hardware_concurrency(), load, date, threads);
}

struct TesseraTimes {
  double index = 0, knn = 0, pca = 0, orient = 0;
  double cpu_index = 0, cpu_knn = 0, cpu_pca = 0, cpu_orient = 0;
  double estimate() const { return index + knn + pca; }
  double total() const { return index + knn + pca + orient; }
};

std::size_t g_extra_knn_k = 0;  // --knn-k: also time knn_graph with this k (the LDT pipeline's 32)

struct Summary {
  std::string input;
  double pca_cpu = 0, estimate = 0, estimate_cpu = 0, pcl = -1, pcl_cpu = -1;
};
std::vector<Summary> g_summary;

void run_one(const Input& in, int reps, int threads, bool peers) {
  const std::size_t n = in.cloud.size();
  std::printf("\n--- %s: %zu points, k = 15, %d repetitions (medians) ---\n", in.name.c_str(), n, reps);
  tessera::PointCloud positions;
  positions.positions = in.cloud.positions;

  std::vector<double> t_index, t_knn, t_pca, t_orient, c_index, c_knn, c_pca, c_orient;
  Eigen::Matrix3Xd ours;
  tessera::OrientResult last_orient;
  for (int r = 0; r < reps; ++r) {
    auto t0 = Clock::now();
    double c0 = cpu_seconds();
    const tessera::KnnIndex index(positions.positions);
    t_index.push_back(seconds_since(t0));
    c_index.push_back(cpu_seconds() - c0);
    t0 = Clock::now();
    c0 = cpu_seconds();
    const auto graph = tessera::knn_graph(index, {.k = 15, .threads = threads});
    t_knn.push_back(seconds_since(t0));
    c_knn.push_back(cpu_seconds() - c0);
    t0 = Clock::now();
    c0 = cpu_seconds();
    auto est = tessera::estimate_normals_with_graph(positions, graph, {.k = 15, .threads = threads, .progress = {}});
    t_pca.push_back(seconds_since(t0));
    c_pca.push_back(cpu_seconds() - c0);
    tessera::PointCloud with = positions;
    with.normals = std::move(est.normals);
    t0 = Clock::now();
    c0 = cpu_seconds();
    last_orient = tessera::orient_normals_with_graph(
        with, graph, {.k = 15, .max_normal_alignment = 0.25, .bridge_factor = 2.0, .threads = threads, .progress = {}});
    t_orient.push_back(seconds_since(t0));
    c_orient.push_back(cpu_seconds() - c0);
    ours = last_orient.normals;
  }
  if (g_extra_knn_k > 0) {
    const tessera::KnnIndex index(positions.positions);
    std::vector<double> t, c;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = Clock::now();
      const double c0 = cpu_seconds();
      const auto graph = tessera::knn_graph(index, {.k = g_extra_knn_k, .threads = threads});
      t.push_back(seconds_since(t0));
      c.push_back(cpu_seconds() - c0);
    }
    std::printf("tessera   knn_graph k = %zu: %.3f s [cpu %.3f]\n", g_extra_knn_k, median(t), median(c));
  }
  // The public entry point on the cloud as given (it sorts an unsorted cloud internally):
  // this is the estimation time compared with the peers.
  std::vector<double> t_public, c_public;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = Clock::now();
    const double c0 = cpu_seconds();
    const auto est = tessera::estimate_normals(positions, {.k = 15, .threads = threads, .progress = {}});
    t_public.push_back(seconds_since(t0));
    c_public.push_back(cpu_seconds() - c0);
  }
  const double t_est = median(t_public), c_est = median(c_public);
  TesseraTimes tt{median(t_index), median(t_knn), median(t_pca), median(t_orient),
                  median(c_index), median(c_knn), median(c_pca), median(c_orient)};
  std::printf("tessera   index %.3f s [cpu %.3f] | knn %.3f s [%.3f] | pca %.3f s [%.3f] | estimate (index+knn+pca) %.3f s | "
              "orient %.3f s [%.3f] | total %.3f s\n",
              tt.index, tt.cpu_index, tt.knn, tt.cpu_knn, tt.pca, tt.cpu_pca, tt.estimate(), tt.orient, tt.cpu_orient,
              tt.total());
  std::printf("tessera   estimate_normals(cloud) %.3f s [cpu %.3f] (the estimation compared below) | + orient = %.3f s\n",
              t_est, c_est, t_est + tt.orient);
  g_summary.push_back({in.name, tt.cpu_pca, t_est, c_est, -1, -1});
  const double our_share = agree_share(ours, in.cloud.normals);
  if (our_share >= 0) {
    std::printf("tessera   orientation vs truth: %.5f correct; %zu components, orientable %d\n", our_share,
                last_orient.components, last_orient.orientable ? 1 : 0);
  }
  if (!peers) return;

#ifdef TESSERA_BENCH_PCL
  {
    pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
    pc->resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const auto j = static_cast<Eigen::Index>(i);
      (*pc)[i] = pcl::PointXYZ(static_cast<float>(in.cloud.positions(0, j)), static_cast<float>(in.cloud.positions(1, j)),
                               static_cast<float>(in.cloud.positions(2, j)));
    }
    std::vector<double> t_pcl, c_pcl;
    for (int r = 0; r < reps; ++r) {
      pcl::PointCloud<pcl::Normal> out;
      const auto t0 = Clock::now();
      const double c0 = cpu_seconds();
      pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne(static_cast<unsigned>(threads));
      pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
      ne.setSearchMethod(tree);
      ne.setInputCloud(pc);
      ne.setKSearch(15);
      ne.compute(out);
      t_pcl.push_back(seconds_since(t0));
      c_pcl.push_back(cpu_seconds() - c0);
    }
    const double tp = median(t_pcl), cp = median(c_pcl);
    g_summary.back().pcl = tp;
    g_summary.back().pcl_cpu = cp;
    std::printf("PCL       NormalEstimationOMP (k = 15, tree build included, no orientation) %.3f s [cpu %.3f]  ->  "
                "tessera estimation is %.2fx faster (%.2fx in CPU time)\n",
                tp, cp, tp / t_est, cp / c_est);
  }
#else
  std::printf("PCL       not built (install libpcl-dev: make bench)\n");
#endif

#ifdef TESSERA_BENCH_CGAL
  {
    using K = CGAL::Exact_predicates_inexact_constructions_kernel;
    using PNI = std::tuple<K::Point_3, K::Vector_3, std::size_t>;
    const auto params = CGAL::parameters::point_map(CGAL::Nth_of_tuple_property_map<0, PNI>())
                            .normal_map(CGAL::Nth_of_tuple_property_map<1, PNI>());
    std::vector<double> t_pca_cgal, t_mst;
    double share = -1.0;
    std::size_t unoriented = 0;
    const int cgal_reps = n > 500000 ? 1 : std::max(1, reps / 2);
    for (int r = 0; r < cgal_reps; ++r) {
      std::vector<PNI> pts(n);
      for (std::size_t i = 0; i < n; ++i) {
        const auto j = static_cast<Eigen::Index>(i);
        pts[i] = PNI(K::Point_3(in.cloud.positions(0, j), in.cloud.positions(1, j), in.cloud.positions(2, j)),
                     K::Vector_3(0, 0, 0), i);
      }
      auto t0 = Clock::now();
      CGAL::pca_estimate_normals<CGAL::Parallel_if_available_tag>(pts, 15, params);
      t_pca_cgal.push_back(seconds_since(t0));
      t0 = Clock::now();
      const auto first_unoriented = CGAL::mst_orient_normals(pts, 15, params);
      t_mst.push_back(seconds_since(t0));
      unoriented = static_cast<std::size_t>(pts.end() - first_unoriented);
      if (in.cloud.normals.cols() > 0) {
        std::size_t ok = 0;
        for (const auto& p : pts) {
          const auto& v = std::get<1>(p);
          const auto j = static_cast<Eigen::Index>(std::get<2>(p));
          ok += v.x() * in.cloud.normals(0, j) + v.y() * in.cloud.normals(1, j) + v.z() * in.cloud.normals(2, j) > 0 ? 1 : 0;
        }
        share = static_cast<double>(ok) / static_cast<double>(n);
      }
    }
    const double tc = median(t_pca_cgal), tm = median(t_mst);
#ifdef CGAL_LINKED_WITH_TBB
    const char* conc = "parallel";
#else
    const char* conc = "sequential";
#endif
    std::printf("CGAL      pca_estimate_normals (%s) %.3f s  ->  tessera estimation is %.2fx faster\n", conc, tc,
                tc / t_est);
    std::printf("CGAL      mst_orient_normals %.3f s (%d run%s)  ->  tessera orientation is %.2fx faster "
                "(%.2fx counting our kNN graph too)\n",
                tm, cgal_reps, cgal_reps == 1 ? "" : "s", tm / tt.orient, tm / (tt.orient + tt.knn));
    if (share >= 0) {
      std::printf("CGAL      orientation vs truth: %.5f correct; %zu points left unoriented\n", share, unoriented);
    }
  }
#else
  std::printf("CGAL      not built (install libcgal-dev: make bench)\n");
#endif
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 5, threads = 0;
  std::size_t big = 1000000;
  bool peers_big = true, peers = true, small = true;
  std::string inputs_arg;
  for (int a = 1; a < argc; ++a) {
    if (!std::strcmp(argv[a], "--reps") && a + 1 < argc) reps = std::max(1, std::atoi(argv[++a]));
    else if (!std::strcmp(argv[a], "--threads") && a + 1 < argc) threads = std::atoi(argv[++a]);
    else if (!std::strcmp(argv[a], "--big") && a + 1 < argc) big = std::strtoull(argv[++a], nullptr, 10);
    else if (!std::strcmp(argv[a], "--no-peers-big")) peers_big = false;
    else if (!std::strcmp(argv[a], "--no-peers")) peers = peers_big = false;
    else if (!std::strcmp(argv[a], "--big-only")) small = false;
    else if (!std::strcmp(argv[a], "--knn-k") && a + 1 < argc) g_extra_knn_k = std::strtoull(argv[++a], nullptr, 10);
    else if (!std::strcmp(argv[a], "--inputs") && a + 1 < argc) inputs_arg = argv[++a];
    else {
      std::fprintf(stderr, "usage: bench_normals [--reps N] [--threads T] [--big N] [--no-peers-big] [--no-peers] [--big-only] "
                           "[--knn-k K] [--inputs torus,scans,big]\n");
      return 2;
    }
  }
  bool use_torus = small, use_scans = small, use_big = big > 0;
  if (!inputs_arg.empty()) {
    use_torus = use_scans = use_big = false;
    std::size_t from = 0;
    while (from <= inputs_arg.size()) {
      const std::size_t to = std::min(inputs_arg.find(',', from), inputs_arg.size());
      const std::string name = inputs_arg.substr(from, to - from);
      if (name == "torus") use_torus = true;
      else if (name == "scans") use_scans = true;
      else if (name == "big") use_big = true;
      else {
        std::fprintf(stderr, "bench_normals: unknown input '%s' (torus, scans, big)\n", name.c_str());
        return 2;
      }
      from = to + 1;
    }
    if (use_big && big == 0) big = 1000000;
  }
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  print_machine(threads);

  std::vector<Input> inputs;
  if (use_torus) inputs.push_back({"torus (sample_shape uniform, seed 1)",
                    tessera::sample_shape(tessera::Shape::kTorus,
                                          {.n = 200000, .seed = 1, .noise = 0.0, .distribution = tessera::Distribution::kUniform})});
  const std::filesystem::path data = std::filesystem::path(TESSERA_SOURCE_DIR) / ".." / "shared" / "data";
  const auto scans = data / "bunny_scans_aligned.points.ply";
  if (use_scans && std::filesystem::exists(scans)) {
    auto cloud = tessera::read_point_cloud(scans);
    cloud.normals.resize(3, 0);
    inputs.push_back({"bunny_scans_aligned (10 real range scans)", std::move(cloud)});
  }
  for (const auto& in : inputs) run_one(in, reps, threads, peers);
  if (use_big) {
    const Input in{"torus " + std::to_string(big) + " points (sample_shape uniform, seed 2)",
                   tessera::sample_shape(tessera::Shape::kTorus,
                                         {.n = big, .seed = 2, .noise = 0.0, .distribution = tessera::Distribution::kUniform})};
    run_one(in, std::max(1, reps / 2 + 1), threads, peers_big);
    // `tessera reconstruct` and `tessera normals` hand the stage a Morton-sorted cloud (the
    // io reader's spatial order); the same points in that order, tessera only.
    Input sorted{"same torus, Morton-sorted (the CLI's order)", {}};
    const auto order = tessera::spatial_order(in.cloud.positions, threads);
    sorted.cloud.positions.resize(3, static_cast<Eigen::Index>(big));
    sorted.cloud.normals.resize(3, static_cast<Eigen::Index>(big));
    for (std::size_t s = 0; s < order.size(); ++s) {
      sorted.cloud.positions.col(static_cast<Eigen::Index>(s)) = in.cloud.positions.col(order[s]);
      sorted.cloud.normals.col(static_cast<Eigen::Index>(s)) = in.cloud.normals.col(order[s]);
    }
    run_one(sorted, std::max(1, reps / 2 + 1), threads, false);
  }
  std::printf("\n--- summary (medians; estimation = estimate_normals(cloud): index + kNN + PCA) ---\n");
  for (const auto& s : g_summary) {
    std::printf("%-48s pca cpu %.3f s | estimation %.3f s [cpu %.3f]", s.input.c_str(), s.pca_cpu, s.estimate, s.estimate_cpu);
    if (s.pcl > 0) {
      std::printf(" | PCL %.3f s [cpu %.3f] -> %.2fx (%.2fx cpu)", s.pcl, s.pcl_cpu, s.pcl / s.estimate, s.pcl_cpu / s.estimate_cpu);
    }
    std::printf("\n");
  }
  return 0;
}
