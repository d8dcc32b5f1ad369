// `tessera sample` end to end: outputs, normals on request, truth mesh topology via
// `tessera stats`, determinism, and the bad-option errors (exit code, message, no file).

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "support/support.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;
using test::run_cli;
using test::ScratchDir;

std::string q(const fs::path& p) {
  return "'" + p.string() + "'";
}

TEST(SampleCli, WritesCloudAndTruthWhoseStatsMatchEveryShape) {
  ScratchDir dir("tessera-sample-cli");
  for (Shape shape : all_shapes()) {
    const std::string name(to_string(shape));
    SCOPED_TRACE(name);
    const fs::path cloud = dir / (name + ".ply"), truth = dir / (name + "_truth.ply");
    const auto r = run_cli("--quiet sample " + name + " -n 500 --seed 3 --with-normals -o " + q(cloud) +
                           " --truth " + q(truth) + " --truth-faces 6000");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const PointCloud c = read_point_cloud(cloud);
    EXPECT_EQ(c.size(), 500u);
    EXPECT_TRUE(c.has_normals());
    const auto stats = run_cli("stats " + q(truth) + " --json");
    ASSERT_EQ(stats.exit_code, 0) << stats.err;
    const auto j = nlohmann::json::parse(stats.out);
    const ExpectedTopology ex = expected_topology(shape);
    EXPECT_EQ(j["components"].get<int>(), ex.components);
    EXPECT_EQ(j["genus"].get<int>(), ex.genus);
    EXPECT_EQ(j["boundary_loops"].get<int>(), ex.boundary_loops);
    EXPECT_TRUE(j["manifold"].get<bool>());
    EXPECT_EQ(j["consistently_oriented"].get<bool>(), ex.orientable);
  }
}

TEST(SampleCli, NormalsOnlyOnRequestAndJsonSummary) {
  ScratchDir dir("tessera-sample-cli");
  const auto r = run_cli("--json sample knotted_torus -n 300 --distribution uniform --noise 0.001 -o " +
                         q(dir / "k.xyz"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["command"], "sample");
  EXPECT_EQ(j["shape"], "knotted-torus");
  EXPECT_EQ(j["points"], 300);
  EXPECT_EQ(j["distribution"], "uniform");
  EXPECT_DOUBLE_EQ(j["noise_sigma"].get<double>(),
                   0.001 * shape_bounds(Shape::kKnottedTorus).diagonal().norm());
  EXPECT_EQ(j["expected_topology"]["genus"], 1);
  const PointCloud c = read_point_cloud(dir / "k.xyz");
  EXPECT_EQ(c.size(), 300u);
  EXPECT_FALSE(c.has_normals());
}

TEST(SampleCli, SameSeedSameBytesDifferentSeedDifferentBytes) {
  ScratchDir dir("tessera-sample-cli");
  const std::pair<const char*, const char*> runs[] = {{"7", "a.ply"}, {"7", "b.ply"}, {"8", "c.ply"}};
  for (const auto& [seed, file] : runs) {
    const auto r =
        run_cli(std::string("--quiet sample mobius -n 400 --seed ") + seed + " -o " + q(dir / file));
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const std::string a = test::read_file(dir / "a.ply"), b = test::read_file(dir / "b.ply"),
                    c = test::read_file(dir / "c.ply");
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

TEST(SampleCli, BadOptionsFailClearlyAndWriteNothing) {
  ScratchDir dir("tessera-sample-cli");
  const fs::path out = dir / "x.ply";
  struct Case {
    std::string args;
    std::string message;
  };
  const Case cases[] = {
      {"sample teapot -n 10 -o " + q(out),
       "unknown shape 'teapot' (valid: sphere, ellipsoid, torus, double-torus"},
      {"sample sphere -n 0 -o " + q(out), "must be an integer in [1, 2^31]"},
      {"sample sphere -n 10 --noise -0.5 -o " + q(out), "must be a finite number >= 0"},
      {"sample sphere -n 10 --distribution gaussian -o " + q(out), "unknown distribution 'gaussian'"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.args);
    const auto r = run_cli(c.args);
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "one line: " << r.err;
    EXPECT_FALSE(fs::exists(out));
  }
  // A bad output extension is a run-time error (exit 1), reported before any work.
  const auto r = run_cli("sample sphere -n 10 -o " + q(dir / "x.foo"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("x.foo"), std::string::npos) << r.err;
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

}  // namespace
}  // namespace tessera
