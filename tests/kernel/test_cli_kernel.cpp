// `tessera reconstruct --method kernel`: weights file, JSON summary, and the error for a γ
// that cannot work (exit 1, one line naming a usable value).

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <numeric>
#include <string>

#include "support/support.hpp"
#include "tessera/io/io.hpp"
#include "tessera/synth/shapes.hpp"

namespace {

TEST(KernelCli, ReconstructWritesMeshWeightsAndSummary) {
  if (std::string(TESSERA_CLI_PATH).empty()) GTEST_SKIP() << "tessera CLI not built";
  tessera::test::ScratchDir dir("tessera-kernel-cli");
  const tessera::PointCloud cloud = tessera::sample_shape(tessera::Shape::kTorus, {.n = 1500, .seed = 4});
  tessera::write_point_cloud(cloud, dir / "in.ply");
  const std::string args = "--json reconstruct " + (dir / "in.ply").string() + " -o " + (dir / "out.ply").string() +
                           " --method kernel --save-weights " + (dir / "w.ply").string();
  const tessera::test::CommandResult r = tessera::test::run_cli(args);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_GT(j["kernel"]["parameters"]["gamma"].get<double>(), 0.0);
  EXPECT_EQ(j["kernel"]["solver"]["converged"].get<bool>(), true);
  EXPECT_EQ(j["components"].get<int>(), 1);
  EXPECT_EQ(j["genus"].get<int>(), 1);
  // A level set's vertices are new points, not the samples: counted as vertices, no "used" share.
  EXPECT_EQ(j["vertices"].get<Eigen::Index>(), tessera::read_mesh(dir / "out.ply").vertices.cols());
  EXPECT_FALSE(j.contains("points_used_fraction"));
  const tessera::PointCloud w = tessera::read_point_cloud(dir / "w.ply");
  ASSERT_EQ(w.size(), cloud.size());
  ASSERT_TRUE(w.attributes.count("alpha") && w.attributes.count("status"));
  const auto& alpha = w.attributes.at("alpha");
  EXPECT_NEAR(std::accumulate(alpha.begin(), alpha.end(), 0.0), 1.0, 1e-9);
  std::size_t free = 0;
  for (double s : w.attributes.at("status")) free += s == 1.0 ? 1 : 0;
  EXPECT_EQ(free, j["kernel"]["free_support_vectors"].get<std::size_t>());
}

// Both solver starts reach the same surface topology; the JSON names the start used.
TEST(KernelCli, BothStartsGiveTheSameTopology) {
  if (std::string(TESSERA_CLI_PATH).empty()) GTEST_SKIP() << "tessera CLI not built";
  tessera::test::ScratchDir dir("tessera-kernel-cli");
  tessera::write_point_cloud(tessera::sample_shape(tessera::Shape::kTorus, {.n = 1500, .seed = 6}), dir / "in.ply");
  for (const std::string start : {"uniform", "libsvm"}) {
    const tessera::test::CommandResult r = tessera::test::run_cli("--json reconstruct " + (dir / "in.ply").string() + " -o " +
                                                                  (dir / "out.ply").string() + " --method kernel --start " + start);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const nlohmann::json j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["kernel"]["parameters"]["start"].get<std::string>(), start);
    EXPECT_EQ(j["components"].get<int>(), 1) << start;
    EXPECT_EQ(j["genus"].get<int>(), 1) << start;
  }
  const tessera::test::CommandResult bad = tessera::test::run_cli("--quiet reconstruct " + (dir / "in.ply").string() + " -o " +
                                                                  (dir / "out.ply").string() + " --method kernel --start warm");
  EXPECT_EQ(bad.exit_code, 2);
}

// --fill-holes sets both radii of the hole-fill step and reports them and the pockets found;
// the torus keeps its genus (its hole is far wider than the mouths the step caps).
TEST(KernelCli, FillHolesReportsItsRadii) {
  if (std::string(TESSERA_CLI_PATH).empty()) GTEST_SKIP() << "tessera CLI not built";
  tessera::test::ScratchDir dir("tessera-kernel-cli");
  tessera::write_point_cloud(tessera::sample_shape(tessera::Shape::kTorus, {.n = 1500, .seed = 4}), dir / "in.ply");
  const tessera::test::CommandResult r =
      tessera::test::run_cli("--json reconstruct " + (dir / "in.ply").string() + " -o " + (dir / "out.ply").string() + " --method kernel --fill-holes");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["kernel"]["parameters"]["close_radius"].get<double>(), 1.5);
  EXPECT_EQ(j["kernel"]["parameters"]["pocket_radius"].get<double>(), 5.0);
  EXPECT_EQ(j["kernel"]["pockets"]["skipped"].get<bool>(), false);
  EXPECT_EQ(j["components"].get<int>(), 1);
  EXPECT_EQ(j["genus"].get<int>(), 1);
  const tessera::test::CommandResult bad = tessera::test::run_cli("--quiet reconstruct " + (dir / "in.ply").string() + " -o " +
                                                                  (dir / "out.ply").string() + " --method kernel --pocket-radius -1");
  EXPECT_EQ(bad.exit_code, 2);
}

TEST(KernelCli, HugeGammaIsAClearError) {
  if (std::string(TESSERA_CLI_PATH).empty()) GTEST_SKIP() << "tessera CLI not built";
  tessera::test::ScratchDir dir("tessera-kernel-cli");
  tessera::write_point_cloud(tessera::sample_shape(tessera::Shape::kSphere, {.n = 300, .seed = 4}), dir / "in.ply");
  const tessera::test::CommandResult r = tessera::test::run_cli("--quiet reconstruct " + (dir / "in.ply").string() + " -o " +
                                                                (dir / "out.ply").string() + " --method kernel --gamma 1e9");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("own component"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("use gamma <="), std::string::npos) << r.err;
}

}  // namespace
