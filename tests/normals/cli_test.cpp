// `tessera normals`: writes oriented normals + confidence; policies; errors and exit codes.
#include <gtest/gtest.h>

#include <filesystem>

#include "normals/analytic.hpp"
#include "support/support.hpp"
#include "tessera/io/io.hpp"

namespace tessera {
namespace {

#define TESSERA_REQUIRE_CLI()                                                                  \
  if (std::string(TESSERA_CLI_PATH).empty() || !std::filesystem::exists(TESSERA_CLI_PATH)) { \
    GTEST_SKIP() << "tessera CLI not built";                                                   \
  }

TEST(NormalsCli, EstimatesOrientsAndWritesConfidence) {
  TESSERA_REQUIRE_CLI();
  test::ScratchDir dir;
  const auto truth = test::analytic_cloud(test::Analytic::kSphere, 3000, 4);
  PointCloud bare;
  bare.positions = truth.positions;
  write_point_cloud(bare, dir / "in.ply");
  const auto r = test::run_cli("--threads 2 normals '" + (dir / "in.ply").string() + "' -o '" +
                               (dir / "out.ply").string() + "' --k 12 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("\"source\": \"estimated\""), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"orientable\": true"), std::string::npos) << r.out;
  const PointCloud out = read_point_cloud(dir / "out.ply");
  ASSERT_TRUE(out.has_normals());
  ASSERT_EQ(out.attributes.count("confidence"), 1u);
  ASSERT_EQ(out.attributes.count("normal_status"), 1u);
  for (Eigen::Index i = 0; i < out.normals.cols(); ++i) ASSERT_GT(out.normals.col(i).dot(truth.normals.col(i)), 0.99);

  // auto keeps input normals (only normalised); input without normals fails with exit 1.
  const auto again = test::run_cli("-q normals '" + (dir / "out.ply").string() + "' -o '" + (dir / "out2.ply").string() + "'");
  EXPECT_EQ(again.exit_code, 0) << again.err;
  EXPECT_TRUE(again.out.empty());
  const auto no = test::run_cli("normals '" + (dir / "in.ply").string() + "' -o '" + (dir / "x.ply").string() + "' --normals input");
  EXPECT_EQ(no.exit_code, 1);
  EXPECT_NE(no.err.find("tessera: error:"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir / "x.ply"));
  // Bad flags are command-line errors (exit 2).
  EXPECT_EQ(test::run_cli("normals '" + (dir / "in.ply").string() + "' -o '" + (dir / "x.ply").string() + "' --k 1").exit_code, 2);
  EXPECT_EQ(test::run_cli("normals '" + (dir / "in.ply").string() + "' -o '" + (dir / "x.ply").string() + "' --normals maybe").exit_code, 2);
}

}  // namespace
}  // namespace tessera
