// Degenerate clouds through `tessera reconstruct`: one clear line, exit 1, no output file.
#include <gtest/gtest.h>

#include <string>

#include "support/support.hpp"

namespace tessera::test {
namespace {

/// `tessera reconstruct FILE` with `content` must fail with exit 1 and one line that names the
/// file and contains `needle`, leaving neither the output nor a temporary file behind.
void expect_refused(const std::string& file, const std::string& content, const std::string& needle) {
  ScratchDir dir("tessera-degenerate");
  write_file(dir / file, content);
  const auto out = dir / "out.ply";
  const CommandResult r = run_cli("reconstruct '" + (dir / file).string() + "' -o '" + out.string() + "' --quiet");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(file + ":"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "one line expected: " << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().string().find(".tmp"), std::string::npos) << entry.path();
  }
}

void expect_refused(const std::string& name, const std::string& xyz) {
  expect_refused(name + ".xyz", xyz, "no surface could be reconstructed");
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

TEST(CliDegenerateCloud, DuplicatesAreMergedAndSaidSo) {
  // A 20 × 20 grid on a gently curved sheet with every point written twice: 400 vertices, and
  // the summary says that the other 400 samples were merged, not lost.
  ScratchDir dir("tessera-duplicates");
  std::string xyz;
  for (int copy = 0; copy < 2; ++copy) {
    for (int i = 0; i < 20; ++i) {
      for (int j = 0; j < 20; ++j) {
        const double x = 0.05 * i + 0.013 * j, y = 0.05 * j, z = 0.1 * x * x;
        xyz += std::to_string(x) + " " + std::to_string(y) + " " + std::to_string(z) + "\n";
      }
    }
  }
  write_file(dir / "twice.xyz", xyz);
  const auto out = dir / "out.ply";
  const CommandResult r = run_cli("reconstruct '" + (dir / "twice.xyz").string() + "' -o '" + out.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("800 points"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("400 of the points used (400 duplicates merged)"), std::string::npos) << r.out;
}

TEST(CliDegenerateCloud, TooFewPointsNameTheFile) {
  expect_refused("two.xyz", "0 0 0\n1 1 1\n", "at least 3 points");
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
  expect_refused("inf.xyz", "0 0 0\n1 0 0\n0 1 inf\n", "inf.xyz:3:");
}

}  // namespace
}  // namespace tessera::test
