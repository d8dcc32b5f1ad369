// `tessera view` in a real browser: Debian's chromium opens the page headless, takes a
// screenshot (the canvas must show the mesh: front and back faces) and dumps the DOM after
// the scripts ran (the page title and the stats panel must show the face count).
// chromium is installed with apt-get when missing and we are root; otherwise the test skips
// with a message. three.js is installed with scripts/install-viewer-deps.sh when missing.

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "support/support.hpp"
#include "tessera/render/render.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;

int shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string find_chromium() {
  for (const char* name : {"chromium", "chromium-browser"}) {
    if (shell(std::string("command -v ") + name + " >/dev/null 2>&1") == 0) return name;
  }
  return "";
}

// Returns the chromium command, installing Debian's package when possible; "" if unavailable.
std::string ensure_chromium() {
  std::string c = find_chromium();
  if (!c.empty() || ::geteuid() != 0 || shell("command -v apt-get >/dev/null 2>&1") != 0) return c;
  std::fprintf(stderr, "viewer test: installing Debian's chromium (apt-get install -y chromium)\n");
  const std::string install =
      "DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq chromium >/dev/null 2>&1";
  if (shell(install) != 0) shell("timeout 300 apt-get update -qq >/dev/null 2>&1 && " + install);
  return find_chromium();
}

bool ensure_three() {
  const fs::path src = TESSERA_SOURCE_DIR;
  if (fs::exists(src / "viewer/node_modules/three/build/three.module.js")) return true;
  shell("'" + (src / "scripts/install-viewer-deps.sh").string() + "' >/dev/null 2>&1");
  return fs::exists(src / "viewer/node_modules/three/build/three.module.js");
}

// The unit cube without its +X face: 10 faces, 4 boundary edges, with an `alpha` attribute.
void write_open_cube(const fs::path& path) {
  std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
      "property float alpha\nelement face 10\nproperty list uchar int vertex_indices\nend_header\n";
  for (int i = 0; i < 8; ++i) {
    ply += std::to_string(i & 1) + " " + std::to_string((i >> 1) & 1) + " " + std::to_string((i >> 2) & 1) +
           " " + std::to_string(i / 7.0) + "\n";
  }
  ply += "3 0 2 1\n3 1 2 3\n3 4 5 6\n3 5 7 6\n3 0 1 4\n3 1 5 4\n3 2 6 3\n3 3 6 7\n3 0 4 2\n3 2 4 6\n";
  test::write_file(path, ply);
}

std::string chromium_command(const std::string& chromium, const fs::path& profile, const std::string& action,
                             const fs::path& page, const std::string& hash = "") {
  // --enable-unsafe-swiftshader: with --disable-gpu, WebGL runs on SwiftShader (software);
  // newer Chromium only allows that fallback when asked. --virtual-time-budget lets the
  // module scripts finish before the screenshot / DOM dump.
  return "timeout 45 " + chromium +
         " --headless --no-sandbox --disable-gpu --enable-unsafe-swiftshader --disable-background-networking"
         " --disable-component-update --disable-sync --no-first-run --user-data-dir='" +
         profile.string() + "' --window-size=800,600 --virtual-time-budget=15000 " + action + " 'file://" +
         page.string() + hash + "'";
}

TEST(Viewer, MissingThreeJsGivesAnInstallHint) {
  test::ScratchDir dir("tessera-viewer");
  write_open_cube(dir / "cube.ply");
  const auto r = test::run_cli("view '" + (dir / "cube.ply").string() + "' -o '" + (dir / "v.html").string() +
                               "' --viewer-dir '" + (dir / "nowhere").string() + "'");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("install-viewer-deps.sh"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "v.html"));
}

