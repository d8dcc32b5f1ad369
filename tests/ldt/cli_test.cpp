// `tessera reconstruct` end to end through the CLI: exit codes, JSON summary, the mesh file.

#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "support/support.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/io/io.hpp"

namespace tessera {
namespace {

TEST(ReconstructCli, TorusRoundTrip) {
  test::ScratchDir dir("tessera-ldt-cli");
  const std::string in = (dir / "torus.ply").string(), out = (dir / "torus_mesh.ply").string();
  auto r = test::run_cli("sample torus -n 3000 --seed 3 -o '" + in + "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("--json --threads 2 reconstruct '" + in + "' -o '" + out + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["method"], "ldt");
  EXPECT_EQ(j["manifold"], true);
  EXPECT_EQ(j["consistently_oriented"], true);
  EXPECT_EQ(j["genus"], 1);
  EXPECT_EQ(j["boundary_loops"], 0);
  EXPECT_DOUBLE_EQ(j["points_used_fraction"].get<double>(), 1.0);
  EXPECT_TRUE(j["ldt"]["ldt_stage_seconds"].contains("ldt.repair"));
  const MeshStats s = mesh_stats(read_mesh(out));
  EXPECT_EQ(s.faces, j["faces"].get<std::size_t>());
  EXPECT_EQ(s.genus, 1);
}

TEST(ReconstructCli, NoisyCloudGetsTheSmoothingHintAndSmoothingFixesIt) {
  test::ScratchDir dir("tessera-ldt-cli-noisy");
  const std::string in = (dir / "noisy.ply").string(), out = (dir / "noisy_mesh.ply").string();
  auto r = test::run_cli("sample sphere -n 5000 --noise 0.01 --distribution uniform -o '" + in + "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("reconstruct '" + in + "' -o '" + out + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("note:"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("try --smooth 2"), std::string::npos) << r.err;
  r = test::run_cli("--json reconstruct '" + in + "' -o '" + out + "' --smooth 2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j.contains("hint"));
  EXPECT_EQ(j["components"], 1);  // measured: 170 pieces without the pass, 1 with it
  EXPECT_EQ(j["genus"], 0);
  EXPECT_LE(j["boundary_loops"].get<int>(), 2);
  // A clean cloud gets no hint.
  r = test::run_cli("sample sphere -n 3000 -o '" + in + "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("reconstruct '" + in + "' -o '" + out + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("note:"), std::string::npos) << r.err;
}

TEST(ReconstructCli, SmoothedPositionsLieCloserToTheSurface) {
  test::ScratchDir dir("tessera-ldt-cli-smoothpos");
  const std::string in = (dir / "noisy.ply").string(), truth = (dir / "truth.ply").string();
  const std::string kept = (dir / "kept.ply").string(), moved = (dir / "moved.ply").string();
  auto r = test::run_cli("sample sphere -n 5000 --noise 0.01 --distribution uniform -o '" + in + "' --truth '" + truth +
                         "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_EQ(test::run_cli("reconstruct '" + in + "' -o '" + kept + "' --smooth 2 --quiet").exit_code, 0);
  ASSERT_EQ(test::run_cli("reconstruct '" + in + "' -o '" + moved + "' --smooth 2 --smooth-positions --quiet").exit_code, 0);
  auto mean_distance = [&](const std::string& mesh) {
    const auto s = test::run_cli("--json stats '" + mesh + "' --ref '" + truth + "'");
    EXPECT_EQ(s.exit_code, 0) << s.err;
    const auto j = nlohmann::json::parse(s.out);
    EXPECT_EQ(j["components"], 1);
    EXPECT_EQ(j["manifold"], true);
    return j["distance"]["mean_relative"].get<double>();
  };
  // Measured: 0.50% of the diagonal with the samples kept, 0.28% with the smoothed positions.
  EXPECT_LT(mean_distance(moved), 0.75 * mean_distance(kept));
  // Without --smooth the flag is refused, and nothing is written.
  const std::string none = (dir / "none.ply").string();
  r = test::run_cli("reconstruct '" + in + "' -o '" + none + "' --smooth-positions");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--smooth-positions needs --smooth"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(none));
}

TEST(ReconstructCli, ErrorsAndExitCodes) {
  test::ScratchDir dir("tessera-ldt-cli");
  auto r = test::run_cli("reconstruct '" + (dir / "missing.ply").string() + "' -o '" + (dir / "x.ply").string() + "'");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("tessera: error:"), std::string::npos);
  r = test::run_cli("reconstruct in.ply -o out.ply --method nope");
  EXPECT_EQ(r.exit_code, 2);
  r = test::run_cli("reconstruct in.ply -o out.ply --multiplier -1");
  EXPECT_EQ(r.exit_code, 2);
}

}  // namespace
}  // namespace tessera
