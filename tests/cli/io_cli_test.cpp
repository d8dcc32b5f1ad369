// `tessera convert` end to end: conversions that keep what the format can hold, and for
// every bad input exit code 1, one stderr line naming the file and line/offset, and no
// output (or temp) file left behind, an existing output untouched.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>

#include "support/support.hpp"
#include "tessera/io/io.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;
using test::run_cli;
using test::ScratchDir;
using test::write_file;

std::string q(const fs::path& p) {
  std::string s(1, '\'');  // built piecewise: "'" + std::string&& trips a GCC 12 -Wrestrict false positive
  s += p.string();
  s += '\'';
  return s;
}

std::vector<std::string> listing(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string binary_ply_with_bad_index(std::size_t& index_offset) {
  std::string s =
      "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const float xyz[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  s.append(reinterpret_cast<const char*>(xyz), sizeof xyz);
  const std::int32_t idx[3] = {0, 1, 5};
  s += '\3';
  index_offset = s.size() + 8;
  s.append(reinterpret_cast<const char*>(idx), sizeof idx);
  return s;
}

TEST(CliConvert, ConvertsKeepingFacesNormalsAndAttributes) {
  ScratchDir dir("tessera-cli-io");
  TriangleMesh m;
  m.vertices.resize(3, 4);
  m.vertices << 0, 1, 1, 0, 0, 0, 1, 1, 0.1, 0.2, 0.3, 1e-300;
  m.normals = Eigen::Matrix3Xd::Zero(3, 4);
  m.normals.row(2).setOnes();
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  m.vertex_attributes["confidence"] = {0.5, 0.25, 1.0 / 3.0, 1.0};
  write_mesh(m, dir / "in.ply");

  const auto to_obj = run_cli("convert " + q(dir / "in.ply") + " " + q(dir / "out.obj"));
  ASSERT_EQ(to_obj.exit_code, 0) << to_obj.err;
  EXPECT_NE(to_obj.out.find("4 vertices, 2 triangles, normals yes"), std::string::npos) << to_obj.out;
  EXPECT_NE(to_obj.out.find("note: attributes dropped"), std::string::npos) << to_obj.out;
  const TriangleMesh obj = read_mesh(dir / "out.obj");
  EXPECT_EQ(obj.vertices, m.vertices);
  EXPECT_EQ(obj.normals, m.normals);
  EXPECT_EQ(obj.triangles, m.triangles);

  // --format overrides the extension; --json reports what was written.
  const auto to_ascii = run_cli("--json convert " + q(dir / "out.obj") + " " + q(dir / "back.ply") + " --format ply-ascii");
  ASSERT_EQ(to_ascii.exit_code, 0) << to_ascii.err;
  const auto summary = nlohmann::json::parse(to_ascii.out);
  EXPECT_EQ(summary["command"], "convert");
  EXPECT_EQ(summary["format"], "ply-ascii");
  EXPECT_EQ(summary["vertices"], 4);
  EXPECT_EQ(summary["triangles"], 2);
  EXPECT_EQ(summary["normals"], true);
  EXPECT_EQ(test::read_file(dir / "back.ply").substr(0, 21), "ply\nformat ascii 1.0\n");
  EXPECT_EQ(read_mesh(dir / "back.ply").vertices, m.vertices);

  const auto ply_to_ply = run_cli("-q convert " + q(dir / "in.ply") + " " + q(dir / "copy.ply"));
  ASSERT_EQ(ply_to_ply.exit_code, 0) << ply_to_ply.err;
  EXPECT_EQ(ply_to_ply.out, "");
  EXPECT_EQ(read_mesh(dir / "copy.ply").vertex_attributes, m.vertex_attributes);

  const auto to_xyz = run_cli("convert " + q(dir / "in.ply") + " " + q(dir / "pts.xyz"));
  ASSERT_EQ(to_xyz.exit_code, 0) << to_xyz.err;
  EXPECT_NE(to_xyz.out.find("note: faces dropped"), std::string::npos);
  EXPECT_EQ(read_point_cloud(dir / "pts.xyz").positions, m.vertices);
  EXPECT_EQ(listing(dir.path()), (std::vector<std::string>{"back.ply", "copy.ply", "in.ply", "out.obj", "pts.xyz"}));
}

TEST(CliConvert, BadInputsExitOneWithALocatedLineAndNoOutput) {
  ScratchDir dir("tessera-cli-io");
  std::size_t index_offset = 0;
  const std::string bad_index = binary_ply_with_bad_index(index_offset);
  const std::string trunc_header =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
      "end_header\n";
  struct Case {
    std::string file;
    std::string bytes;
    std::string where;  // after the input path in the message
  };
  const std::vector<Case> cases = {
      {"empty.ply", "", ": empty file"},
      {"header.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", ":4: malformed PLY header"},
      {"type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", ":4: unsupported PLY property type"},
      {"trunc.ply", trunc_header + "0123456789abcdefghijklmnopq",  // row 1 of 24 bytes is cut
       ": byte " + std::to_string(trunc_header.size() + 24) + ": truncated PLY body"},
      {"index.ply", bad_index, ": byte " + std::to_string(index_offset) + ": face 0 references vertex 5"},
      {"nan.xyz", "0 0 0\n1 nan 2\n", ":2: NaN or infinite coordinate"},
      {"index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n", ":6: vertex index 9 out of range"},
      {"index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", ":4: relative vertex index -4"},
      {"words.obj", "v 0 zero 0\n", ":1: expected a number"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.file);
    write_file(dir / c.file, c.bytes);
    const std::string expected = "tessera: error: " + (dir / c.file).string() + c.where;
    for (const char* out : {"out.ply", "out.obj", "out.xyz"}) {
      // -q: nothing but the error reaches stderr, on one line.
      const auto r = run_cli("-q convert " + q(dir / c.file) + " " + q(dir / out));
      EXPECT_EQ(r.exit_code, 1) << r.err;
      EXPECT_EQ(r.err.rfind(expected, 0), 0u) << r.err;
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
      EXPECT_FALSE(fs::exists(dir / out));
    }
    // Without -q progress lines come first; the error is still one line, the last.
    const auto loud = run_cli("convert " + q(dir / c.file) + " " + q(dir / "out.off"));
    EXPECT_EQ(loud.exit_code, 1);
    const std::size_t last = loud.err.rfind('\n', loud.err.size() - 2);
    EXPECT_EQ(loud.err.substr(last == std::string::npos ? 0 : last + 1).rfind(expected, 0), 0u) << loud.err;
    EXPECT_EQ(loud.out, "");
    // An existing output survives a failed conversion.
    write_file(dir / "existing.ply", "precious");
    const auto r = run_cli("convert " + q(dir / c.file) + " " + q(dir / "existing.ply"));
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_EQ(test::read_file(dir / "existing.ply"), "precious");
    fs::remove(dir / "existing.ply");
    fs::remove(dir / c.file);
    EXPECT_TRUE(fs::is_empty(dir.path())) << "left behind: " << listing(dir.path()).front();
  }
}

TEST(CliConvert, UnreadableInputUnknownFormatAndUnwritableOutput) {
  ScratchDir dir("tessera-cli-io");
  const auto missing = run_cli("-q convert " + q(dir / "nope.ply") + " " + q(dir / "out.ply"));
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(missing.err, "tessera: error: " + (dir / "nope.ply").string() + ": cannot open: No such file or directory\n");
  write_file(dir / "in.xyz", "1 2 3\n");
  const auto ext = run_cli("convert " + q(dir / "in.xyz") + " " + q(dir / "out.stl"));
  EXPECT_EQ(ext.exit_code, 1);
  EXPECT_NE(ext.err.find("out.stl: unknown file extension '.stl'"), std::string::npos) << ext.err;
  const auto bad_flag = run_cli("convert " + q(dir / "in.xyz") + " " + q(dir / "out.ply") + " --format stl");
  EXPECT_EQ(bad_flag.exit_code, 2);
  const auto no_dir = run_cli("convert " + q(dir / "in.xyz") + " " + q(dir / "sub" / "out.ply"));
  EXPECT_EQ(no_dir.exit_code, 1);
  EXPECT_NE(no_dir.err.find((dir / "sub" / "out.ply").string() + ": cannot create a temporary file"), std::string::npos)
      << no_dir.err;
  EXPECT_EQ(listing(dir.path()), (std::vector<std::string>{"in.xyz"}));
}

}  // namespace
}  // namespace tessera
