// bench_io: write and read throughput of the file formats, from the page cache.
//   bench_io [--points N] [--text-points N] [--runs R] [--dir DIR]
// Defaults: a 10M-point binary PLY (doubles, as tessera writes it; plus a float32 file
// as scanners write it), and 2M points of text (XYZ, ascii PLY, OBJ). Each file is written
// and read `runs` times (median reported, in MB/s of file bytes). The first write of each
// file warms the page cache, so reads never touch the disk.

#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// User + system CPU seconds of this process: on a shared machine the wall clock also
/// counts time spent waiting for a core, this does not.
double cpu_seconds() {
  timespec ts{};
  ::clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// Times one call: wall and CPU seconds.
template <typename F>
std::pair<double, double> timed(F&& f) {
  const auto t0 = Clock::now();
  const double c0 = cpu_seconds();
  f();
  return {seconds_since(t0), cpu_seconds() - c0};
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

tessera::PointCloud make_cloud(std::size_t n, bool normals, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  tessera::PointCloud c;
  c.positions.resize(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index j = 0; j < c.positions.cols(); ++j) c.positions.col(j) = Eigen::Vector3d(u(rng), u(rng), u(rng));
  if (normals) c.normals = c.positions.colwise().normalized();
  return c;
}

/// A float32 x,y,z binary PLY, the layout of most scans (written here, not by tessera).
void write_float_ply(const tessera::PointCloud& c, const fs::path& path) {
  std::string header = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(c.size()) +
                       "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  std::vector<float> body(3 * c.size());
  for (std::size_t i = 0; i < body.size(); ++i) body[i] = static_cast<float>(c.positions.data()[i]);
  std::ofstream out(path, std::ios::binary);
  out.write(header.data(), static_cast<std::streamsize>(header.size()));
  out.write(reinterpret_cast<const char*>(body.data()), static_cast<std::streamsize>(body.size() * sizeof(float)));
}

struct Row {
  std::string what;
  double megabytes;
  std::vector<double> times;  ///< wall seconds per run
  std::vector<double> cpu;    ///< CPU seconds per run
  void add(std::pair<double, double> t) {
    times.push_back(t.first);
    cpu.push_back(t.second);
  }
};

void print(const Row& r) {
  const double t = median(r.times);
  const double c = median(r.cpu);
  std::printf("%-30s %7.1f MB  wall median %6.3f s %7.1f MB/s | cpu median %6.3f s %7.1f MB/s | wall runs:", r.what.c_str(),
              r.megabytes, t, r.megabytes / t, c, r.megabytes / c);
  for (double s : r.times) std::printf(" %.3f", s);
  std::printf("\n");
  std::fflush(stdout);
}

void bench_format(const tessera::PointCloud& cloud, const fs::path& path, tessera::FileFormat format, const char* label,
                  int runs) {
  Row w{std::string(label) + " write", 0.0, {}, {}};
  Row r{std::string(label) + " read", 0.0, {}, {}};
  for (int i = 0; i < runs; ++i) w.add(timed([&] { tessera::write_point_cloud(cloud, path, {.format = format}); }));
  w.megabytes = r.megabytes = static_cast<double>(fs::file_size(path)) / 1e6;
  std::size_t n = 0;
  for (int i = 0; i < runs; ++i) r.add(timed([&] { n = tessera::read_geometry(path).num_vertices(); }));
  if (n != cloud.size()) {
    std::fprintf(stderr, "bench_io: %s read back %zu of %zu points\n", label, n, cloud.size());
    std::exit(1);
  }
  print(w);
  print(r);
  fs::remove(path);
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t points = 10'000'000;
  std::size_t text_points = 2'000'000;
  int runs = 5;
  fs::path dir = fs::temp_directory_path();
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--points") points = std::stoull(argv[i + 1]);
    else if (a == "--text-points") text_points = std::stoull(argv[i + 1]);
    else if (a == "--runs") runs = std::max(1, std::atoi(argv[i + 1]));
    else if (a == "--dir") dir = argv[i + 1];
    else {
      std::fprintf(stderr, "usage: bench_io [--points N] [--text-points N] [--runs R] [--dir DIR]\n");
      return 2;
    }
  }
  try {
    std::printf("bench_io: %zu binary points, %zu text points, %d runs, files in %s (seed 7)\n", points, text_points, runs,
                dir.c_str());
    const fs::path base = dir / ("tessera-bench-io-" + std::to_string(::getpid()));
    {
      const tessera::PointCloud cloud = make_cloud(points, false, 7);
      bench_format(cloud, base.string() + ".ply", tessera::FileFormat::kPlyBinary, "ply binary (double xyz)", runs);
      const fs::path fpath = base.string() + "-float.ply";
      write_float_ply(cloud, fpath);
      Row r{"ply binary (float xyz) read", static_cast<double>(fs::file_size(fpath)) / 1e6, {}, {}};
      for (int i = 0; i < runs; ++i) r.add(timed([&] { tessera::read_geometry(fpath); }));
      print(r);
      fs::remove(fpath);
    }
    const tessera::PointCloud text = make_cloud(text_points, true, 8);
    bench_format(text, base.string() + ".xyz", tessera::FileFormat::kXyz, "xyz (x y z nx ny nz)", runs);
    bench_format(text, base.string() + "-a.ply", tessera::FileFormat::kPlyAscii, "ply ascii (xyz + normals)", runs);
    bench_format(text, base.string() + ".obj", tessera::FileFormat::kObj, "obj (v + vn)", runs);
  } catch (const tessera::Error& e) {
    std::fprintf(stderr, "bench_io: %s\n", e.what());
    return 1;
  }
  return 0;
}
