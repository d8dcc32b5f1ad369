// bench_mc — marching cubes alone (src/mc, issue 4) on analytic signed-distance fields: a
// sphere and a torus in the unit cube at 128³, 256³ and 512³ cells, only the narrow band of
// 8³-cell blocks the surface can cross. Reports time, blocks and triangles.
// Usage: bench_mc [Google Benchmark flags], e.g. --benchmark_repetitions=3

#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "tessera/mc/marching_cubes.hpp"

namespace {

enum class Field { kSphere = 0, kTorus = 1 };

// Signed distance (negative inside) to a sphere of radius 0.35 or a torus with radii
// 0.3 / 0.12, both centred in [0, 1]³.
double sdf(Field f, double x, double y, double z) {
  x -= 0.5, y -= 0.5, z -= 0.5;
  if (f == Field::kSphere) return std::sqrt(x * x + y * y + z * z) - 0.35;
  const double q = std::sqrt(x * x + y * y) - 0.3;
  return std::sqrt(q * q + z * z) - 0.12;
}

tessera::GridSpec grid_for(int resolution) {
  tessera::GridSpec g;
  g.origin = Eigen::Vector3d::Zero();
  g.cell_size = 1.0 / resolution;
  g.cells = {resolution, resolution, resolution};
  return g;
}

// Blocks whose box can meet the surface: |sdf(centre)| ≤ half-diagonal (an SDF is 1-Lipschitz).
std::vector<tessera::LatticeIndex> band(Field f, const tessera::GridSpec& g, int block_cells) {
  std::vector<tessera::LatticeIndex> out;
  const int nb = (g.cells[0] + block_cells - 1) / block_cells;
  const double side = block_cells * g.cell_size;
  const double half_diag = 0.5 * std::sqrt(3.0) * side;
  for (int k = 0; k < nb; ++k)
    for (int j = 0; j < nb; ++j)
      for (int i = 0; i < nb; ++i)
        if (std::abs(sdf(f, (i + 0.5) * side, (j + 0.5) * side, (k + 0.5) * side)) <= half_diag) out.push_back({i, j, k});
  return out;
}

void bm_marching_cubes(benchmark::State& state) {
  const auto f = static_cast<Field>(state.range(0));
  const int resolution = static_cast<int>(state.range(1));
  const int threads = static_cast<int>(state.range(2));
  const tessera::GridSpec g = grid_for(resolution);
  const std::vector<tessera::LatticeIndex> blocks = band(f, g, 8);
  const tessera::LatticeField field = [&](const tessera::LatticeIndex& first, const tessera::LatticeIndex& count, std::span<double> v) {
    std::size_t q = 0;
    for (int c = 0; c < count[2]; ++c)
      for (int b = 0; b < count[1]; ++b)
        for (int a = 0; a < count[0]; ++a)
          v[q++] = sdf(f, g.origin.x() + g.cell_size * (first[0] + a), g.origin.y() + g.cell_size * (first[1] + b),
                       g.origin.z() + g.cell_size * (first[2] + c));
  };
  std::size_t triangles = 0, vertices = 0;
  for (auto _ : state) {
    const tessera::McResult r = tessera::marching_cubes(g, blocks, field, {.threads = threads});
    triangles = r.mesh.triangles.size();
    vertices = r.mesh.num_vertices();
    benchmark::DoNotOptimize(r.mesh.triangles.data());
  }
  state.counters["blocks"] = static_cast<double>(blocks.size());
  state.counters["triangles"] = static_cast<double>(triangles);
  state.counters["vertices"] = static_cast<double>(vertices);
  state.counters["tri_per_s"] = benchmark::Counter(static_cast<double>(triangles), benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(f == Field::kSphere ? "sphere" : "torus");
}

// (field, cells per side, threads: 1 or 0 = all cores)
BENCHMARK(bm_marching_cubes)
    ->ArgNames({"field", "res", "threads"})
    ->ArgsProduct({{0, 1}, {128, 256, 512}, {1, 0}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
