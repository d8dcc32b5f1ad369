// Readers and writers: exact round trips through every format, PLY byte orders and
// property types, the text formats' syntax, and a located error for every kind of bad input.

#include "tessera/io/io.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "support/support.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

namespace fs = std::filesystem;
using test::ScratchDir;
using test::write_file;

constexpr unsigned kSeed = 20261214;

/// A random mesh with normals, two attributes and triangles over its vertices; the values
/// span many magnitudes so that text printing is really exercised.
TriangleMesh random_mesh(std::size_t n, std::size_t num_triangles, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> ex(-30, 30);
  TriangleMesh m;
  m.vertices.resize(3, static_cast<Eigen::Index>(n));
  m.normals.resize(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index j = 0; j < m.vertices.cols(); ++j) {
    for (int c = 0; c < 3; ++c) m.vertices(c, j) = std::ldexp(u(rng), ex(rng));
    m.normals.col(j) = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
  }
  m.vertices(0, 0) = 0.1;  // not representable in binary: the classic round-trip trap
  m.vertices(1, 0) = -0.0;
  m.vertices(2, 0) = std::numeric_limits<double>::denorm_min();
  auto& a = m.vertex_attributes["alpha"];
  auto& b = m.vertex_attributes["boundary"];
  for (std::size_t j = 0; j < n; ++j) {
    a.push_back(u(rng) * 1e-7);
    b.push_back(static_cast<double>(j % 2));
  }
  std::uniform_int_distribution<VertexIndex> pick(0, static_cast<VertexIndex>(n - 1));
  for (std::size_t t = 0; t < num_triangles; ++t) m.triangles.push_back({pick(rng), pick(rng), pick(rng)});
  return m;
}

/// Bit-exact comparison (distinguishes -0.0 from 0.0).
void expect_bits_equal(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b, const char* what) {
  ASSERT_EQ(a.cols(), b.cols()) << what;
  for (Eigen::Index j = 0; j < a.cols(); ++j) {
    for (int c = 0; c < 3; ++c) {
      ASSERT_EQ(std::bit_cast<std::uint64_t>(a(c, j)), std::bit_cast<std::uint64_t>(b(c, j)))
          << what << " (" << c << ", " << j << "): " << a(c, j) << " vs " << b(c, j);
    }
  }
}

Error expect_error(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e;
  }
  ADD_FAILURE() << "no tessera::Error thrown";
  return Error(ErrorCode::kInternal, "");
}

// ---- binary PLY building blocks ----

template <typename T>
void put(std::string& s, T v, bool big_endian = false) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big_endian) std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

std::string ply_header(const std::string& format, const std::string& elements) {
  return "ply\nformat " + format + " 1.0\n" + elements + "end_header\n";
}

// ---- round trips ----

TEST(IoRoundTrip, EveryFormatKeepsCoordinatesExactly) {
  std::printf("seed %u\n", kSeed);
  const TriangleMesh original = random_mesh(500, 300, kSeed);
  ScratchDir dir("tessera-io");
  // ascii ↔ binary ↔ OBJ ↔ OFF ↔ XYZ ↔ binary: each hop reads the previous hop's file.
  const std::vector<std::pair<std::string, FileFormat>> chain = {
      {"a.ply", FileFormat::kPlyBinary}, {"b.ply", FileFormat::kPlyAscii}, {"c.obj", FileFormat::kObj},
      {"d.off", FileFormat::kOff},       {"e.xyz", FileFormat::kXyz},      {"f.ply", FileFormat::kPlyBinary},
      {"g.ply", FileFormat::kPlyAscii}};
  TriangleMesh current = original;
  for (const auto& [file, format] : chain) {
    SCOPED_TRACE(file);
    write_mesh(current, dir / file, {.format = format});
    TriangleMesh back = read_geometry(dir / file);
    expect_bits_equal(back.vertices, original.vertices, "vertices");
    expect_bits_equal(back.normals, original.normals, "normals");
    const bool keeps_faces = format != FileFormat::kXyz;
    const bool keeps_attributes = format == FileFormat::kPlyBinary || format == FileFormat::kPlyAscii;
    if (keeps_faces) {
      EXPECT_EQ(back.triangles, current.triangles);
    } else {
      EXPECT_TRUE(back.triangles.empty());
    }
    if (keeps_attributes) {
      EXPECT_EQ(back.vertex_attributes, current.vertex_attributes);
    } else {
      EXPECT_TRUE(back.vertex_attributes.empty());
    }
    // Carry on with what this format kept; restore faces after the XYZ hop.
    if (!keeps_faces) back.triangles = original.triangles;
    current = std::move(back);
  }
}

