// bench_render: 1280×960 renders of a 1M-triangle mesh (issue 5 asks for < 1 s).
//   build-*/bin/bench_render --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// The mesh is a bumpy torus made here (no file I/O in the timing): 500 × 1000 quads.

#include <benchmark/benchmark.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <numbers>

#include "tessera/render/render.hpp"

namespace {

using tessera::Triangle;
using tessera::TriangleMesh;
using tessera::VertexIndex;

const TriangleMesh& bumpy_torus() {
  static const TriangleMesh mesh = [] {
    constexpr int kRings = 500, kSegments = 1000;  // 2 · 500 · 1000 = 1,000,000 triangles
    TriangleMesh m;
    m.vertices.resize(3, kRings * kSegments);
    std::vector<double> bump(static_cast<std::size_t>(kRings) * kSegments);
    for (int i = 0; i < kRings; ++i) {
      for (int j = 0; j < kSegments; ++j) {
        const double u = 2 * std::numbers::pi * j / kSegments, v = 2 * std::numbers::pi * i / kRings;
        const double r = 0.35 + 0.03 * std::sin(7 * u) * std::sin(5 * v);
        m.vertices.col(i * kSegments + j) = Eigen::Vector3d(
            (1 + r * std::cos(v)) * std::cos(u), r * std::sin(v), (1 + r * std::cos(v)) * std::sin(u));
        bump[static_cast<std::size_t>(i) * kSegments + j] = r;
      }
    }
    m.vertex_attributes["r"] = bump;
    auto id = [](int i, int j) {
      return static_cast<VertexIndex>((i % kRings) * kSegments + (j % kSegments));
    };
    m.triangles.reserve(2u * kRings * kSegments);
    for (int i = 0; i < kRings; ++i) {
      for (int j = 0; j < kSegments; ++j) {
        m.triangles.push_back(Triangle{id(i, j), id(i + 1, j), id(i + 1, j + 1)});
        m.triangles.push_back(Triangle{id(i, j), id(i + 1, j + 1), id(i, j + 1)});
      }
    }
    return m;
  }();
  return mesh;
}

void run(benchmark::State& state, tessera::RenderOptions options) {
  const TriangleMesh& mesh = bumpy_torus();
  options.threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    auto result = tessera::render_png(mesh, options);
    benchmark::DoNotOptimize(result.image.rgb.data());
  }
  state.counters["triangles"] = static_cast<double>(mesh.num_triangles());
}

void BM_Render1M_Shaded(benchmark::State& state) {
  run(state, {});
}

void BM_Render1M_Attribute(benchmark::State& state) {
  tessera::RenderOptions o;
  o.color = tessera::ColorMode::kAttribute;
  o.attribute = "r";
  run(state, o);
}

void BM_Render1M_FourViews(benchmark::State& state) {
  tessera::RenderOptions o;
  o.views = 4;
  run(state, o);
}

void BM_Render1M_Wireframe(benchmark::State& state) {
  tessera::RenderOptions o;
  o.wireframe = true;
  run(state, o);
}

// Render + PNG encode + rename: what `tessera render` costs after reading the input.
void BM_Render1M_ShadedAndWritePng(benchmark::State& state) {
  const TriangleMesh& mesh = bumpy_torus();
  tessera::RenderOptions o;
  o.threads = static_cast<int>(state.range(0));
  const auto path = std::filesystem::temp_directory_path() / "tessera_bench_render.png";
  for (auto _ : state) {
    tessera::write_png(tessera::render_png(mesh, o).image, path);
  }
  std::filesystem::remove(path);
}

// Arg = threads (0 = all cores).
BENCHMARK(BM_Render1M_Shaded)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Render1M_Attribute)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Render1M_FourViews)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Render1M_Wireframe)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Render1M_ShadedAndWritePng)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