TEST(Viewer, ChromiumShowsTheMeshAndTheFaceCount) {
  if (!ensure_three())
    GTEST_SKIP() << "three.js not installed and scripts/install-viewer-deps.sh failed (npm?)";
  const std::string chromium = ensure_chromium();
  if (chromium.empty()) {
    GTEST_SKIP()
        << "chromium not found and 'apt-get install -y chromium' was not possible: skipping the browser test";
  }
  test::ScratchDir dir("tessera-viewer");
  write_open_cube(dir / "cube.ply");
  const fs::path page = dir / "cube.html";
  const auto r = test::run_cli("view '" + (dir / "cube.ply").string() + "' -o '" + page.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string html = test::read_file(page);
  // Self-contained: no external scripts, styles or frames.
  EXPECT_EQ(html.find("<script src"), std::string::npos);
  EXPECT_EQ(html.find("<link"), std::string::npos);
  EXPECT_EQ(html.find("<iframe"), std::string::npos);

  const fs::path shot = dir / "shot.png";
  ASSERT_EQ(shell(chromium_command(chromium, dir / "profile1", "--screenshot='" + shot.string() + "'", page) +
                  " >/dev/null 2>&1"),
            0);
  const Image img = read_png(shot);
  ASSERT_EQ(img.width, 800);
  ASSERT_EQ(img.height, 600);
  // The stats panel covers the top-left; look at the rest of the canvas. Page and canvas
  // background is #f4f4f6; front faces are grey-blue (blue > red), back faces orange.
  int surface = 0, front = 0, back = 0;
  for (int y = 0; y < img.height; ++y) {
    for (int x = 340; x < img.width; ++x) {
      const Rgb8 c = img.at(x, y);
      const int diff = std::abs(c[0] - 244) + std::abs(c[1] - 244) + std::abs(c[2] - 246);
      if (diff < 24) continue;
      ++surface;
      front += c[2] > c[0] + 10 ? 1 : 0;
      back += c[0] > c[2] + 60 ? 1 : 0;
    }
  }
  const int region = (img.width - 340) * img.height;
  EXPECT_GT(surface, region / 10) << "canvas looks blank";
  EXPECT_GT(front, region / 50);
  EXPECT_GT(back, region / 100) << "the inside of the open cube (back faces) should be visible";

  const fs::path dom = dir / "dom.html";
  ASSERT_EQ(shell(chromium_command(chromium, dir / "profile2", "--dump-dom", page) + " >'" + dom.string() +
                  "' 2>/dev/null"),
            0);
  const std::string text = test::read_file(dom);
  EXPECT_NE(text.find("<title>tessera view: 10 faces</title>"), std::string::npos)
      << "the page did not finish rendering (title not set)";
  EXPECT_NE(text.find("id=\"stat-faces\">10<"), std::string::npos) << "stats panel lacks the face count";
  EXPECT_NE(text.find("id=\"stat-boundary_edges\">4<"), std::string::npos);
  EXPECT_NE(text.find("attribute: alpha"), std::string::npos);

  // Attribute colouring (chosen through the URL hash): viridis colours appear — alpha runs
  // from 0 to 1 over the cube's vertices, so dark purple-blue and yellow-green both show.
  const fs::path shot2 = dir / "shot_alpha.png";
  ASSERT_EQ(shell(chromium_command(chromium, dir / "profile3", "--screenshot='" + shot2.string() + "'", page,
                                   "#color=attribute:alpha") +
                  " >/dev/null 2>&1"),
            0);
  const Image alpha = read_png(shot2);
  int purple = 0, yellow = 0;
  for (int y = 0; y < alpha.height; ++y) {
    for (int x = 340; x < alpha.width; ++x) {
      const Rgb8 c = alpha.at(x, y);
      purple += (c[2] > c[1] + 20 && c[0] < 120) ? 1 : 0;  // viridis low end: blue over green, little red
      // High end: green and red well over blue, green not far below red (unlike the orange tint).
      yellow += (c[1] > c[2] + 60 && c[0] > 100 && c[1] + 40 > c[0]) ? 1 : 0;
    }
  }
  EXPECT_GT(purple, region / 200);
  EXPECT_GT(yellow, region / 200);
}

}  // namespace
}  // namespace tessera
