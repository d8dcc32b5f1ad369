// `tessera reconstruct --remove-outliers`: stray points around a torus would otherwise be
// meshed into floating pieces; with the flag the mesh is the torus alone.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <random>
#include <string>

#include "support/support.hpp"
#include "tessera/io/io.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera::test {
namespace {

nlohmann::json reconstruct_json(const std::string& args) {
  const CommandResult r = run_cli("reconstruct " + args + " --json");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return nlohmann::json::parse(r.out);
}

TEST(CliOutliers, StrayPointsAroundATorusAreDropped) {
  ScratchDir dir("tessera-outliers");
  PointCloud cloud = sample_shape(Shape::kTorus, {.n = 10000, .seed = 8});
  const Eigen::AlignedBox3d box = shape_bounds(Shape::kTorus);
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::Index n = cloud.positions.cols(), strays = 60;
  Eigen::Matrix3Xd all(3, n + strays);
  all.leftCols(n) = cloud.positions;
  std::size_t far = 0;
  for (Eigen::Index i = 0; i < strays; ++i) {
    for (int a = 0; a < 3; ++a) all(a, n + i) = box.min()[a] - 0.2 * box.sizes()[a] + u(rng) * 1.4 * box.sizes()[a];
    // Farther than 5% of the diagonal: over four mean neighbour distances at this density.
    far += distance_to_surface(Shape::kTorus, all.col(n + i)) > 0.05 * box.diagonal().norm() ? 1 : 0;
  }
  PointCloud noisy;
  noisy.positions = all;
  write_point_cloud(noisy, dir / "in.ply");
  const std::string io = "'" + (dir / "in.ply").string() + "' -o '" + (dir / "out.ply").string() + "'";

  const nlohmann::json plain = reconstruct_json(io);
  EXPECT_GT(plain["components"].get<int>(), 1) << "the strays should have made pieces of their own";

  const nlohmann::json cleaned = reconstruct_json(io + " --remove-outliers");
  EXPECT_GE(cleaned["outliers"]["removed"].get<std::size_t>(), far);
  EXPECT_LE(cleaned["outliers"]["removed"].get<std::size_t>(), static_cast<std::size_t>(strays));
  EXPECT_EQ(cleaned["components"], 1);
  EXPECT_EQ(cleaned["genus"], 1);
  EXPECT_EQ(cleaned["boundary_loops"], 0);
  EXPECT_EQ(cleaned["manifold"], true);
  const TriangleMesh mesh = read_mesh(dir / "out.ply");
  EXPECT_EQ(static_cast<std::size_t>(mesh.vertices.cols()), 10000 + strays - cleaned["outliers"]["removed"].get<std::size_t>());
}

TEST(CliOutliers, AbsurdRatioIsRefused) {
  ScratchDir dir("tessera-outliers-bad");
  PointCloud cloud = sample_shape(Shape::kSphere, {.n = 500, .seed = 1});
  write_point_cloud(cloud, dir / "in.ply");
  const CommandResult r = run_cli("reconstruct '" + (dir / "in.ply").string() + "' -o '" + (dir / "out.ply").string() +
                                  "' --remove-outliers --outlier-ratio 0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--outlier-ratio"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.ply"));
}

TEST(CliOutliers, CoincidentPointsAreOneLineNamingTheFile) {
  ScratchDir dir("tessera-outliers-same");
  write_file(dir / "same.xyz", "1 2 3\n1 2 3\n1 2 3\n1 2 3\n");
  const CommandResult r = run_cli("reconstruct '" + (dir / "same.xyz").string() + "' -o '" + (dir / "out.ply").string() +
                                  "' --remove-outliers");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("same.xyz: outlier removal"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "one line expected: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.ply"));
}

}  // namespace
}  // namespace tessera::test
