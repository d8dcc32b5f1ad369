// Line-oriented text formats: XYZ/PTS/TXT, OFF (Geomview), OBJ (Wavefront); readers and
// writers. Numbers are parsed with std::from_chars and printed with std::to_chars
// (shortest round-trip form), so text round trips are exact.

#include <algorithm>
#include <limits>

#include "io/io_detail.hpp"
#include "tessera/core/version.hpp"

namespace tessera::io_detail {

namespace {

constexpr std::uint64_t kMaxVertices = std::numeric_limits<VertexIndex>::max();

Eigen::Matrix3Xd to_matrix(const std::vector<double>& xyz) {
  Eigen::Matrix3Xd m(3, static_cast<Eigen::Index>(xyz.size() / 3));
  if (!xyz.empty()) std::memcpy(m.data(), xyz.data(), xyz.size() * sizeof(double));
  return m;
}

/// Parses the next token of `tok` as a finite coordinate or fails naming the line.
double coordinate(Tokens& tok, const std::string& name, std::size_t line, const char* what) {
  const std::string_view t = tok.next();
  double v = 0.0;
  if (t.empty()) fail_line(ErrorCode::kParse, name, line, std::string("missing ") + what);
  if (!parse_double(t, v)) {
    fail_line(ErrorCode::kParse, name, line, std::string("expected a number for ") + what + ", found '" + std::string(t) + "'");
  }
  if (!std::isfinite(v)) fail_line(ErrorCode::kParse, name, line, std::string("NaN or infinite ") + what);
  return v;
}

void append_xyz_line(std::string& buf, const double* p) {
  append_double(buf, p[0]);
  buf += ' ';
  append_double(buf, p[1]);
  buf += ' ';
  append_double(buf, p[2]);
}

}  // namespace

// ---- XYZ ----

TriangleMesh read_xyz(std::string_view bytes, const std::string& name, const ProgressCallback& progress) {
  LineCursor lines(bytes);
  std::string_view line;
  std::vector<double> pos;
  std::vector<double> nrm;
  // ~25 bytes per coordinate triple is a typical line; a guess, not a bound.
  pos.reserve(std::min<std::size_t>(bytes.size() / 8, bytes.size() / 25 * 3 + 3));
  int columns = 0;  // 3 or 6, fixed by the first data line
  bool first_data_line = true;
  double values[7];
  std::size_t next_report = std::size_t{1} << 24;
  while (lines.next(line)) {
    const std::string_view body = strip_comment(line);
    if (body.empty()) continue;
    Tokens tok(body);
    int found = 0;
    for (std::string_view t = tok.next(); !t.empty(); t = tok.next()) {
      if (found == 7) {
        ++found;
        break;
      }
      if (!parse_double(t, values[found])) {
        fail_line(ErrorCode::kParse, name, lines.line_number(), "expected a number, found '" + std::string(t) + "'");
      }
      ++found;
    }
    if (columns == 0) {
      std::int64_t count = 0;
      // A PTS file starts with its point count on a line of its own.
      if (first_data_line && found == 1 && parse_int(body, count)) {
        first_data_line = false;
        continue;
      }
      first_data_line = false;
      if (found != 3 && found != 6) {
        fail_line(ErrorCode::kParse, name, lines.line_number(),
                  "expected 3 (x y z) or 6 (x y z nx ny nz) numbers, found " + std::to_string(std::min(found, 7)) +
                      (found > 7 ? "+" : ""));
      }
      columns = found;
    } else if (found != columns) {
      fail_line(ErrorCode::kParse, name, lines.line_number(),
                "expected " + std::to_string(columns) + " numbers like the first point, found " +
                    std::to_string(std::min(found, 7)) + (found > 7 ? "+" : ""));
    }
    for (int c = 0; c < columns; ++c) {
      if (!std::isfinite(values[c])) {
        fail_line(ErrorCode::kParse, name, lines.line_number(),
                  std::string("NaN or infinite ") + (c < 3 ? "coordinate" : "normal component"));
      }
    }
    pos.insert(pos.end(), values, values + 3);
    if (columns == 6) nrm.insert(nrm.end(), values + 3, values + 6);
    if (pos.size() / 3 > kMaxVertices) fail_line(ErrorCode::kUnsupported, name, lines.line_number(), "more than 2^32 - 1 points");
    if (lines.offset() >= next_report) {
      report(progress, "read", static_cast<double>(lines.offset()) / static_cast<double>(bytes.size()));
      next_report += std::size_t{1} << 24;
    }
  }
  TriangleMesh mesh;
  mesh.vertices = to_matrix(pos);
  mesh.normals = to_matrix(nrm);
  return mesh;
}

void write_xyz(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress) {
  std::string& buf = out.text();
  const double* v = g.vertices.data();
  const double* n = g.normals ? g.normals->data() : nullptr;
  for (std::size_t j = 0; j < g.size(); ++j) {
    append_xyz_line(buf, v + 3 * j);
    if (n) {
      buf += ' ';
      append_xyz_line(buf, n + 3 * j);
    }
    buf += '\n';
    if ((j & 4095) == 4095) {
      out.maybe_flush();
      report(progress, "write", static_cast<double>(j) / static_cast<double>(g.size()));
    }
  }
}

// ---- OFF ----

TriangleMesh read_off(std::string_view bytes, const std::string& name, const ProgressCallback& progress) {
  LineCursor lines(bytes);
  std::string_view line;
  auto next_data_line = [&](std::string_view& body) {
    while (lines.next(line)) {
      body = strip_comment(line);
      if (!body.empty()) return true;
    }
    return false;
  };
  std::string_view body;
  if (!next_data_line(body)) fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed OFF header: no 'OFF' line");
  Tokens head(body);
  const std::string_view key = head.next();
  // [ST][C][N][4][n]OFF: texture coordinates, colours, normals, 4D, n-D.
  bool normals = false;
  {
    if (key.size() < 3 || key.substr(key.size() - 3) != "OFF") {
      fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed OFF header: expected 'OFF', found '" + std::string(key) + "'");
    }
    std::string_view prefix = key.substr(0, key.size() - 3);
    if (prefix.starts_with("ST")) prefix.remove_prefix(2);
    if (prefix.starts_with("C")) prefix.remove_prefix(1);
    if (prefix.starts_with("N")) {
      normals = true;
      prefix.remove_prefix(1);
    }
    if (!prefix.empty()) {
      fail_line(ErrorCode::kUnsupported, name, lines.line_number(), "unsupported OFF variant '" + std::string(key) + "'");
    }
  }
  Tokens counts = head;
  if (counts.done()) {
    if (!next_data_line(body)) fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed OFF header: no vertex/face counts");
    counts = Tokens(body);
  }
  std::int64_t nv = 0, nf = 0, ne = 0;
  const std::string_view tv = counts.next(), tf = counts.next(), te = counts.next();
  if (tv == "BINARY") fail_line(ErrorCode::kUnsupported, name, lines.line_number(), "binary OFF is not supported");
  if (!parse_int(tv, nv) || !parse_int(tf, nf) || (!te.empty() && !parse_int(te, ne)) || !counts.done() || nv < 0 || nf < 0) {
    fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed OFF header: expected '<vertices> <faces> [<edges>]'");
  }
  if (static_cast<std::uint64_t>(nv) > kMaxVertices) fail_line(ErrorCode::kUnsupported, name, lines.line_number(), "more than 2^32 - 1 vertices");
  // Each vertex line holds ≥ 6 bytes ("0 0 0\n"), each face line ≥ 2: bounds the reservations.
  TriangleMesh mesh;
  std::vector<double> pos, nrm;
  pos.reserve(3 * std::min<std::size_t>(static_cast<std::size_t>(nv), bytes.size() / 6));
  if (normals) nrm.reserve(pos.capacity());
  for (std::int64_t i = 0; i < nv; ++i) {
    if (!next_data_line(body)) {
      fail_line(ErrorCode::kParse, name, lines.line_number(),
                "truncated OFF file: " + std::to_string(i) + " of " + std::to_string(nv) + " vertices");
    }
    Tokens tok(body);
    for (int c = 0; c < 3; ++c) pos.push_back(coordinate(tok, name, lines.line_number(), "vertex coordinate"));
    if (normals) {
      for (int c = 0; c < 3; ++c) nrm.push_back(coordinate(tok, name, lines.line_number(), "vertex normal component"));
    }
  }
  report(progress, "read", 0.5);
  mesh.triangles.reserve(std::min<std::size_t>(static_cast<std::size_t>(nf), bytes.size() / 2));
  std::vector<VertexIndex> poly;
  for (std::int64_t f = 0; f < nf; ++f) {
    if (!next_data_line(body)) {
      fail_line(ErrorCode::kParse, name, lines.line_number(),
                "truncated OFF file: " + std::to_string(f) + " of " + std::to_string(nf) + " faces");
    }
    Tokens tok(body);
    std::int64_t k = 0;
    const std::string_view tk = tok.next();
    if (!parse_int(tk, k) || k < 0) {
      fail_line(ErrorCode::kParse, name, lines.line_number(), "expected a face's vertex count, found '" + std::string(tk) + "'");
    }
    poly.clear();
    for (std::int64_t j = 0; j < k; ++j) {
      const std::string_view t = tok.next();
      std::int64_t idx = 0;
      if (t.empty()) {
        fail_line(ErrorCode::kParse, name, lines.line_number(),
                  "face has " + std::to_string(j) + " indices, its count says " + std::to_string(k));
      }
      if (!parse_int(t, idx)) fail_line(ErrorCode::kParse, name, lines.line_number(), "expected a vertex index, found '" + std::string(t) + "'");
      if (idx < 0 || idx >= nv) {
        fail_line(ErrorCode::kParse, name, lines.line_number(),
                  "vertex index " + std::to_string(idx) + " out of range (the file has " + std::to_string(nv) + " vertices)");
      }
      poly.push_back(static_cast<VertexIndex>(idx));
    }
    // Anything after the indices is a face colour: ignored. Polygons are fanned.
    for (std::size_t j = 1; j + 1 < poly.size(); ++j) mesh.triangles.push_back({poly[0], poly[j], poly[j + 1]});
  }
  mesh.vertices = to_matrix(pos);
  mesh.normals = to_matrix(nrm);
  return mesh;
}

void write_off(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress) {
  std::string& buf = out.text();
  buf += g.normals ? "NOFF\n" : "OFF\n";
  buf += "# written by tessera ";
  buf += version();
  buf += '\n';
  append_uint(buf, g.size());
  buf += ' ';
  append_uint(buf, g.triangles.size());
  buf += " 0\n";
  const double* v = g.vertices.data();
  const double* n = g.normals ? g.normals->data() : nullptr;
  for (std::size_t j = 0; j < g.size(); ++j) {
    append_xyz_line(buf, v + 3 * j);
    if (n) {
      buf += ' ';
      append_xyz_line(buf, n + 3 * j);
    }
    buf += '\n';
    if ((j & 4095) == 4095) out.maybe_flush();
  }
  report(progress, "write", 0.7);
  for (std::size_t f = 0; f < g.triangles.size(); ++f) {
    buf += "3 ";
    append_uint(buf, g.triangles[f][0]);
    buf += ' ';
    append_uint(buf, g.triangles[f][1]);
    buf += ' ';
    append_uint(buf, g.triangles[f][2]);
    buf += '\n';
    if ((f & 4095) == 4095) out.maybe_flush();
  }
}

// ---- OBJ ----

namespace {

/// Resolves a 1-based (or negative, relative) OBJ index against `count` elements defined
/// so far; returns a 0-based index that may still be ≥ count (a forward reference,
/// checked at the end of the file).
std::int64_t obj_index(std::string_view t, std::int64_t count, const std::string& name, std::size_t line, const char* what) {
  std::int64_t i = 0;
  if (!parse_int(t, i)) fail_line(ErrorCode::kParse, name, line, std::string("expected a ") + what + " index, found '" + std::string(t) + "'");
  if (i == 0) fail_line(ErrorCode::kParse, name, line, std::string(what) + " index 0 (OBJ indices start at 1)");
  if (i < 0) {
    if (-i > count) {
      fail_line(ErrorCode::kParse, name, line,
                std::string("relative ") + what + " index " + std::to_string(i) + " reaches before the first " + what);
    }
    return count + i;
  }
  if (i > static_cast<std::int64_t>(kMaxVertices)) {
    fail_line(ErrorCode::kParse, name, line, std::string(what) + " index " + std::to_string(i) + " out of range");
  }
  return i - 1;
}

}  // namespace

TriangleMesh read_obj(std::string_view bytes, const std::string& name, const ProgressCallback& progress) {
  LineCursor lines(bytes);
  std::string_view line;
  std::vector<double> pos, vn;
  std::vector<VertexIndex> poly;
  std::vector<std::int64_t> poly_n;
  std::vector<std::int64_t> corner_normal;  // per triangle corner: 0-based vn index or -1
  TriangleMesh mesh;
  // Largest forward reference seen, with its line, checked once all vertices are known.
  std::int64_t max_v = -1, max_vn = -1;
  std::size_t max_v_line = 0, max_vn_line = 0;
  bool any_corner_normal = false, all_corner_normals = true;
  std::size_t next_report = std::size_t{1} << 24;
  while (lines.next(line)) {
    const std::string_view body = strip_comment(line);
    if (body.empty()) continue;
    Tokens tok(body);
    const std::string_view key = tok.next();
    const std::size_t ln = lines.line_number();
    if (key == "v") {
      for (int c = 0; c < 3; ++c) pos.push_back(coordinate(tok, name, ln, "vertex coordinate"));
      if (pos.size() / 3 > kMaxVertices) fail_line(ErrorCode::kUnsupported, name, ln, "more than 2^32 - 1 vertices");
    } else if (key == "vn") {
      for (int c = 0; c < 3; ++c) vn.push_back(coordinate(tok, name, ln, "normal component"));
      if (vn.size() / 3 > kMaxVertices) fail_line(ErrorCode::kUnsupported, name, ln, "more than 2^32 - 1 normals");
    } else if (key == "f") {
      poly.clear();
      poly_n.clear();
      const auto nv = static_cast<std::int64_t>(pos.size() / 3);
      const auto nn = static_cast<std::int64_t>(vn.size() / 3);
      for (std::string_view ref = tok.next(); !ref.empty(); ref = tok.next()) {
        // v, v/vt, v//vn, v/vt/vn
        const std::size_t s1 = ref.find('/');
        const std::int64_t v = obj_index(ref.substr(0, s1), nv, name, ln, "vertex");
        std::int64_t n = -1;
        if (s1 != std::string_view::npos) {
          const std::string_view rest = ref.substr(s1 + 1);
          const std::size_t s2 = rest.find('/');
          if (s2 != std::string_view::npos && s2 + 1 < rest.size()) {
            n = obj_index(rest.substr(s2 + 1), nn, name, ln, "normal");
          } else if (s2 != std::string_view::npos && s2 + 1 == rest.size()) {
            fail_line(ErrorCode::kParse, name, ln, "malformed face vertex '" + std::string(ref) + "'");
          }
        }
        if (v > max_v) max_v = v, max_v_line = ln;
        if (n > max_vn) max_vn = n, max_vn_line = ln;
        poly.push_back(static_cast<VertexIndex>(v));
        poly_n.push_back(n);
      }
      for (std::size_t j = 1; j + 1 < poly.size(); ++j) {
        mesh.triangles.push_back({poly[0], poly[j], poly[j + 1]});
        for (std::size_t c : {std::size_t{0}, j, j + 1}) {
          corner_normal.push_back(poly_n[c]);
          any_corner_normal |= poly_n[c] >= 0;
          all_corner_normals &= poly_n[c] >= 0;
        }
      }
    }
    // vt, l, p, g, o, s, usemtl, mtllib, ...: not geometry we keep.
    if (lines.offset() >= next_report) {
      report(progress, "read", static_cast<double>(lines.offset()) / static_cast<double>(bytes.size()));
      next_report += std::size_t{1} << 24;
    }
  }
  const auto nv = static_cast<std::int64_t>(pos.size() / 3);
  const auto nn = static_cast<std::int64_t>(vn.size() / 3);
  if (max_v >= nv) {
    fail_line(ErrorCode::kParse, name, max_v_line,
              "vertex index " + std::to_string(max_v + 1) + " out of range (the file has " + std::to_string(nv) + " vertices)");
  }
  if (max_vn >= nn) {
    fail_line(ErrorCode::kParse, name, max_vn_line,
              "normal index " + std::to_string(max_vn + 1) + " out of range (the file has " + std::to_string(nn) + " normals)");
  }
  mesh.vertices = to_matrix(pos);
  mesh.normals.resize(3, 0);
  // OBJ indexes normals separately; keep them as vertex normals only when the mapping is
  // one-to-one: by position when the counts agree and no face pairs a vertex with another
  // normal index (clouds with normals, tessera's own files), else by face reference when
  // every corner names a normal and every vertex gets exactly one normal vector.
  bool positional = nn == nv && nn > 0;  // vertex j ↔ normal j, as tessera writes OBJ
  for (std::size_t k = 0; k < corner_normal.size() && positional; ++k) {
    positional = corner_normal[k] < 0 || corner_normal[k] == mesh.triangles[k / 3][k % 3];
  }
  if (positional) {
    mesh.normals = to_matrix(vn);
  } else if (any_corner_normal && all_corner_normals) {
    std::vector<std::int64_t> normal_of(static_cast<std::size_t>(nv), -1);
    bool consistent = true;
    for (std::size_t t = 0; t < mesh.triangles.size() && consistent; ++t) {
      for (int c = 0; c < 3; ++c) {
        auto& slot = normal_of[mesh.triangles[t][static_cast<std::size_t>(c)]];
        const std::int64_t n = corner_normal[3 * t + static_cast<std::size_t>(c)];
        if (slot >= 0 && slot != n) {
          // Two different normal indices for one vertex: fine when they hold the same vector.
          consistent = std::equal(vn.begin() + 3 * slot, vn.begin() + 3 * slot + 3, vn.begin() + 3 * n);
        } else {
          slot = n;
        }
      }
    }
    const bool every_vertex = std::all_of(normal_of.begin(), normal_of.end(), [](std::int64_t n) { return n >= 0; });
    if (consistent && every_vertex) {
      mesh.normals.resize(3, nv);
      for (std::int64_t j = 0; j < nv; ++j) {
        for (int c = 0; c < 3; ++c) mesh.normals(c, j) = vn[static_cast<std::size_t>(3 * normal_of[static_cast<std::size_t>(j)] + c)];
      }
    }
  }
  return mesh;
}

void write_obj(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress) {
  std::string& buf = out.text();
  buf += "# written by tessera ";
  buf += version();
  buf += '\n';
  const double* v = g.vertices.data();
  for (std::size_t j = 0; j < g.size(); ++j) {
    buf += "v ";
    append_xyz_line(buf, v + 3 * j);
    buf += '\n';
    if ((j & 4095) == 4095) out.maybe_flush();
  }
  if (g.normals) {
    const double* n = g.normals->data();
    for (std::size_t j = 0; j < g.size(); ++j) {
      buf += "vn ";
      append_xyz_line(buf, n + 3 * j);
      buf += '\n';
      if ((j & 4095) == 4095) out.maybe_flush();
    }
  }
  report(progress, "write", 0.7);
  for (std::size_t f = 0; f < g.triangles.size(); ++f) {
    buf += 'f';
    for (VertexIndex i : g.triangles[f]) {
      buf += ' ';
      append_uint(buf, std::uint64_t{i} + 1);
      if (g.normals) {
        buf += "//";
        append_uint(buf, std::uint64_t{i} + 1);
      }
    }
    buf += '\n';
    if ((f & 4095) == 4095) out.maybe_flush();
  }
}

}  // namespace tessera::io_detail
