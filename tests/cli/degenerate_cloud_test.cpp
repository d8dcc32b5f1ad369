// Degenerate clouds through `tessera reconstruct`: one clear line, exit 1, no output file.
#include <gtest/gtest.h>

#include <string>

#include "support/support.hpp"

namespace tessera::test {
namespace {

void expect_refused(const std::string& name, const std::string& xyz) {
  ScratchDir dir("tessera-degenerate");
  write_file(dir / (name + ".xyz"), xyz);
  const auto out = dir / "out.ply";
  const CommandResult r =
      run_cli("reconstruct '" + (dir / (name + ".xyz")).string() + "' -o '" + out.string() + "' --quiet");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("no surface could be reconstructed"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(name + ".xyz"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "one line expected: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().string().find(".tmp"), std::string::npos) << entry.path();
  }
}

TEST(CliDegenerateCloud, CollinearPointsAreRefused) {
  std::string xyz;
  for (int i = 0; i < 200; ++i) xyz += std::to_string(0.01 * i) + " " + std::to_string(0.02 * i) + " 0.5\n";
  expect_refused("line", xyz);
}

TEST(CliDegenerateCloud, CoincidentPointsAreRefused) {
  std::string xyz;
  for (int i = 0; i < 50; ++i) xyz += "1 2 3\n";
  expect_refused("coincident", xyz);
}

TEST(CliDegenerateCloud, TooFewPointsNameTheFile) {
  ScratchDir dir("tessera-two");
  write_file(dir / "two.xyz", "0 0 0\n1 1 1\n");
  const auto out = dir / "out.ply";
  const CommandResult r =
      run_cli("reconstruct '" + (dir / "two.xyz").string() + "' -o '" + out.string() + "' --quiet");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("two.xyz: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("at least 3 points"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "one line expected: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(CliDegenerateCloud, MeshGivenWhereACloudIsRequired) {
  ScratchDir dir("tessera-meshinput");
  write_file(dir / "tri.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  const auto out = dir / "out.ply";
  write_file(out, "keep me");  // an existing output must survive a failed run
  const CommandResult r =
      run_cli("reconstruct '" + (dir / "tri.off").string() + "' -o '" + out.string() + "' --quiet");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("tri.off"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("where a point cloud is required"), std::string::npos) << r.err;
  EXPECT_EQ(read_file(out), "keep me");
}

TEST(CliDegenerateCloud, InfiniteCoordinateNamesTheLine) {
  ScratchDir dir("tessera-inf");
  write_file(dir / "inf.xyz", "0 0 0\n1 0 0\n0 1 inf\n");
  const auto out = dir / "out.ply";
  const CommandResult r =
      run_cli("reconstruct '" + (dir / "inf.xyz").string() + "' -o '" + out.string() + "' --quiet");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("inf.xyz:3:"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

}  // namespace
}  // namespace tessera::test