TEST(IoRoundTrip, TextFormatsPrintAtMost17SignificantDigits) {
  TriangleMesh m;
  m.vertices.resize(3, 1);
  m.vertices << 0.1 + 0.2, 1.0 / 3.0, -std::numeric_limits<double>::max();
  ScratchDir dir("tessera-io");
  for (const char* file : {"t.xyz", "t.obj", "t.off"}) {
    write_mesh(m, dir / file);
    const std::string text = test::read_file(dir / file);
    // 0.1 + 0.2 needs all 17 digits; 1/3 needs 16.
    EXPECT_NE(text.find("0.30000000000000004"), std::string::npos) << file << ":\n" << text;
    EXPECT_NE(text.find("0.3333333333333333"), std::string::npos) << file;
    expect_bits_equal(read_geometry(dir / file).vertices, m.vertices, file);
  }
}

TEST(IoRoundTrip, PointCloudWithoutNormalsOrFacesEveryFormat) {
  PointCloud cloud;
  cloud.positions = random_mesh(64, 0, kSeed + 1).vertices;
  ScratchDir dir("tessera-io");
  for (const char* file : {"p.ply", "p.obj", "p.off", "p.xyz", "p.pts", "p.txt"}) {
    write_point_cloud(cloud, dir / file);
    const PointCloud back = read_point_cloud(dir / file);
    expect_bits_equal(back.positions, cloud.positions, file);
    EXPECT_FALSE(back.has_normals()) << file;
    EXPECT_EQ(back.normals.cols(), 0) << file;
  }
  write_point_cloud(cloud, dir / "q.ply", {.format = FileFormat::kPlyAscii});
  EXPECT_EQ(test::read_file(dir / "q.ply").substr(0, 23), "ply\nformat ascii 1.0\nco");
  EXPECT_EQ(test::read_file(dir / "p.ply").substr(0, 36), "ply\nformat binary_little_endian 1.0\n");
}

TEST(IoRoundTrip, WritingIsDeterministic) {
  const TriangleMesh m = random_mesh(200, 100, kSeed + 2);
  ScratchDir dir("tessera-io");
  for (const char* file : {"a.ply", "a.obj", "a.off", "a.xyz"}) {
    write_mesh(m, dir / file);
    const std::string first = test::read_file(dir / file);
    write_mesh(m, dir / file);
    EXPECT_EQ(first, test::read_file(dir / file)) << file;
  }
}

TEST(IoRoundTrip, ProgressReportsStartAndEnd) {
  const TriangleMesh m = random_mesh(100, 10, kSeed + 3);
  ScratchDir dir("tessera-io");
  std::vector<std::pair<std::string, double>> calls;
  auto cb = [&](std::string_view stage, double f) { calls.emplace_back(std::string(stage), f); };
  write_mesh(m, dir / "m.ply", {.progress = cb});
  ASSERT_GE(calls.size(), 2u);
  EXPECT_EQ(calls.front(), std::make_pair(std::string("write"), 0.0));
  EXPECT_EQ(calls.back(), std::make_pair(std::string("write"), 1.0));
  calls.clear();
  read_geometry(dir / "m.ply", {.progress = cb});
  EXPECT_EQ(calls.front(), std::make_pair(std::string("read"), 0.0));
  EXPECT_EQ(calls.back(), std::make_pair(std::string("read"), 1.0));
  for (const auto& [stage, f] : calls) EXPECT_TRUE(f >= 0.0 && f <= 1.0);
}

// ---- PLY specifics ----

/// One vertex of every scalar type, in either byte order, with known values.
std::string every_type_ply(bool big_endian, bool sized_names) {
  const char* names[8][2] = {{"char", "int8"},   {"uchar", "uint8"}, {"short", "int16"},   {"ushort", "uint16"},
                             {"int", "int32"},   {"uint", "uint32"}, {"float", "float32"}, {"double", "float64"}};
  std::string props;
  const char* pnames[8] = {"a_i8", "a_u8", "a_i16", "a_u16", "a_i32", "a_u32", "x", "y"};
  for (int i = 0; i < 8; ++i) props += std::string("property ") + names[i][sized_names] + " " + pnames[i] + "\n";
  props += "property double z\n";
  std::string s = ply_header(big_endian ? "binary_big_endian" : "binary_little_endian", "element vertex 2\n" + props);
  for (int row = 0; row < 2; ++row) {
    const int sign = row == 0 ? 1 : -1;
    put<std::int8_t>(s, static_cast<std::int8_t>(-100 * sign), big_endian);
    put<std::uint8_t>(s, 250, big_endian);
    put<std::int16_t>(s, static_cast<std::int16_t>(-30000 * sign), big_endian);
    put<std::uint16_t>(s, 60000, big_endian);
    put<std::int32_t>(s, -2000000000 * sign, big_endian);
    put<std::uint32_t>(s, 4000000000u, big_endian);
    put<float>(s, 0.1f * static_cast<float>(sign), big_endian);
    put<double>(s, 0.1 * sign, big_endian);
    put<double>(s, 1e300 * sign, big_endian);
  }
  return s;
}

