// bench_eval: mesh_stats and surface_distance on synthetic truth meshes (torus, sphere).
//   bench_eval [--benchmark_repetitions=5 --benchmark_report_aggregates_only=true]
// mesh_stats runs on the tessellation's own face order and on a shuffled copy (the
// random-access worst case); surface_distance on a 1M-face torus against a 200k-face one.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>
#include <random>

#include "tessera/eval/distance.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/synth/shapes.hpp"

namespace {

using namespace tessera;

const TriangleMesh& torus(std::size_t faces) {
  static std::map<std::size_t, TriangleMesh> cache;
  auto it = cache.find(faces);
  if (it == cache.end()) it = cache.emplace(faces, truth_mesh(Shape::kTorus, {.target_faces = faces})).first;
  return it->second;
}

const TriangleMesh& shuffled_torus(std::size_t faces) {
  static std::map<std::size_t, TriangleMesh> cache;
  auto it = cache.find(faces);
  if (it == cache.end()) {
    TriangleMesh m = torus(faces);
    std::mt19937_64 rng(12345);  // fixed seed
    std::shuffle(m.triangles.begin(), m.triangles.end(), rng);
    it = cache.emplace(faces, std::move(m)).first;
  }
  return it->second;
}

void BM_MeshStats(benchmark::State& state) {
  const auto& m = torus(static_cast<std::size_t>(state.range(0)));
  const int threads = static_cast<int>(state.range(1));
  for (auto _ : state) {
    const MeshStats s = mesh_stats(m, {.threads = threads});
    benchmark::DoNotOptimize(s.genus);
  }
  state.counters["faces"] = static_cast<double>(m.num_triangles());
  state.counters["faces/s"] =
      benchmark::Counter(static_cast<double>(m.num_triangles()) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate);
}

void BM_MeshStatsShuffled(benchmark::State& state) {
  const auto& m = shuffled_torus(static_cast<std::size_t>(state.range(0)));
  const int threads = static_cast<int>(state.range(1));
  for (auto _ : state) {
    const MeshStats s = mesh_stats(m, {.threads = threads});
    benchmark::DoNotOptimize(s.genus);
  }
  state.counters["faces"] = static_cast<double>(m.num_triangles());
}

void BM_SurfaceDistance(benchmark::State& state) {
  const auto& a = torus(1000000);
  const auto& b = torus(200000);
  DistanceOptions o;
  o.samples = static_cast<std::size_t>(state.range(0));
  o.threads = static_cast<int>(state.range(1));
  for (auto _ : state) {
    const DistanceStats d = surface_distance(a, b, o);
    benchmark::DoNotOptimize(d.hausdorff);
  }
  state.counters["queries/s"] =
      benchmark::Counter(2.0 * static_cast<double>(o.samples) * static_cast<double>(state.iterations()),
                         benchmark::Counter::kIsRate);
}

BENCHMARK(BM_MeshStats)->Args({1000000, 1})->Args({1000000, 0})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_MeshStatsShuffled)
    ->Args({1000000, 1})
    ->Args({1000000, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_SurfaceDistance)
    ->Args({200000, 1})
    ->Args({200000, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
