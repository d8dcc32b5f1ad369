// bench_ldt: tessera LDT vs PCL GreedyProjectionTriangulation vs CGAL Advancing Front, on the
// same inputs in the same process, end to end from an in-memory cloud *without* normals
// (tessera: PCA + MST normals, then LDT; PCL: NormalEstimationOMP k = 20, then GP3 with
// mu = 2.5, radius = 3 × mean spacing, 100 neighbours; CGAL: AFSR defaults, no normals).
//
//   bench_ldt [--runs R] [--threads T] [--inputs a,b,...] [--no-pcl] [--no-cgal]
//             [--peer-max-points N]
// Inputs: bunny, bunny_scans_aligned (from the shared data folder, skipped when absent),
// torus1m, torus5m (synthetic torus, uniform random samples), torus1m_blue (the same torus
// with blue-noise samples, the sampling the dissertation's density conditions describe;
// opt-in: sampling it takes ~10 s). Peers are skipped above --peer-max-points
// (default 1,000,000 for PCL and 400,000 for CGAL: AFSR takes minutes beyond that).
// Prints per method: median seconds, faces, components, boundary loops, non-manifold
// edges/vertices, orientation; and the ratios peer / tessera.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/core/heap.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/normals/normals.hpp"
#include "tessera/synth/shapes.hpp"

#ifdef TESSERA_BENCH_PCL
#include <pcl/common/io.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>
#endif
#ifdef TESSERA_BENCH_CGAL
#include <CGAL/Advancing_front_surface_reconstruction.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#endif

#include <sys/resource.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace {

using Clock = std::chrono::steady_clock;
using tessera::PointCloud;
using tessera::TriangleMesh;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::size_t peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<std::size_t>(u.ru_maxrss) * 1024;
}

// The process's peak RSS since the last reset_peak_rss() (Linux: VmHWM, reset by writing 5 to
// /proc/self/clear_refs), so one reconstruction's peak is not hidden by the synthetic
// sampler's or an earlier input's. 0 when the kernel offers neither.
bool reset_peak_rss() {
#if defined(__GLIBC__)
  malloc_trim(0);  // the sampler's and earlier runs' freed heap pages would count as resident
#endif
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (f == nullptr) return false;
  const bool ok = std::fputs("5", f) >= 0;
  return std::fclose(f) == 0 && ok;
}

// A "Vm...:" line of /proc/self/status in bytes (0 if absent).
std::size_t proc_status_bytes(const char* field) {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (f == nullptr) return 0;
  char line[256];
  std::size_t kib = 0;
  const std::size_t len = std::strlen(field);
  while (std::fgets(line, sizeof line, f) != nullptr) {
    if (std::strncmp(line, field, len) == 0) kib = std::strtoull(line + len, nullptr, 10);
  }
  std::fclose(f);
  return kib * 1024;
}

struct Outcome {
  std::string method;
  double seconds = 0.0;
  tessera::MeshStats stats;
  bool ran = false;
  std::size_t first_run_peak_rss = 0;  ///< tessera: VmHWM over its first run (0 = unknown)
  std::size_t resident_before = 0;     ///< VmRSS when that run started (libraries, the input)
};

void print(const Outcome& o, std::size_t n) {
  if (!o.ran) {
    std::printf("  %-10s skipped\n", o.method.c_str());
    return;
  }
  const auto& s = o.stats;
  std::printf("  %-10s %8.3f s  %6.2f us/pt  faces %9zu  used %6.2f%%  comp %5zu  loops %6zu  genus %5ld  "
              "nm-edges %5zu  nm-verts %5zu  oriented %s\n",
              o.method.c_str(), o.seconds, 1e6 * o.seconds / static_cast<double>(n), s.faces,
              100.0 * static_cast<double>(s.vertices - s.isolated_vertices) / static_cast<double>(n), s.components,
              s.boundary_loops, s.genus, s.nonmanifold_edges, s.nonmanifold_vertices,
              s.consistently_oriented ? "yes" : "no");
}

Outcome run_tessera(const PointCloud& cloud, int runs, int threads) {
  Outcome o{"tessera", 0.0, {}, true};
  std::vector<double> times;
  TriangleMesh mesh;
  for (int r = 0; r < runs; ++r) {
    // The first run's peak: later runs also hold the previous run's mesh.
    const bool measure_peak = r == 0 && reset_peak_rss();
    if (measure_peak) o.resident_before = proc_status_bytes("VmRSS:");
    const auto t0 = Clock::now();
    tessera::LdtPipelineResult res = tessera::reconstruct_ldt_from_points(
        cloud, {.normals = tessera::NormalsPolicy::kEstimate, .normals_k = 15, .ldt = {.threads = threads, .progress = {}}});
    times.push_back(seconds_since(t0));
    if (measure_peak) o.first_run_peak_rss = proc_status_bytes("VmHWM:");
    mesh = std::move(res.ldt.mesh);
  }
  o.seconds = median(times);
  o.stats = tessera::mesh_stats(mesh);
  return o;
}