TEST(IoPly, EveryScalarTypeInBothByteOrders) {
  for (bool be : {false, true}) {
    for (bool sized : {false, true}) {
      SCOPED_TRACE(std::string(be ? "big" : "little") + (sized ? " int8..float64" : " char..double"));
      const TriangleMesh m = read_geometry_from_memory(every_type_ply(be, sized), FileFormat::kAuto, "t.ply");
      ASSERT_EQ(m.num_vertices(), 2u);
      EXPECT_EQ(m.vertices(0, 0), static_cast<double>(0.1f));  // float widened exactly
      EXPECT_EQ(m.vertices(1, 0), 0.1);
      EXPECT_EQ(m.vertices(2, 0), 1e300);
      EXPECT_EQ(m.vertices(0, 1), static_cast<double>(-0.1f));
      EXPECT_EQ(m.vertices(2, 1), -1e300);
      const auto& a = m.vertex_attributes;
      ASSERT_EQ(a.size(), 6u);
      EXPECT_EQ(a.at("a_i8"), (std::vector<double>{-100, 100}));
      EXPECT_EQ(a.at("a_u8"), (std::vector<double>{250, 250}));
      EXPECT_EQ(a.at("a_i16"), (std::vector<double>{-30000, 30000}));
      EXPECT_EQ(a.at("a_u16"), (std::vector<double>{60000, 60000}));
      EXPECT_EQ(a.at("a_i32"), (std::vector<double>{-2e9, 2e9}));
      EXPECT_EQ(a.at("a_u32"), (std::vector<double>{4e9, 4e9}));
      EXPECT_FALSE(m.has_normals());
    }
  }
}

TEST(IoPly, AsciiMatchesBinary) {
  const std::string ascii = ply_header("ascii",
                                       "element vertex 2\nproperty char a_i8\nproperty float x\nproperty float y\n"
                                       "property double z\nproperty ushort a_u16\n") +
                            "-100 0.1 -2.5 1e300 60000\n100 -0.1 +3 -1e300 0\n";
  const TriangleMesh m = read_geometry_from_memory(ascii, FileFormat::kAuto, "a.ply");
  ASSERT_EQ(m.num_vertices(), 2u);
  // ascii values are parsed as the decimal text says (not rounded to float).
  EXPECT_EQ(m.vertices(0, 0), 0.1);
  EXPECT_EQ(m.vertices(1, 1), 3.0);
  EXPECT_EQ(m.vertices(2, 1), -1e300);
  EXPECT_EQ(m.vertex_attributes.at("a_u16"), (std::vector<double>{60000, 0}));
}

TEST(IoPly, NormalsListsOtherElementsAndPolygons) {
  for (bool be : {false, true}) {
    // An element before the vertices, a list inside the vertex rows, a face with an extra
    // property before its ushort/uint list, a pentagon, and an element after the faces.
    std::string s = ply_header(be ? "binary_big_endian" : "binary_little_endian",
                               "element camera 1\nproperty float f\nproperty list uchar float k\n"
                               "element vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
                               "property list int uchar junk\nproperty float nx\nproperty float ny\nproperty float nz\n"
                               "element face 3\nproperty uchar flags\nproperty list ushort uint vertex_indices\n"
                               "property list uint8 int16 extra\n"
                               "element edge 1\nproperty int vertex1\nproperty int vertex2\n");
    put<float>(s, 1.f, be);
    put<std::uint8_t>(s, 2, be);
    put<float>(s, 3.f, be);
    put<float>(s, 4.f, be);
    for (int j = 0; j < 5; ++j) {
      put<float>(s, static_cast<float>(j), be);
      put<float>(s, static_cast<float>(j * j), be);
      put<float>(s, -1.f, be);
      put<std::int32_t>(s, j, be);  // j junk bytes follow
      for (int k = 0; k < j; ++k) put<std::uint8_t>(s, 0xee, be);
      put<float>(s, 0.f, be);
      put<float>(s, 0.f, be);
      put<float>(s, 1.f, be);
    }
    auto face = [&](std::vector<std::uint32_t> idx) {
      put<std::uint8_t>(s, 7, be);
      put<std::uint16_t>(s, static_cast<std::uint16_t>(idx.size()), be);
      for (auto i : idx) put<std::uint32_t>(s, i, be);
      put<std::uint8_t>(s, 1, be);
      put<std::int16_t>(s, -1, be);
    };
    face({0, 1, 2});
    face({0, 1, 2, 3, 4});
    face({4, 3});  // a degenerate 2-gon contributes no triangle
    put<std::int32_t>(s, 0, be);
    put<std::int32_t>(s, 1, be);
    const TriangleMesh m = read_geometry_from_memory(s, FileFormat::kAuto, "p.ply");
    ASSERT_EQ(m.num_vertices(), 5u);
    for (int j = 0; j < 5; ++j) {
      EXPECT_EQ(m.vertices.col(j), Eigen::Vector3d(j, j * j, -1));
      EXPECT_EQ(m.normals.col(j), Eigen::Vector3d(0, 0, 1));
    }
    EXPECT_TRUE(m.vertex_attributes.empty());
    const std::vector<Triangle> expected = {{0, 1, 2}, {0, 1, 2}, {0, 2, 3}, {0, 3, 4}};
    EXPECT_EQ(m.triangles, expected);
  }
}

