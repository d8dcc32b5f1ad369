// `tessera stats` end to end on small hand-written files with known answers.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "support/support.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;
using test::run_cli;
using test::ScratchDir;
using test::write_file;

std::string q(const fs::path& p) {
  return "'" + p.string() + "'";
}

const char* kTetrahedronOff =
    "OFF\n4 4 0\n1 1 1\n1 -1 -1\n-1 1 -1\n-1 -1 1\n3 0 1 2\n3 0 3 1\n3 0 2 3\n3 1 3 2\n";

// Unit square at height z, two triangles.
std::string square_off(double z) {
  return "OFF\n4 2 0\n0 0 " + std::to_string(z) + "\n1 0 " + std::to_string(z) + "\n1 1 " +
         std::to_string(z) + "\n0 1 " + std::to_string(z) + "\n3 0 1 2\n3 0 2 3\n";
}

nlohmann::json parse_json(const test::CommandResult& r) {
  try {
    return nlohmann::json::parse(r.out);
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not JSON: " << e.what() << "\n" << r.out;
    return {};
  }
}

TEST(CliStats, TetrahedronReport) {
  ScratchDir dir("tessera-cli-stats");
  write_file(dir / "tet.off", kTetrahedronOff);
  const auto r = run_cli("stats " + q(dir / "tet.off"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("triangle mesh"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("genus                  0"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("manifold               yes"), std::string::npos) << r.out;

  const auto j = run_cli("--json stats " + q(dir / "tet.off"));
  ASSERT_EQ(j.exit_code, 0) << j.err;
  const auto s = parse_json(j);
  EXPECT_EQ(s["kind"], "mesh");
  EXPECT_EQ(s["vertices"], 4);
  EXPECT_EQ(s["faces"], 4);
  EXPECT_EQ(s["edges"], 6);
  EXPECT_EQ(s["euler_characteristic"], 2);
  EXPECT_EQ(s["genus"], 0);
  EXPECT_EQ(s["boundary_loops"], 0);
  EXPECT_EQ(s["manifold"], true);
  EXPECT_EQ(s["consistently_oriented"], true);
  ASSERT_EQ(s["per_component"].size(), 1u);
  EXPECT_EQ(s["per_component"][0]["faces"], 4);
  EXPECT_NEAR(s["min_angle_deg"].get<double>(), 60.0, 1e-6);
  EXPECT_TRUE(s.contains("stage_times"));
}

TEST(CliStats, PointCloudIsReportedAsSuch) {
  ScratchDir dir("tessera-cli-stats");
  write_file(dir / "c.xyz", "0 0 0\n1 0 0\n0 2 0\n");
  const auto r = run_cli("stats " + q(dir / "c.xyz"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("point cloud (vertices only, no faces): 3 points"), std::string::npos) << r.out;
  const auto s = parse_json(run_cli("--json stats " + q(dir / "c.xyz")));
  EXPECT_EQ(s["kind"], "point_cloud");
  EXPECT_EQ(s["vertices"], 3);
  EXPECT_NEAR(s["bbox_diagonal"].get<double>(), std::sqrt(5.0), 1e-12);
  // Distances need faces: a clear error, exit 1.
  const auto bad = run_cli("stats " + q(dir / "c.xyz") + " --ref " + q(dir / "c.xyz"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("point cloud"), std::string::npos) << bad.err;
}

TEST(CliStats, PointsUsedFraction) {
  ScratchDir dir("tessera-cli-stats");
  write_file(dir / "tet.off", kTetrahedronOff);
  write_file(dir / "cloud.xyz", "1 1 1\n1 -1 -1\n-1 1 -1\n-1 -1 1\n0 0 0\n");
  const auto r = run_cli("--json stats " + q(dir / "tet.off") + " --points " + q(dir / "cloud.xyz"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto s = parse_json(r);
  EXPECT_EQ(s["points"]["count"], 5);
  EXPECT_DOUBLE_EQ(s["points"]["used_fraction"].get<double>(), 0.8);
}

TEST(CliStats, DistanceToShiftedSquare) {
  ScratchDir dir("tessera-cli-stats");
  write_file(dir / "a.off", square_off(0.0));
  write_file(dir / "b.off", square_off(0.1));
  const auto r = run_cli("--json --report " + q(dir / "report.json") + " stats " + q(dir / "a.off") +
                         " --ref " + q(dir / "b.off") + " --samples 2000 --seed 4");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto s = parse_json(r);
  const auto& d = s["distance"];
  EXPECT_NEAR(d["hausdorff"].get<double>(), 0.1, 1e-9);
  EXPECT_NEAR(d["mean"].get<double>(), 0.1, 1e-9);
  EXPECT_NEAR(d["chamfer"].get<double>(), 0.2, 1e-9);
  EXPECT_NEAR(d["hausdorff_relative"].get<double>(), 0.1 / std::sqrt(2.0), 1e-9);
  EXPECT_EQ(d["mesh_samples"], 2000);
  EXPECT_EQ(d["seed"], 4);
  // The report file holds the same summary.
  const auto file = nlohmann::json::parse(test::read_file(dir / "report.json"));
  EXPECT_EQ(file["distance"]["hausdorff"], d["hausdorff"]);
  // Text report mentions the distances too, and is deterministic.
  const auto t1 = run_cli("stats " + q(dir / "a.off") + " --ref " + q(dir / "b.off") + " --samples 500");
  const auto t2 =
      run_cli("--threads 1 stats " + q(dir / "a.off") + " --ref " + q(dir / "b.off") + " --samples 500");
  ASSERT_EQ(t1.exit_code, 0) << t1.err;
  EXPECT_NE(t1.out.find("hausdorff"), std::string::npos) << t1.out;
  EXPECT_EQ(t1.out, t2.out);
}

TEST(CliStats, NonManifoldAndComponentsInJson) {
  ScratchDir dir("tessera-cli-stats");
  // Two triangles sharing only vertex 0, plus a separate triangle.
  write_file(
      dir / "m.off",
      "OFF\n8 3 0\n0 0 0\n1 0 0\n0 1 0\n-1 0 0\n0 -1 0\n5 5 5\n6 5 5\n5 6 5\n3 0 1 2\n3 0 3 4\n3 5 6 7\n");
  const auto r = run_cli("--json stats " + q(dir / "m.off"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto s = parse_json(r);
  EXPECT_EQ(s["manifold"], false);
  EXPECT_EQ(s["nonmanifold_vertices"], 1);
  EXPECT_EQ(s["components"], 2);
  ASSERT_EQ(s["per_component"].size(), 2u);
  EXPECT_EQ(s["per_component"][0]["faces"], 2);
  EXPECT_EQ(s["per_component"][1]["faces"], 1);
  EXPECT_EQ(s["per_component"][1]["boundary_loops"], 1);
  const auto text = run_cli("stats " + q(dir / "m.off"));
  EXPECT_NE(text.out.find("per component"), std::string::npos) << text.out;
}

TEST(CliStats, BadInputs) {
  ScratchDir dir("tessera-cli-stats");
  const auto missing = run_cli("--quiet stats " + q(dir / "nope.ply"));
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(missing.err.rfind("tessera: error: ", 0), 0u) << missing.err;
  EXPECT_EQ(std::count(missing.err.begin(), missing.err.end(), '\n'), 1) << missing.err;
  write_file(dir / "tet.off", kTetrahedronOff);
  const auto zero = run_cli("stats " + q(dir / "tet.off") + " --ref " + q(dir / "tet.off") + " --samples 0");
  EXPECT_EQ(zero.exit_code, 2) << zero.err;
  write_file(dir / "c.xyz", "0 0 0\n");
  const auto ref_cloud = run_cli("stats " + q(dir / "tet.off") + " --ref " + q(dir / "c.xyz"));
  EXPECT_EQ(ref_cloud.exit_code, 1);
  EXPECT_NE(ref_cloud.err.find("c.xyz"), std::string::npos) << ref_cloud.err;
  EXPECT_EQ(run_cli("stats").exit_code, 2);
}

TEST(CliStats, SampledTorusTruthHasGenusOne) {
  // The acceptance line: sample → truth mesh → stats reports genus 1, no loops.
  ScratchDir dir("tessera-cli-stats");
  const auto sample =
      run_cli("--quiet sample torus -n 2000 -o " + q(dir / "t.ply") + " --truth " + q(dir / "tt.ply"));
  ASSERT_EQ(sample.exit_code, 0) << sample.err;
  const auto r = run_cli("--json stats " + q(dir / "tt.ply") + " --points " + q(dir / "t.ply"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto s = parse_json(r);
  EXPECT_EQ(s["genus"], 1);
  EXPECT_EQ(s["boundary_loops"], 0);
  EXPECT_EQ(s["manifold"], true);
  EXPECT_EQ(s["consistently_oriented"], true);
  EXPECT_EQ(s["components"], 1);
}

}  // namespace
}  // namespace tessera