double mean_spacing(const PointCloud& cloud) {
  const tessera::KnnIndex index(cloud.positions);
  const tessera::KnnGraph g = tessera::knn_graph(index, {.k = 1, .threads = 0});
  double sum = 0.0;
  for (double d : g.dist_sq) sum += std::sqrt(d);
  return sum / static_cast<double>(g.dist_sq.size());
}

#ifdef TESSERA_BENCH_PCL
Outcome run_pcl(const PointCloud& cloud, int runs, int threads, double spacing) {
  Outcome o{"pcl-gp3", 0.0, {}, true};
  std::vector<double> times;
  TriangleMesh mesh;
  for (int r = 0; r < runs; ++r) {
    pcl::PointCloud<pcl::PointXYZ>::Ptr pts(new pcl::PointCloud<pcl::PointXYZ>);
    pts->resize(cloud.size());
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const auto c = cloud.positions.col(static_cast<Eigen::Index>(i));
      (*pts)[i] = pcl::PointXYZ(static_cast<float>(c.x()), static_cast<float>(c.y()), static_cast<float>(c.z()));
    }
    const auto t0 = Clock::now();
    pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne;
    ne.setNumberOfThreads(static_cast<unsigned>(threads));
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    ne.setInputCloud(pts);
    ne.setSearchMethod(tree);
    ne.setKSearch(20);
    pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
    ne.compute(*normals);
    pcl::PointCloud<pcl::PointNormal>::Ptr with(new pcl::PointCloud<pcl::PointNormal>);
    pcl::concatenateFields(*pts, *normals, *with);
    pcl::search::KdTree<pcl::PointNormal>::Ptr tree2(new pcl::search::KdTree<pcl::PointNormal>);
    tree2->setInputCloud(with);
    pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
    gp3.setSearchRadius(3.0 * spacing);
    gp3.setMu(2.5);
    gp3.setMaximumNearestNeighbors(100);
    gp3.setMaximumSurfaceAngle(M_PI / 4);
    gp3.setMinimumAngle(M_PI / 18);
    gp3.setMaximumAngle(2 * M_PI / 3);
    gp3.setNormalConsistency(false);
    gp3.setInputCloud(with);
    gp3.setSearchMethod(tree2);
    std::vector<pcl::Vertices> polys;
    gp3.reconstruct(polys);
    times.push_back(seconds_since(t0));
    mesh.vertices = cloud.positions;
    mesh.triangles.clear();
    for (const auto& p : polys) {
      if (p.vertices.size() == 3) mesh.triangles.push_back({static_cast<std::uint32_t>(p.vertices[0]), static_cast<std::uint32_t>(p.vertices[1]),
                                                              static_cast<std::uint32_t>(p.vertices[2])});
    }
  }
  o.seconds = median(times);
  o.stats = tessera::mesh_stats(mesh);
  return o;
}
#endif

#ifdef TESSERA_BENCH_CGAL
Outcome run_cgal(const PointCloud& cloud, int runs) {
  using K = CGAL::Exact_predicates_inexact_constructions_kernel;
  Outcome o{"cgal-afsr", 0.0, {}, true};
  std::vector<double> times;
  TriangleMesh mesh;
  for (int r = 0; r < runs; ++r) {
    std::vector<K::Point_3> pts;
    pts.reserve(cloud.size());
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const auto c = cloud.positions.col(static_cast<Eigen::Index>(i));
      pts.emplace_back(c.x(), c.y(), c.z());
    }
    std::vector<std::array<std::size_t, 3>> facets;
    const auto t0 = Clock::now();
    CGAL::advancing_front_surface_reconstruction(pts.begin(), pts.end(), std::back_inserter(facets));
    times.push_back(seconds_since(t0));
    mesh.vertices = cloud.positions;
    mesh.triangles.clear();
    for (const auto& f : facets) {
      mesh.triangles.push_back({static_cast<std::uint32_t>(f[0]), static_cast<std::uint32_t>(f[1]),
                                static_cast<std::uint32_t>(f[2])});
    }
  }
  o.seconds = median(times);
  o.stats = tessera::mesh_stats(mesh);
  return o;
}
#endif