TEST(IoPly, PartialNormalsBecomeAttributesAndFaceIndexTypes) {
  const std::string ascii = ply_header("ascii",
                                       "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                       "property float nx\nelement face 1\nproperty list int8 uint16 vertex_index\n") +
                            "0 0 0 5\r\n1 0 0 6\r\n0 1 0 7\r\n3 2 1 0\r\n";
  const TriangleMesh m = read_geometry_from_memory(ascii, FileFormat::kPlyAscii, "n.ply");
  EXPECT_FALSE(m.has_normals());
  EXPECT_EQ(m.vertex_attributes.at("nx"), (std::vector<double>{5, 6, 7}));
  EXPECT_EQ(m.triangles, (std::vector<Triangle>{{2, 1, 0}}));
}

TEST(IoPly, RealScansReadWithHeaderCounts) {
  TESSERA_REQUIRE_DATA(bunny, "bunny.ply");
  TESSERA_REQUIRE_DATA(bunny_points, "bunny.points.ply");
  TESSERA_REQUIRE_DATA(office, "pcl_office1.points.ply");
  const TriangleMesh m = read_mesh(bunny);
  EXPECT_EQ(m.num_vertices(), 35947u);  // the header's counts
  EXPECT_EQ(m.num_triangles(), 69451u);
  const PointCloud c = read_point_cloud(bunny_points);
  EXPECT_EQ(c.size(), 35947u);
  // Both files hold the same float vertices.
  expect_bits_equal(c.positions, m.vertices, "bunny");
  const PointCloud o = read_point_cloud(office);
  EXPECT_EQ(o.size(), 254456u);
  EXPECT_EQ(o.attributes.count("red") + o.attributes.count("green") + o.attributes.count("blue"), 3u);
  for (double r : o.attributes.at("red")) ASSERT_TRUE(r >= 0 && r <= 255 && r == std::floor(r));
  // Rewriting as double PLY and reading back is exact.
  ScratchDir dir("tessera-io");
  write_mesh(m, dir / "b.ply");
  const TriangleMesh back = read_mesh(dir / "b.ply");
  expect_bits_equal(back.vertices, m.vertices, "bunny rewritten");
  EXPECT_EQ(back.triangles, m.triangles);
}

// ---- text formats ----

TEST(IoXyz, CommentsBlankLinesNormalsAndPtsCount) {
  const TriangleMesh a =
      read_geometry_from_memory("# header\n\n1 2 3\n  -4.5\t5e-3 +6 # tail\r\n\n7 8 9\n", FileFormat::kXyz, "a.xyz");
  ASSERT_EQ(a.num_vertices(), 3u);
  EXPECT_EQ(a.vertices.col(1), Eigen::Vector3d(-4.5, 5e-3, 6));
  EXPECT_FALSE(a.has_normals());
  const TriangleMesh b = read_geometry_from_memory("2\n0 0 0 0 0 1\n1 1 1 0 1 0\n", FileFormat::kAuto, "b.pts");
  ASSERT_EQ(b.num_vertices(), 2u);
  EXPECT_EQ(b.normals.col(1), Eigen::Vector3d(0, 1, 0));
  EXPECT_TRUE(read_geometry_from_memory("# nothing\n", FileFormat::kXyz, "c.xyz").vertices.cols() == 0);
}

TEST(IoOff, VariantsCommentsAndPolygons) {
  const TriangleMesh a = read_geometry_from_memory(
      "OFF\n# comment\n\n5 2 0\n0 0 0\n1 0 0\n1 1 0 # c\n0 1 0\n0.5 2 0\n3 0 1 2\n5 0 1 2 4 3 255 0 0\n",
      FileFormat::kAuto, "a.off");
  ASSERT_EQ(a.num_vertices(), 5u);
  EXPECT_EQ(a.triangles, (std::vector<Triangle>{{0, 1, 2}, {0, 1, 2}, {0, 2, 4}, {0, 4, 3}}));
  const TriangleMesh b = read_geometry_from_memory("NOFF 2 0 0\n0 0 0 0 0 1\n1 2 3 1 0 0\n", FileFormat::kAuto, "b.off");
  ASSERT_TRUE(b.has_normals());
  EXPECT_EQ(b.normals.col(1), Eigen::Vector3d(1, 0, 0));
  const TriangleMesh c = read_geometry_from_memory("COFF\n3 1\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 1 1 1 1\n3 2 1 0\n",
                                                   FileFormat::kAuto, "c.off");
  EXPECT_FALSE(c.has_normals());
  EXPECT_EQ(c.vertices.col(2), Eigen::Vector3d(0, 1, 0));
  EXPECT_EQ(c.triangles, (std::vector<Triangle>{{2, 1, 0}}));
  // No extension: recognised by its keyword.
  EXPECT_EQ(read_geometry_from_memory("OFF\n1 0 0\n1 2 3\n", FileFormat::kAuto, "noext").num_vertices(), 1u);
}

TEST(IoObj, FaceFormsNegativeIndicesAndNormals) {
  const std::string obj =
      "# cube corner\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0\nvt 0 0\nvt 1 1\n"
      "vn 0 0 1\ng side\ns 1\nusemtl red\n"
      "f 1 2 3\nf 1/1 2/2 3/1\nf 1//1 2//1 3//1\nf 1/1/1 2/2/1 3/1/1 4/2/1\nf -4 -3 -1\nl 1 2\n";
  const TriangleMesh m = read_geometry_from_memory(obj, FileFormat::kAuto, "m.obj");
  ASSERT_EQ(m.num_vertices(), 4u);
  EXPECT_EQ(m.vertices.col(2), Eigen::Vector3d(1, 1, 0));
  const std::vector<Triangle> expected = {{0, 1, 2}, {0, 1, 2}, {0, 1, 2}, {0, 1, 2}, {0, 2, 3}, {0, 1, 3}};
  EXPECT_EQ(m.triangles, expected);
  // Some corners have no normal: no per-vertex normals are invented.
  EXPECT_FALSE(m.has_normals());

  const TriangleMesh n = read_geometry_from_memory(
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 -1\nf 1//2 2//2 3//2\n", FileFormat::kObj, "n.obj");
  ASSERT_TRUE(n.has_normals());
  for (int j = 0; j < 3; ++j) EXPECT_EQ(n.normals.col(j), Eigen::Vector3d(0, 0, -1));
  // A vertex with two different normals: OBJ's split normals cannot be vertex normals.
  const TriangleMesh s = read_geometry_from_memory(
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvn 1 0 0\nf 1//1 2//1 3//1\nf 2//2 4//2 3//2\n", FileFormat::kObj,
      "s.obj");
  EXPECT_FALSE(s.has_normals());
  EXPECT_EQ(s.num_triangles(), 2u);
  // Cloud with as many normals as vertices: paired by position.
  const TriangleMesh c = read_geometry_from_memory("v 1 2 3\nvn 0 1 0\nv 4 5 6\nvn 1 0 0\n", FileFormat::kObj, "c.obj");
  ASSERT_TRUE(c.has_normals());
  EXPECT_EQ(c.normals.col(1), Eigen::Vector3d(1, 0, 0));
}

// ---- bad input: every case names the file and the line or byte offset ----

struct BadCase {
  const char* file;
  std::string bytes;
  ErrorCode code;
  std::string where;  ///< expected in what(): "file:line:" or "file: byte N:"
  std::string what;   ///< expected wording
};

std::vector<BadCase> bad_cases() {
  const std::string xyz_hdr = "element vertex 2\nproperty float x\nproperty float y\nproperty float z\n";
  const std::string le = "binary_little_endian";
  std::vector<BadCase> v;
  v.push_back({"empty.ply", "", ErrorCode::kParse, "empty.ply: empty file", "empty"});
  v.push_back({"magic.ply", "plx\nformat ascii 1.0\nend_header\n", ErrorCode::kParse, "magic.ply:1:", "first line"});
  v.push_back({"noend.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", ErrorCode::kParse,
               "noend.ply:4:", "end_header"});
  v.push_back({"keyword.ply", "ply\nformat ascii 1.0\nelemnt vertex 1\nend_header\n", ErrorCode::kParse,
               "keyword.ply:3:", "unknown keyword"});
  v.push_back({"type.ply", ply_header("ascii", "element vertex 1\nproperty float x\nproperty float128 y\n"),
               ErrorCode::kUnsupported, "type.ply:5:", "unsupported PLY property type 'float128'"});
  v.push_back({"count_type.ply", ply_header("ascii", "element face 1\nproperty list float int vertex_indices\n"),
               ErrorCode::kUnsupported, "count_type.ply:4:", "count type"});
  v.push_back({"format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n", ErrorCode::kUnsupported,
               "format.ply:2:", "unsupported PLY format"});
  v.push_back({"count.ply", "ply\nformat ascii 1.0\nelement vertex -3\nend_header\n", ErrorCode::kParse, "count.ply:3:",
               "element <name> <count>"});
  v.push_back({"nox.ply", ply_header("ascii", "element vertex 1\nproperty float y\nproperty float z\n"), ErrorCode::kParse,
               "nox.ply:3:", "no property 'x'"});
  {
    // 2 rows of 12 bytes declared, 18 bytes present: row 1 starts at header + 12.
    std::string s = ply_header(le, xyz_hdr);
    const std::size_t body = s.size();
    for (int i = 0; i < 4; ++i) put<float>(s, 1.f);
    s += "ab";
    v.push_back({"trunc.ply", s, ErrorCode::kParse, "trunc.ply: byte " + std::to_string(body + 12) + ":",
                 "truncated PLY body: element 'vertex' row 1 of 2"});
  }
  {
    std::string s = ply_header(le, xyz_hdr + "element face 1\nproperty list uchar int vertex_indices\n");
    for (int i = 0; i < 6; ++i) put<float>(s, 0.f);
    const std::size_t face = s.size();
    put<std::uint8_t>(s, 3);
    put<std::int32_t>(s, 0);
    put<std::int32_t>(s, 1);
    v.push_back({"trunc_face.ply", s, ErrorCode::kParse, "trunc_face.ply: byte " + std::to_string(face + 1) + ":",
                 "truncated PLY body: element 'face' row 0 of 1"});
    put<std::int32_t>(s, 2);  // index 2 of 2 vertices: out of range, at face + 9
    v.push_back({"index.ply", s, ErrorCode::kParse, "index.ply: byte " + std::to_string(face + 9) + ":",
                 "face 0 references vertex 2 (the file has 2 vertices)"});
  }
  {
    std::string s = ply_header(le, xyz_hdr + "element face 1\nproperty list uchar int vertex_indices\n");
    for (int i = 0; i < 6; ++i) put<float>(s, 0.f);
    const std::size_t face = s.size();
    put<std::uint8_t>(s, 3);
    put<std::int32_t>(s, 0);
    put<std::int32_t>(s, -1);
    put<std::int32_t>(s, 1);
    v.push_back({"negative.ply", s, ErrorCode::kParse, "negative.ply: byte " + std::to_string(face + 5) + ":",
                 "references vertex -1"});
  }
  {
    std::string s = ply_header(le, xyz_hdr);
    const std::size_t body = s.size();
    for (int i = 0; i < 4; ++i) put<float>(s, 0.f);
    put<float>(s, std::numeric_limits<float>::quiet_NaN());  // row 1, y: body + 16
    put<float>(s, 0.f);
    v.push_back({"nan.ply", s, ErrorCode::kParse, "nan.ply: byte " + std::to_string(body + 16) + ":",
                 "vertex 1 has a NaN or infinite y"});
  }
  {
    std::string s = ply_header("binary_big_endian", xyz_hdr);
    const std::size_t body = s.size();
    put<float>(s, std::numeric_limits<float>::infinity(), true);
    for (int i = 0; i < 5; ++i) put<float>(s, 0.f, true);
    v.push_back({"inf_be.ply", s, ErrorCode::kParse, "inf_be.ply: byte " + std::to_string(body) + ":",
                 "vertex 0 has a NaN or infinite x"});
  }
  v.push_back({"ascii_nan.ply", ply_header("ascii", xyz_hdr) + "0 0 0\n0 nan 0\n", ErrorCode::kParse, "ascii_nan.ply:9:",
               "NaN or infinite y"});
  v.push_back({"ascii_index.ply",
               ply_header("ascii", xyz_hdr + "element face 1\nproperty list uchar int vertex_indices\n") +
                   "0 0 0\n0 1 0\n3 0 1 7\n",
               ErrorCode::kParse, "ascii_index.ply:12:", "references vertex 7"});
  v.push_back({"ascii_trunc.ply", ply_header("ascii", xyz_hdr) + "0 0 0\n0 1\n", ErrorCode::kParse, "ascii_trunc.ply:9:",
               "truncated PLY body"});
  v.push_back({"ascii_word.ply", ply_header("ascii", xyz_hdr) + "0 0 0\n0 one 0\n", ErrorCode::kParse,
               "ascii_word.ply:9:", "found 'one'"});
  v.push_back({"xyz_word.xyz", "1 2 3\n4 5 six\n", ErrorCode::kParse, "xyz_word.xyz:2:", "found 'six'"});
  v.push_back({"xyz_nan.xyz", "# c\n1 2 3\n4 5 nan\n", ErrorCode::kParse, "xyz_nan.xyz:3:", "NaN or infinite"});
  v.push_back({"xyz_inf.xyz", "1 2 3\n4 -inf 5\n", ErrorCode::kParse, "xyz_inf.xyz:2:", "NaN or infinite"});
  v.push_back({"xyz_huge.xyz", "1 2 3\n4 1e999 5\n", ErrorCode::kParse, "xyz_huge.xyz:2:", "NaN or infinite"});
  v.push_back({"xyz_cols.xyz", "1 2 3\n4 5\n", ErrorCode::kParse, "xyz_cols.xyz:2:", "expected 3 numbers"});
  v.push_back({"xyz_first.xyz", "\n1 2 3 4\n", ErrorCode::kParse, "xyz_first.xyz:2:", "expected 3 (x y z) or 6"});
  v.push_back({"off_head.off", "OFFF\n", ErrorCode::kParse, "off_head.off:1:", "expected 'OFF'"});
  v.push_back({"off_4d.off", "4OFF\n1 0 0\n", ErrorCode::kUnsupported, "off_4d.off:1:", "unsupported OFF variant"});
  v.push_back({"off_counts.off", "OFF\n# c\nthree 1 0\n", ErrorCode::kParse, "off_counts.off:3:", "<vertices> <faces>"});
  v.push_back({"off_trunc.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n", ErrorCode::kParse, "off_trunc.off:4:", "2 of 3 vertices"});
  v.push_back({"off_index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", ErrorCode::kParse, "off_index.off:6:",
               "vertex index 3 out of range"});
  v.push_back({"off_short_face.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n", ErrorCode::kParse,
               "off_short_face.off:6:", "face has 3 indices, its count says 4"});
  v.push_back({"off_nan.off", "OFF\n1 0 0\n0 NaN 0\n", ErrorCode::kParse, "off_nan.off:3:", "NaN or infinite"});
  v.push_back({"obj_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n", ErrorCode::kParse, "obj_index.obj:5:",
               "vertex index 4 out of range (the file has 3 vertices)"});
  v.push_back({"obj_zero.obj", "v 0 0 0\nf 0 1 1\n", ErrorCode::kParse, "obj_zero.obj:2:", "index 0"});
  v.push_back({"obj_rel.obj", "v 0 0 0\nv 1 0 0\nf -1 -2 -3\n", ErrorCode::kParse, "obj_rel.obj:3:",
               "relative vertex index -3"});
  v.push_back({"obj_nan.obj", "v 0 0 0\nv 1 inf 0\n", ErrorCode::kParse, "obj_nan.obj:2:", "NaN or infinite"});
  v.push_back({"obj_short.obj", "v 0 0\n", ErrorCode::kParse, "obj_short.obj:1:", "missing vertex coordinate"});
  v.push_back({"obj_vn.obj", "v 0 0 0\nvn 0 0 1\nf 1//1 1//2 1//1\n", ErrorCode::kParse, "obj_vn.obj:3:",
               "normal index 2 out of range"});
  return v;
}

TEST(IoBadInput, EveryCaseIsALocatedError) {
  ScratchDir dir("tessera-io");
  for (const BadCase& c : bad_cases()) {
    SCOPED_TRACE(c.file);
    // From memory and from a file (whose name, with its folder, leads the message).
    const Error mem = expect_error([&] { read_geometry_from_memory(c.bytes, FileFormat::kAuto, c.file); });
    EXPECT_EQ(mem.code(), c.code) << mem.what();
    EXPECT_EQ(std::string(mem.what()).rfind(c.where, 0), 0u) << mem.what();
    EXPECT_NE(std::string(mem.what()).find(c.what), std::string::npos) << mem.what();
    EXPECT_EQ(std::string(mem.what()).find('\n'), std::string::npos) << "one line";
    write_file(dir / c.file, c.bytes);
    const Error file = expect_error([&] { read_geometry(dir / c.file); });
    EXPECT_EQ(std::string(file.what()), (dir / c.file).string() + std::string(mem.what()).substr(std::strlen(c.file)));
  }
}

TEST(IoBadInput, FuzzerRegressions) {
  // fuzz_ply: an empty vertex element followed by faces (UBSan: offset on a null pointer).
  const std::string empty_vertices = ply_header("ascii",
                                                "element vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
                                                "property uchar red\nelement face 1\nproperty list uchar int vertex_indices\n") +
                                     "3 0 1 2\n";
  const Error e = expect_error([&] { read_geometry_from_memory(empty_vertices, FileFormat::kAuto, "f.ply"); });
  EXPECT_NE(std::string(e.what()).find("f.ply:11: face 0 references vertex 0 (the file has 0 vertices)"), std::string::npos)
      << e.what();
  const TriangleMesh none = read_geometry_from_memory(
      ply_header("binary_little_endian", "element vertex 0\nproperty float x\nproperty float y\nproperty float z\nproperty int q\n"),
      FileFormat::kAuto, "g.ply");
  EXPECT_EQ(none.num_vertices(), 0u);
  EXPECT_EQ(none.vertex_attributes.at("q").size(), 0u);
}

TEST(IoBadInput, AbsurdCountsFailBeforeAllocating) {
  const std::string big = "element vertex 4000000000\nproperty double x\nproperty double y\nproperty double z\n";
  for (const char* fmt : {"ascii", "binary_little_endian"}) {
    const Error e = expect_error([&] { read_geometry_from_memory(ply_header(fmt, big) + "0 0 0\n", FileFormat::kAuto, "h.ply"); });
    EXPECT_NE(std::string(e.what()).find("truncated PLY body"), std::string::npos) << e.what();
  }
  const Error off = expect_error([&] { read_geometry_from_memory("OFF\n3000000000 3000000000 0\n0 0 0\n", FileFormat::kOff, "h.off"); });
  EXPECT_NE(std::string(off.what()).find("h.off:3:"), std::string::npos) << off.what();
}

TEST(IoBadInput, PathsAndKinds) {
  ScratchDir dir("tessera-io");
  const Error missing = expect_error([&] { read_geometry(dir / "missing.ply"); });
  EXPECT_EQ(missing.code(), ErrorCode::kIo);
  EXPECT_EQ(std::string(missing.what()), (dir / "missing.ply").string() + ": cannot open: No such file or directory");
  const Error folder = expect_error([&] { read_geometry(dir.path()); });
  EXPECT_EQ(folder.code(), ErrorCode::kIo);
  EXPECT_NE(std::string(folder.what()).find("is a directory"), std::string::npos);
  write_file(dir / "x.dat", "1 2 3\n");
  const Error ext = expect_error([&] { read_geometry(dir / "x.dat"); });
  EXPECT_EQ(ext.code(), ErrorCode::kUnsupported);
  EXPECT_EQ(read_geometry(dir / "x.dat", {.format = FileFormat::kXyz}).num_vertices(), 1u);

  const TriangleMesh mesh = random_mesh(10, 4, kSeed + 4);
  write_mesh(mesh, dir / "mesh.ply");
  const Error cloud_needed = expect_error([&] { read_point_cloud(dir / "mesh.ply"); });
  EXPECT_EQ(cloud_needed.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(std::string(cloud_needed.what()).find("mesh.ply: holds a mesh (4 triangles)"), std::string::npos);
  write_point_cloud(to_point_cloud(mesh), dir / "cloud.off");
  const Error mesh_needed = expect_error([&] { read_mesh(dir / "cloud.off"); });
  EXPECT_NE(std::string(mesh_needed.what()).find("cloud.off: holds a point cloud (10 points"), std::string::npos);
  EXPECT_EQ(read_point_cloud(dir / "cloud.off").size(), 10u);
}

// ---- writers: temp file + rename ----

std::vector<std::string> folder_listing(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(IoWrite, FailuresLeaveNoTempAndDoNotClobber) {
  ScratchDir dir("tessera-io");
  write_file(dir / "keep.ply", "old contents");
  TriangleMesh bad = random_mesh(5, 1, kSeed + 5);
  bad.vertices(1, 3) = std::nan("");
  EXPECT_EQ(expect_error([&] { write_mesh(bad, dir / "keep.ply"); }).code(), ErrorCode::kInvalidArgument);
  TriangleMesh bad_name = random_mesh(5, 1, kSeed + 5);
  bad_name.vertex_attributes["two words"] = std::vector<double>(5, 0.0);
  EXPECT_EQ(expect_error([&] { write_mesh(bad_name, dir / "keep.ply"); }).code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(expect_error([&] { write_mesh(random_mesh(5, 1, 1), dir / "keep.stl"); }).code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(expect_error([&] { write_mesh(random_mesh(5, 1, 1), dir / "nofolder" / "x.ply"); }).code(), ErrorCode::kIo);
  fs::create_directory(dir / "occupied.ply");  // rename over a folder fails after writing
  EXPECT_EQ(expect_error([&] { write_mesh(random_mesh(5, 1, 1), dir / "occupied.ply"); }).code(), ErrorCode::kIo);
  EXPECT_EQ(test::read_file(dir / "keep.ply"), "old contents");
  EXPECT_EQ(folder_listing(dir.path()), (std::vector<std::string>{"keep.ply", "occupied.ply"}));
}

TEST(IoWrite, WriteErrorMidFileKeepsTheOldTarget) {
  // A file-size limit makes write() fail with EFBIG part-way: in a child process, so the
  // limit cannot touch the test runner.
  ScratchDir dir("tessera-io");
  write_file(dir / "big.xyz", "old");
  const TriangleMesh m = random_mesh(100000, 0, kSeed + 6);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::signal(SIGXFSZ, SIG_IGN);
    rlimit lim{1 << 20, 1 << 20};
    ::setrlimit(RLIMIT_FSIZE, &lim);
    int code = 3;
    try {
      write_mesh(m, dir / "big.xyz");
      code = 4;
    } catch (const Error& e) {
      code = e.code() == ErrorCode::kIo && std::string(e.what()).find("write failed") != std::string::npos ? 0 : 5;
    }
    ::_exit(code);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "3: no error, 4: wrote, 5: wrong error";
  EXPECT_EQ(test::read_file(dir / "big.xyz"), "old");
  EXPECT_EQ(folder_listing(dir.path()), (std::vector<std::string>{"big.xyz"}));
}

TEST(IoFormat, NamesAndExtensions) {
  EXPECT_EQ(parse_file_format("ply"), FileFormat::kPlyBinary);
  EXPECT_EQ(parse_file_format("ply-ascii"), FileFormat::kPlyAscii);
  EXPECT_EQ(parse_file_format("obj"), FileFormat::kObj);
  EXPECT_EQ(parse_file_format("off"), FileFormat::kOff);
  EXPECT_EQ(parse_file_format("xyz"), FileFormat::kXyz);
  EXPECT_EQ(parse_file_format("stl"), std::nullopt);
  for (FileFormat f : {FileFormat::kPlyBinary, FileFormat::kPlyAscii, FileFormat::kObj, FileFormat::kOff, FileFormat::kXyz}) {
    EXPECT_EQ(parse_file_format(to_string(f)), f);
  }
  EXPECT_EQ(format_from_extension("a/b.PLY"), FileFormat::kPlyBinary);
  EXPECT_EQ(format_from_extension("b.Obj"), FileFormat::kObj);
  EXPECT_EQ(format_from_extension("b.off"), FileFormat::kOff);
  EXPECT_EQ(format_from_extension("b.pts"), FileFormat::kXyz);
  EXPECT_EQ(format_from_extension("b.txt"), FileFormat::kXyz);
  const Error e = expect_error([] { format_from_extension("mesh.stl"); });
  EXPECT_NE(std::string(e.what()).find("mesh.stl: unknown file extension '.stl'"), std::string::npos);
}

}  // namespace
}  // namespace tessera
