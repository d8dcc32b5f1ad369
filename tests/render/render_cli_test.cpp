// `tessera render` end to end: a hand-written OFF file in, a PNG out, decoded and checked.

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "support/support.hpp"
#include "tessera/render/render.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;

// The unit cube without its +Z face (10 faces, 4 boundary edges).
void write_open_cube_off(const fs::path& path) {
  test::write_file(
      path,
      "OFF\n8 10 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 0 1\n1 0 1\n0 1 1\n1 1 1\n"
      "3 0 2 1\n3 1 2 3\n3 0 1 5\n3 0 5 4\n3 2 6 7\n3 2 7 3\n3 0 4 6\n3 0 6 2\n3 1 3 7\n3 1 7 5\n");
}

TEST(RenderCli, WritesPngWithRequestedSizeAndJsonReport) {
  test::ScratchDir dir("tessera-render-cli");
  write_open_cube_off(dir / "cube.off");
  const auto r = test::run_cli("--json render '" + (dir / "cube.off").string() + "' -o '" +
                               (dir / "cube.png").string() + "' --size 200x150 --view front");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Image img = read_png(dir / "cube.png");
  EXPECT_EQ(img.width, 200);
  EXPECT_EQ(img.height, 150);
  // Front view into the open +Z side: red boundary square, the inside in the back-face tint.
  int red = 0;
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) {
      const Rgb8 c = img.at(x, y);
      red += (c[0] > 180 && c[1] < 60 && c[2] < 60) ? 1 : 0;
    }
  }
  EXPECT_GT(red, 200);
  const Rgb8 centre = img.at(100, 75);
  EXPECT_GT(centre[0], centre[2] + 60);
  const auto json = nlohmann::json::parse(r.out);
  EXPECT_EQ(json["command"], "render");
  EXPECT_EQ(json["parameters"]["width"], 200);
  EXPECT_EQ(json["output_stats"]["boundary_edges"], 4);
  EXPECT_TRUE(json.contains("stage_times"));
  EXPECT_TRUE(json.contains("version"));
}

TEST(RenderCli, BadOptionsExitWithOneLineErrors) {
  test::ScratchDir dir("tessera-render-cli");
  write_open_cube_off(dir / "cube.off");
  const std::string in = "'" + (dir / "cube.off").string() + "'";
  const std::string out = " -o '" + (dir / "x.png").string() + "'";
  auto r = test::run_cli("render " + in + out + " --view sideways");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--view"), std::string::npos) << r.err;
  r = test::run_cli("render " + in + out + " --size 100by100");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--size"), std::string::npos) << r.err;
  r = test::run_cli("render " + in + out + " --color attribute:nope");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("nope"), std::string::npos) << r.err;
  r = test::run_cli("render " + in + out + " --views 3");
  EXPECT_EQ(r.exit_code, 2);
  r = test::run_cli("render '" + (dir / "missing.off").string() + "'" + out);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_FALSE(fs::exists(dir / "x.png"));
}

}  // namespace
}  // namespace tessera