std::optional<std::filesystem::path> data_file(const std::string& name) {
  std::vector<std::filesystem::path> dirs;
  if (const char* d = std::getenv("TESSERA_DATA_DIR")) dirs.emplace_back(d);
  dirs.emplace_back(std::filesystem::path(TESSERA_SOURCE_DIR) / ".." / "shared" / "data");
  for (const auto& d : dirs) {
    if (std::filesystem::exists(d / name)) return d / name;
  }
  return std::nullopt;
}

}  // namespace

int main(int argc, char** argv) {
  tessera::restart_with_huge_page_heap(argv);  // as `tessera` does: tessera and the peers alike
  tessera::tune_heap_for_large_clouds();  // as `tessera reconstruct` does, so the peak is the CLI's
  int runs = 3, threads = 0;
  bool use_pcl = true, use_cgal = true;
  std::size_t pcl_max = 1000000, cgal_max = 400000;
  std::string inputs = "bunny,bunny_scans_aligned,torus1m";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--runs") runs = std::max(1, std::atoi(next().c_str()));
    else if (a == "--threads") threads = std::atoi(next().c_str());
    else if (a == "--inputs") inputs = next();
    else if (a == "--no-pcl") use_pcl = false;
    else if (a == "--no-cgal") use_cgal = false;
    else if (a == "--peer-max-points") pcl_max = cgal_max = std::stoul(next());
    else {
      std::fprintf(stderr, "usage: bench_ldt [--runs R] [--threads T] [--inputs bunny,bunny_scans_aligned,torus1m,torus1m_blue,torus5m] "
                           "[--no-pcl] [--no-cgal] [--peer-max-points N]\n");
      return 2;
    }
  }
  const int t = threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::printf("bench_ldt: median of %d run(s), %d thread(s), end to end from a cloud without normals\n", runs, t);
  std::stringstream ss(inputs);
  std::string name;
  while (std::getline(ss, name, ',')) {
    PointCloud cloud;
    try {
      if (name == "torus1m" || name == "torus5m" || name == "torus1m_blue") {
        const std::size_t n = name == "torus5m" ? 5000000 : 1000000;
        const auto distribution = name == "torus1m_blue" ? tessera::Distribution::kBlueNoise : tessera::Distribution::kUniform;
        cloud = tessera::sample_shape(tessera::Shape::kTorus, {.n = n, .seed = 1, .noise = 0.0, .distribution = distribution});
      } else {
        const auto path = data_file(name + ".points.ply");
        if (!path) {
          std::printf("%s: data file not found, skipped\n", name.c_str());
          continue;
        }
        cloud = tessera::read_point_cloud(*path);
      }
    } catch (const tessera::Error& e) {
      std::printf("%s: %s\n", name.c_str(), e.what());
      continue;
    }
    cloud.normals.resize(3, 0);
    cloud.attributes.clear();
    const std::size_t n = cloud.size();
    std::printf("%s: %zu points\n", name.c_str(), n);
    const int r = n > 2000000 ? 1 : runs;
    const Outcome tes = run_tessera(cloud, r, t);
    print(tes, n);
    if (tes.first_run_peak_rss > 0) {
      const std::size_t added = tes.first_run_peak_rss - std::min(tes.first_run_peak_rss, tes.resident_before);
      std::printf("  %-10s peak RSS in its first run %.1f MiB, %.1f MiB above the %.1f MiB resident before it"
                  " (libraries, the input cloud) = %.0f bytes/point\n", "", tes.first_run_peak_rss / 1048576.0,
                  added / 1048576.0, tes.resident_before / 1048576.0, static_cast<double>(added) / static_cast<double>(n));
    } else {
      std::printf("  %-10s peak RSS so far %.1f MiB (%.0f bytes/point)\n", "", peak_rss_bytes() / 1048576.0,
                  static_cast<double>(peak_rss_bytes()) / static_cast<double>(n));
    }
    std::vector<Outcome> peers;
#ifdef TESSERA_BENCH_PCL
    if (use_pcl && n <= pcl_max) peers.push_back(run_pcl(cloud, r, t, mean_spacing(cloud)));
    else peers.push_back({"pcl-gp3", 0.0, {}, false});
#else
    peers.push_back({"pcl-gp3", 0.0, {}, false});
#endif
#ifdef TESSERA_BENCH_CGAL
    if (use_cgal && n <= cgal_max) peers.push_back(run_cgal(cloud, n > 100000 ? 1 : r));
    else peers.push_back({"cgal-afsr", 0.0, {}, false});
#else
    peers.push_back({"cgal-afsr", 0.0, {}, false});
#endif
    for (const auto& p : peers) {
      print(p, n);
      if (p.ran) std::printf("  %-10s ratio %s / tessera = %.2fx\n", "", p.method.c_str(), p.seconds / tes.seconds);
    }
    std::fflush(stdout);
  }
  return 0;
}
