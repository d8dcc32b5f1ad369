// PLY (Turk 1994): ascii, binary_little_endian, binary_big_endian; reader and writers.
// The header is parsed line by line; a binary body is decoded straight from the mapped
// bytes with memcpy (no alignment assumptions), an ascii body as a token stream.

#include <algorithm>
#include <bit>
#include <limits>
#include <type_traits>

#include "io/io_detail.hpp"
#include "tessera/core/version.hpp"

namespace tessera::io_detail {

namespace {

enum class PlyType : std::uint8_t { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };
enum class PlyEncoding : std::uint8_t { kAscii, kBinaryLe, kBinaryBe };

std::size_t size_of(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 0;
}

bool is_integer(PlyType t) { return t != PlyType::kFloat32 && t != PlyType::kFloat64; }

bool parse_type(std::string_view s, PlyType& t) {
  if (s == "char" || s == "int8") t = PlyType::kInt8;
  else if (s == "uchar" || s == "uint8") t = PlyType::kUint8;
  else if (s == "short" || s == "int16") t = PlyType::kInt16;
  else if (s == "ushort" || s == "uint16") t = PlyType::kUint16;
  else if (s == "int" || s == "int32") t = PlyType::kInt32;
  else if (s == "uint" || s == "uint32") t = PlyType::kUint32;
  else if (s == "float" || s == "float32") t = PlyType::kFloat32;
  else if (s == "double" || s == "float64") t = PlyType::kFloat64;
  else return false;
  return true;
}

struct PlyProperty {
  std::string name;
  bool is_list = false;
  PlyType type = PlyType::kFloat32;        ///< the value (list: item) type
  PlyType count_type = PlyType::kUint8;    ///< list only
  std::size_t offset = 0;                  ///< byte offset inside a fixed-stride row
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
  std::size_t line = 0;
  bool fixed_stride() const {
    return std::none_of(properties.begin(), properties.end(), [](const PlyProperty& p) { return p.is_list; });
  }
  std::size_t stride() const {
    std::size_t s = 0;
    for (const auto& p : properties) s += size_of(p.type);
    return s;
  }
  int find(std::string_view prop) const {
    for (std::size_t i = 0; i < properties.size(); ++i) {
      if (properties[i].name == prop) return static_cast<int>(i);
    }
    return -1;
  }
};

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::kAscii;
  std::vector<PlyElement> elements;
  std::size_t body_offset = 0;      ///< first byte after "end_header\n"
  std::size_t body_first_line = 0;  ///< line number of the first body line (ascii)
};

PlyHeader parse_header(std::string_view bytes, const std::string& name) {
  PlyHeader h;
  LineCursor lines(bytes);
  std::string_view line;
  if (!lines.next(line) || strip_comment(line) != "ply") {
    fail_line(ErrorCode::kParse, name, 1, "malformed PLY header: the first line must be 'ply'");
  }
  bool have_format = false;
  for (;;) {
    if (!lines.next(line)) {
      fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed PLY header: no 'end_header' line");
    }
    const std::size_t ln = lines.line_number();
    Tokens tok(line);
    const std::string_view key = tok.next();
    if (key.empty() || key == "comment" || key == "obj_info") continue;
    if (key == "end_header") break;
    if (key == "format") {
      const std::string_view enc = tok.next();
      const std::string_view version = tok.next();
      if (enc == "ascii") h.encoding = PlyEncoding::kAscii;
      else if (enc == "binary_little_endian") h.encoding = PlyEncoding::kBinaryLe;
      else if (enc == "binary_big_endian") h.encoding = PlyEncoding::kBinaryBe;
      else fail_line(ErrorCode::kUnsupported, name, ln, "unsupported PLY format '" + std::string(enc) + "'");
      if (version != "1.0" && version != "1") {
        fail_line(ErrorCode::kUnsupported, name, ln, "unsupported PLY version '" + std::string(version) + "'");
      }
      have_format = true;
    } else if (key == "element") {
      PlyElement e;
      e.name = std::string(tok.next());
      const std::string_view count = tok.next();
      const auto [ptr, ec] = std::from_chars(count.data(), count.data() + count.size(), e.count);
      if (e.name.empty() || ec != std::errc() || ptr != count.data() + count.size() || !tok.done()) {
        fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: expected 'element <name> <count>'");
      }
      for (const auto& other : h.elements) {
        if (other.name == e.name) fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: element '" + e.name + "' declared twice");
      }
      e.line = ln;
      h.elements.push_back(std::move(e));
    } else if (key == "property") {
      if (h.elements.empty()) fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: property before any element");
      PlyProperty p;
      std::string_view type = tok.next();
      if (type == "list") {
        p.is_list = true;
        const std::string_view count_type = tok.next();
        if (!parse_type(count_type, p.count_type)) {
          fail_line(ErrorCode::kUnsupported, name, ln, "unsupported PLY property type '" + std::string(count_type) + "'");
        }
        if (!is_integer(p.count_type)) {
          fail_line(ErrorCode::kUnsupported, name, ln, "unsupported PLY list count type '" + std::string(count_type) + "' (must be an integer type)");
        }
        type = tok.next();
      }
      if (!parse_type(type, p.type)) {
        fail_line(ErrorCode::kUnsupported, name, ln, "unsupported PLY property type '" + std::string(type) + "'");
      }
      p.name = std::string(tok.next());
      if (p.name.empty() || !tok.done()) {
        fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: expected 'property <type> <name>'");
      }
      auto& e = h.elements.back();
      if (e.find(p.name) >= 0) {
        fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: property '" + p.name + "' declared twice");
      }
      e.properties.push_back(std::move(p));
    } else {
      fail_line(ErrorCode::kParse, name, ln, "malformed PLY header: unknown keyword '" + std::string(key) + "'");
    }
  }
  if (!have_format) fail_line(ErrorCode::kParse, name, lines.line_number(), "malformed PLY header: no 'format' line");
  h.body_offset = lines.offset();
  h.body_first_line = lines.line_number() + 1;
  for (auto& e : h.elements) {
    std::size_t off = 0;
    for (auto& p : e.properties) {
      p.offset = off;
      off += size_of(p.type);
    }
  }
  return h;
}

// ---- binary decoding ----

template <typename T>
T load(const char* p, bool swap) {
  if constexpr (sizeof(T) == 1) {
    (void)swap;
    T v;
    std::memcpy(&v, p, 1);
    return v;
  } else {
    using U = std::conditional_t<sizeof(T) == 2, std::uint16_t, std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>;
    U u;
    std::memcpy(&u, p, sizeof u);
    if (swap) {
      if constexpr (sizeof(T) == 2) u = __builtin_bswap16(u);
      else if constexpr (sizeof(T) == 4) u = __builtin_bswap32(u);
      else u = __builtin_bswap64(u);
    }
    return std::bit_cast<T>(u);
  }
}

double load_as_double(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::kInt8: return load<std::int8_t>(p, swap);
    case PlyType::kUint8: return load<std::uint8_t>(p, swap);
    case PlyType::kInt16: return load<std::int16_t>(p, swap);
    case PlyType::kUint16: return load<std::uint16_t>(p, swap);
    case PlyType::kInt32: return load<std::int32_t>(p, swap);
    case PlyType::kUint32: return load<std::uint32_t>(p, swap);
    case PlyType::kFloat32: return static_cast<double>(load<float>(p, swap));
    case PlyType::kFloat64: return load<double>(p, swap);
  }
  return 0.0;
}

/// Integer types only (callers check).
std::int64_t load_as_int(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::kInt8: return load<std::int8_t>(p, swap);
    case PlyType::kUint8: return load<std::uint8_t>(p, swap);
    case PlyType::kInt16: return load<std::int16_t>(p, swap);
    case PlyType::kUint16: return load<std::uint16_t>(p, swap);
    case PlyType::kInt32: return load<std::int32_t>(p, swap);
    case PlyType::kUint32: return load<std::uint32_t>(p, swap);
    default: return 0;
  }
}

/// out[row * out_stride + c] = value c of row, for `k` consecutive values of type T at
/// byte `offset` in each fixed-stride row. One tight loop per (type, byte order).
template <typename T, bool kSwap>
void decode_columns(const char* base, std::size_t stride, std::size_t offset, std::size_t k, std::size_t n,
                    double* out, std::size_t out_stride) {
  for (std::size_t row = 0; row < n; ++row) {
    const char* p = base + row * stride + offset;
    double* o = out + row * out_stride;
    for (std::size_t c = 0; c < k; ++c) o[c] = static_cast<double>(load<T>(p + c * sizeof(T), kSwap));
  }
}

template <bool kSwap>
void decode_columns_typed(PlyType t, const char* base, std::size_t stride, std::size_t offset, std::size_t k,
                          std::size_t n, double* out, std::size_t out_stride) {
  switch (t) {
    case PlyType::kInt8: return decode_columns<std::int8_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kUint8: return decode_columns<std::uint8_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kInt16: return decode_columns<std::int16_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kUint16: return decode_columns<std::uint16_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kInt32: return decode_columns<std::int32_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kUint32: return decode_columns<std::uint32_t, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kFloat32: return decode_columns<float, kSwap>(base, stride, offset, k, n, out, out_stride);
    case PlyType::kFloat64: return decode_columns<double, kSwap>(base, stride, offset, k, n, out, out_stride);
  }
}

/// Where each vertex property lands: positions/normals row, an attribute, or nowhere.
struct VertexTarget {
  int prop = -1;        ///< index into the element's properties
  double* out = nullptr;
  std::size_t out_stride = 1;
};

struct VertexLayout {
  int xyz[3] = {-1, -1, -1};
  int nxyz[3] = {-1, -1, -1};
  bool has_normals = false;
  std::vector<int> attribute_props;  ///< other scalar properties, in file order
};

VertexLayout vertex_layout(const PlyElement& e, const std::string& name) {
  VertexLayout l;
  static constexpr const char* kXyz[3] = {"x", "y", "z"};
  static constexpr const char* kNxyz[3] = {"nx", "ny", "nz"};
  for (int c = 0; c < 3; ++c) {
    l.xyz[c] = e.find(kXyz[c]);
    if (l.xyz[c] < 0) {
      fail_line(ErrorCode::kParse, name, e.line, std::string("malformed PLY header: element 'vertex' has no property '") + kXyz[c] + "'");
    }
    if (e.properties[static_cast<std::size_t>(l.xyz[c])].is_list) {
      fail_line(ErrorCode::kParse, name, e.line, std::string("malformed PLY header: vertex property '") + kXyz[c] + "' is a list");
    }
    l.nxyz[c] = e.find(kNxyz[c]);
  }
  l.has_normals = true;
  for (int c = 0; c < 3; ++c) {
    if (l.nxyz[c] < 0 || e.properties[static_cast<std::size_t>(l.nxyz[c])].is_list) l.has_normals = false;
  }
  if (!l.has_normals) std::fill(std::begin(l.nxyz), std::end(l.nxyz), -1);
  for (std::size_t i = 0; i < e.properties.size(); ++i) {
    const int ii = static_cast<int>(i);
    if (e.properties[i].is_list || std::count(std::begin(l.xyz), std::end(l.xyz), ii) ||
        std::count(std::begin(l.nxyz), std::end(l.nxyz), ii)) {
      continue;
    }
    l.attribute_props.push_back(ii);
  }
  return l;
}

/// Allocates the mesh's arrays for `n` vertices and returns, per property, where it goes.
std::vector<VertexTarget> vertex_targets(const PlyElement& e, const VertexLayout& l, TriangleMesh& mesh) {
  const auto n = static_cast<Eigen::Index>(e.count);
  mesh.vertices.resize(3, n);
  mesh.normals.resize(3, l.has_normals ? n : 0);
  advise_huge_pages(mesh.vertices.data(), static_cast<std::size_t>(mesh.vertices.size()) * sizeof(double));
  advise_huge_pages(mesh.normals.data(), static_cast<std::size_t>(mesh.normals.size()) * sizeof(double));
  std::vector<VertexTarget> targets(e.properties.size());
  for (int p : l.attribute_props) mesh.vertex_attributes[e.properties[static_cast<std::size_t>(p)].name];
  if (n == 0) return targets;  // nothing to decode; no pointer arithmetic on empty arrays
  for (int c = 0; c < 3; ++c) {
    targets[static_cast<std::size_t>(l.xyz[c])] = {l.xyz[c], mesh.vertices.data() + c, 3};
    if (l.has_normals) targets[static_cast<std::size_t>(l.nxyz[c])] = {l.nxyz[c], mesh.normals.data() + c, 3};
  }
  for (int p : l.attribute_props) {
    auto& values = mesh.vertex_attributes[e.properties[static_cast<std::size_t>(p)].name];
    values.resize(static_cast<std::size_t>(e.count));
    targets[static_cast<std::size_t>(p)] = {p, values.data(), 1};
  }
  return targets;
}

struct FaceLayout {
  int list = -1;  ///< the vertex_indices property
};

FaceLayout face_layout(const PlyElement& e, const std::string& name) {
  FaceLayout f;
  f.list = e.find("vertex_indices");
  if (f.list < 0) f.list = e.find("vertex_index");
  if (f.list < 0 || !e.properties[static_cast<std::size_t>(f.list)].is_list) {
    if (e.count == 0) return FaceLayout{};
    fail_line(ErrorCode::kUnsupported, name, e.line, "PLY element 'face' has no list property 'vertex_indices'");
  }
  if (!is_integer(e.properties[static_cast<std::size_t>(f.list)].type)) {
    fail_line(ErrorCode::kUnsupported, name, e.line, "PLY face indices must have an integer type");
  }
  return f;
}

/// Appends the fan (v0, vi, vi+1) of one polygon (a convex-polygon assumption, as every
/// PLY consumer makes; polygons of < 3 vertices contribute nothing).
inline void fan(const std::vector<VertexIndex>& poly, std::vector<Triangle>& out) {
  for (std::size_t i = 1; i + 1 < poly.size(); ++i) out.push_back({poly[0], poly[i], poly[i + 1]});
}

class BinaryBody {
 public:
  BinaryBody(std::string_view bytes, std::size_t pos, bool swap, const std::string& name)
      : bytes_(bytes), pos_(pos), swap_(swap), name_(name) {}

  void read(const PlyHeader& h, TriangleMesh& mesh, std::uint64_t num_vertices, const ProgressCallback& progress) {
    for (const PlyElement& e : h.elements) {
      if (e.name == "vertex") {
        read_vertices(e, mesh);
      } else if (e.name == "face") {
        read_faces(e, mesh, num_vertices);
      } else {
        skip(e);
      }
      report(progress, "read", static_cast<double>(pos_) / static_cast<double>(bytes_.size()));
    }
  }

 private:
  [[noreturn]] void truncated(std::size_t at, const PlyElement& e, std::uint64_t row) const {
    fail_offset(ErrorCode::kParse, name_, at,
                "truncated PLY body: element '" + e.name + "' row " + std::to_string(row) + " of " +
                    std::to_string(e.count) + " runs past the end of the file (" + std::to_string(bytes_.size()) +
                    " bytes)");
  }
  std::size_t left() const { return bytes_.size() - pos_; }

  /// Rows with lists are at least as long as with all lists empty: rejects absurd counts
  /// before anything is allocated for them.
  void require_min_rows(const PlyElement& e) const {
    std::size_t min_row = 0;
    for (const auto& p : e.properties) min_row += p.is_list ? size_of(p.count_type) : size_of(p.type);
    if (min_row > 0 && left() / min_row < e.count) {
      fail_offset(ErrorCode::kParse, name_, pos_,
                  "truncated PLY body: element '" + e.name + "' declares " + std::to_string(e.count) +
                      " rows of at least " + std::to_string(min_row) + " bytes but only " + std::to_string(left()) +
                      " bytes remain");
    }
  }

  /// Checks that `count` rows of `stride` bytes fit; reports the first row that does not.
  void require_rows(const PlyElement& e, std::size_t stride) const {
    if (stride == 0) return;
    const std::uint64_t fit = left() / stride;
    if (fit < e.count) truncated(pos_ + static_cast<std::size_t>(fit) * stride, e, fit);
  }

  void read_vertices(const PlyElement& e, TriangleMesh& mesh) {
    const VertexLayout layout = vertex_layout(e, name_);
    if (e.fixed_stride()) {
      const std::size_t stride = e.stride();
      require_rows(e, stride);
      const std::vector<VertexTarget> targets = vertex_targets(e, layout, mesh);
      const char* base = bytes_.data() + pos_;
      const auto n = static_cast<std::size_t>(e.count);
      for (std::size_t i = 0; i < targets.size();) {
        // Group consecutive same-type properties that land in consecutive slots (x,y,z).
        const auto& p = e.properties[i];
        std::size_t k = 1;
        while (targets[i].out && targets[i].out_stride == 3 && i + k < targets.size() && k < 3 &&
               targets[i + k].out == targets[i].out + k && e.properties[i + k].type == p.type) {
          ++k;
        }
        if (targets[i].out) {
          if (swap_) decode_columns_typed<true>(p.type, base, stride, p.offset, k, n, targets[i].out, targets[i].out_stride);
          else decode_columns_typed<false>(p.type, base, stride, p.offset, k, n, targets[i].out, targets[i].out_stride);
        }
        i += k;
      }
      check_finite(e, layout, mesh, [&](std::size_t row, int prop) {
        return pos_ + row * stride + e.properties[static_cast<std::size_t>(prop)].offset;
      });
      pos_ += n * stride;
      return;
    }
    // Rows with list properties: walk them one by one.
    require_min_rows(e);
    const std::vector<VertexTarget> targets = vertex_targets(e, layout, mesh);
    std::vector<std::size_t> row_offsets(static_cast<std::size_t>(e.count));
    for (std::uint64_t row = 0; row < e.count; ++row) {
      row_offsets[row] = pos_;
      for (std::size_t i = 0; i < e.properties.size(); ++i) {
        const PlyProperty& p = e.properties[i];
        if (p.is_list) {
          skip_list(e, p, row);
          continue;
        }
        if (left() < size_of(p.type)) truncated(pos_, e, row);
        if (targets[i].out) targets[i].out[row * targets[i].out_stride] = load_as_double(bytes_.data() + pos_, p.type, swap_);
        pos_ += size_of(p.type);
      }
    }
    check_finite(e, layout, mesh, [&](std::size_t row, int prop) {
      std::size_t off = row_offsets[row];
      // Re-walk the row up to the property to name its exact byte.
      for (int i = 0; i < prop; ++i) {
        const PlyProperty& p = e.properties[static_cast<std::size_t>(i)];
        if (p.is_list) {
          const auto count = static_cast<std::size_t>(load_as_int(bytes_.data() + off, p.count_type, swap_));
          off += size_of(p.count_type) + count * size_of(p.type);
        } else {
          off += size_of(p.type);
        }
      }
      return off;
    });
  }

  template <typename Where>
  void check_finite(const PlyElement& e, const VertexLayout& l, const TriangleMesh& mesh, Where where) const {
    const auto n = static_cast<Eigen::Index>(e.count);
    for (Eigen::Index j = 0; j < n; ++j) {
      for (int c = 0; c < 3; ++c) {
        const bool bad_pos = !std::isfinite(mesh.vertices(c, j));
        if (bad_pos || (l.has_normals && !std::isfinite(mesh.normals(c, j)))) {
          const int prop = bad_pos ? l.xyz[c] : l.nxyz[c];
          fail_offset(ErrorCode::kParse, name_, where(static_cast<std::size_t>(j), prop),
                      "vertex " + std::to_string(j) + " has a NaN or infinite " +
                          e.properties[static_cast<std::size_t>(prop)].name);
        }
      }
    }
  }

  /// Reads a list's count at pos_ and checks the items fit; returns the count.
  std::uint64_t list_count(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    if (left() < size_of(p.count_type)) truncated(pos_, e, row);
    const std::int64_t count = load_as_int(bytes_.data() + pos_, p.count_type, swap_);
    if (count < 0) {
      fail_offset(ErrorCode::kParse, name_, pos_,
                  "negative list length " + std::to_string(count) + " in element '" + e.name + "' row " + std::to_string(row));
    }
    pos_ += size_of(p.count_type);
    if (static_cast<std::uint64_t>(count) > left() / size_of(p.type)) truncated(pos_, e, row);
    return static_cast<std::uint64_t>(count);
  }

  void skip_list(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    const std::uint64_t count = list_count(e, p, row);
    pos_ += static_cast<std::size_t>(count) * size_of(p.type);
  }

  void read_faces(const PlyElement& e, TriangleMesh& mesh, std::uint64_t num_vertices) {
    const FaceLayout layout = face_layout(e, name_);
    if (layout.list < 0) return skip(e);
    // Every row holds at least its list count, so this bounds the reservation.
    const PlyProperty& lp = e.properties[static_cast<std::size_t>(layout.list)];
    require_min_rows(e);
    mesh.triangles.reserve(mesh.triangles.size() + static_cast<std::size_t>(e.count));
    std::vector<VertexIndex> poly;
    const std::size_t isize = size_of(lp.type);
    for (std::uint64_t row = 0; row < e.count; ++row) {
      for (std::size_t i = 0; i < e.properties.size(); ++i) {
        const PlyProperty& p = e.properties[i];
        if (static_cast<int>(i) != layout.list) {
          if (p.is_list) {
            skip_list(e, p, row);
          } else {
            if (left() < size_of(p.type)) truncated(pos_, e, row);
            pos_ += size_of(p.type);
          }
          continue;
        }
        const std::uint64_t count = list_count(e, p, row);
        poly.resize(static_cast<std::size_t>(count));
        for (std::size_t k = 0; k < poly.size(); ++k, pos_ += isize) {
          const std::int64_t v = load_as_int(bytes_.data() + pos_, p.type, swap_);
          if (v < 0 || static_cast<std::uint64_t>(v) >= num_vertices) {
            fail_offset(ErrorCode::kParse, name_, pos_,
                        "face " + std::to_string(row) + " references vertex " + std::to_string(v) + " (the file has " +
                            std::to_string(num_vertices) + " vertices)");
          }
          poly[k] = static_cast<VertexIndex>(v);
        }
        fan(poly, mesh.triangles);
      }
    }
  }

  void skip(const PlyElement& e) {
    if (e.fixed_stride()) {
      require_rows(e, e.stride());
      pos_ += static_cast<std::size_t>(e.count) * e.stride();
      return;
    }
    require_min_rows(e);
    for (std::uint64_t row = 0; row < e.count; ++row) {
      for (const PlyProperty& p : e.properties) {
        if (p.is_list) {
          skip_list(e, p, row);
        } else {
          if (left() < size_of(p.type)) truncated(pos_, e, row);
          pos_ += size_of(p.type);
        }
      }
    }
  }

  std::string_view bytes_;
  std::size_t pos_;
  bool swap_;
  const std::string& name_;
};

// ---- ascii decoding: a whitespace-separated token stream that tracks line numbers ----

class AsciiBody {
 public:
  AsciiBody(std::string_view bytes, std::size_t pos, std::size_t first_line, const std::string& name)
      : p_(bytes.data() + pos), end_(bytes.data() + bytes.size()), line_(first_line), name_(name), size_(bytes.size()) {}

  void read(const PlyHeader& h, TriangleMesh& mesh, std::uint64_t num_vertices, const ProgressCallback& progress) {
    for (const PlyElement& e : h.elements) {
      // Each row holds ≥ 1 token of ≥ 1 byte per property: bounds the allocations below.
      if (!e.properties.empty() && e.count > static_cast<std::uint64_t>(end_ - p_) / e.properties.size() + 1) {
        fail_line(ErrorCode::kParse, name_, line_,
                  "truncated PLY body: element '" + e.name + "' declares " + std::to_string(e.count) +
                      " rows but the file is too short to hold them");
      }
      if (e.name == "vertex") {
        read_vertices(e, mesh);
      } else if (e.name == "face") {
        read_faces(e, mesh, num_vertices);
      } else {
        for (std::uint64_t row = 0; row < e.count; ++row) {
          for (const PlyProperty& p : e.properties) skip_property(e, p, row);
        }
      }
      report(progress, "read", 1.0 - static_cast<double>(end_ - p_) / static_cast<double>(size_));
    }
  }

 private:
  std::string_view token(const PlyElement& e, std::uint64_t row) {
    const std::size_t line_before = line_;
    while (p_ < end_ && (is_space(*p_) || *p_ == '\n')) {
      if (*p_ == '\n') ++line_;
      ++p_;
    }
    if (p_ == end_) {
      // Name the line of the last value read, not the empty one after it.
      fail_line(ErrorCode::kParse, name_, line_before,
                "truncated PLY body: element '" + e.name + "' row " + std::to_string(row) + " of " +
                    std::to_string(e.count) + " is incomplete at the end of the file");
    }
    const char* b = p_;
    while (p_ < end_ && !is_space(*p_) && *p_ != '\n') ++p_;
    return std::string_view(b, static_cast<std::size_t>(p_ - b));
  }

  double number(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    const std::string_view t = token(e, row);
    double v = 0.0;
    if (!parse_double(t, v)) {
      fail_line(ErrorCode::kParse, name_, line_,
                "expected a number for property '" + p.name + "' of element '" + e.name + "', found '" + std::string(t) + "'");
    }
    return v;
  }

  std::int64_t integer(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    const std::string_view t = token(e, row);
    std::int64_t v = 0;
    if (!parse_int(t, v)) {
      fail_line(ErrorCode::kParse, name_, line_,
                "expected an integer in property '" + p.name + "' of element '" + e.name + "', found '" + std::string(t) + "'");
    }
    return v;
  }

  std::uint64_t list_count(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    const std::int64_t count = integer(e, p, row);
    if (count < 0) fail_line(ErrorCode::kParse, name_, line_, "negative list length in property '" + p.name + "'");
    return static_cast<std::uint64_t>(count);
  }

  void skip_property(const PlyElement& e, const PlyProperty& p, std::uint64_t row) {
    if (!p.is_list) {
      token(e, row);
      return;
    }
    const std::uint64_t count = list_count(e, p, row);
    for (std::uint64_t k = 0; k < count; ++k) token(e, row);
  }

  void read_vertices(const PlyElement& e, TriangleMesh& mesh) {
    const VertexLayout layout = vertex_layout(e, name_);
    const std::vector<VertexTarget> targets = vertex_targets(e, layout, mesh);
    std::vector<bool> checked(e.properties.size(), false);
    for (int c = 0; c < 3; ++c) {
      checked[static_cast<std::size_t>(layout.xyz[c])] = true;
      if (layout.has_normals) checked[static_cast<std::size_t>(layout.nxyz[c])] = true;
    }
    for (std::uint64_t row = 0; row < e.count; ++row) {
      for (std::size_t i = 0; i < e.properties.size(); ++i) {
        const PlyProperty& p = e.properties[i];
        if (p.is_list || !targets[i].out) {
          skip_property(e, p, row);
          continue;
        }
        const double v = number(e, p, row);
        if (checked[i] && !std::isfinite(v)) {
          fail_line(ErrorCode::kParse, name_, line_, "vertex " + std::to_string(row) + " has a NaN or infinite " + p.name);
        }
        targets[i].out[row * targets[i].out_stride] = v;
      }
    }
  }

  void read_faces(const PlyElement& e, TriangleMesh& mesh, std::uint64_t num_vertices) {
    const FaceLayout layout = face_layout(e, name_);
    std::vector<VertexIndex> poly;
    mesh.triangles.reserve(mesh.triangles.size() + static_cast<std::size_t>(e.count));
    for (std::uint64_t row = 0; row < e.count; ++row) {
      for (std::size_t i = 0; i < e.properties.size(); ++i) {
        const PlyProperty& p = e.properties[i];
        if (static_cast<int>(i) != layout.list) {
          skip_property(e, p, row);
          continue;
        }
        const std::uint64_t count = list_count(e, p, row);
        poly.clear();
        for (std::uint64_t k = 0; k < count; ++k) {
          const std::int64_t v = integer(e, p, row);
          if (v < 0 || static_cast<std::uint64_t>(v) >= num_vertices) {
            fail_line(ErrorCode::kParse, name_, line_,
                      "face " + std::to_string(row) + " references vertex " + std::to_string(v) + " (the file has " +
                          std::to_string(num_vertices) + " vertices)");
          }
          poly.push_back(static_cast<VertexIndex>(v));
        }
        fan(poly, mesh.triangles);
      }
    }
  }

  const char* p_;
  const char* end_;
  std::size_t line_;
  const std::string& name_;
  std::size_t size_;
};

// ---- writing ----

void append_header(std::string& out, const GeometryView& g, bool binary) {
  out += "ply\nformat ";
  out += binary ? "binary_little_endian 1.0\n" : "ascii 1.0\n";
  out += "comment written by tessera ";
  out += version();
  out += "\nelement vertex ";
  append_uint(out, g.size());
  out += "\nproperty double x\nproperty double y\nproperty double z\n";
  if (g.normals) out += "property double nx\nproperty double ny\nproperty double nz\n";
  for (const auto& [attr, values] : g.attributes) out += "property double " + attr + "\n";
  if (!g.triangles.empty()) {
    out += "element face ";
    append_uint(out, g.triangles.size());
    // "int" is what most readers expect; "uint" only when indices need the 32nd bit.
    out += g.size() > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max())
               ? "\nproperty list uchar uint vertex_indices\n"
               : "\nproperty list uchar int vertex_indices\n";
  }
  out += "end_header\n";
}

}  // namespace

TriangleMesh read_ply(std::string_view bytes, const std::string& name, const ProgressCallback& progress) {
  const PlyHeader h = parse_header(bytes, name);
  const PlyElement* vertex = nullptr;
  for (const auto& e : h.elements) {
    if (e.name == "vertex") vertex = &e;
  }
  if (!vertex) fail_line(ErrorCode::kParse, name, h.body_first_line - 1, "malformed PLY header: no element 'vertex'");
  if (vertex->count > std::numeric_limits<VertexIndex>::max()) {
    fail_line(ErrorCode::kUnsupported, name, vertex->line, "more than 2^32 - 1 vertices");
  }
  TriangleMesh mesh;
  if (h.encoding == PlyEncoding::kAscii) {
    AsciiBody(bytes, h.body_offset, h.body_first_line, name).read(h, mesh, vertex->count, progress);
  } else {
    const bool file_le = h.encoding == PlyEncoding::kBinaryLe;
    const bool swap = file_le != (std::endian::native == std::endian::little);
    BinaryBody(bytes, h.body_offset, swap, name).read(h, mesh, vertex->count, progress);
  }
  return mesh;
}

void write_ply(const GeometryView& g, bool binary, OutputBuffer& out, const ProgressCallback& progress) {
  static_assert(std::endian::native == std::endian::little, "the binary PLY writer assumes a little-endian host");
  std::string& buf = out.text();
  append_header(buf, g, binary);
  const std::size_t n = g.size();
  std::vector<const double*> attrs;
  for (const auto& [attr, values] : g.attributes) attrs.push_back(values.data());
  const double* v = g.vertices.data();
  const double* nrm = g.normals ? g.normals->data() : nullptr;
  const std::size_t per_row = 3 + (nrm ? 3 : 0) + attrs.size();
  constexpr std::size_t kBlock = 8192;
  if (binary && !nrm && attrs.empty()) {
    // Rows are exactly the matrix's column-major x,y,z doubles: write them in place.
    static_assert(sizeof(double) == 8);
    out.write_direct(v, n * 3 * sizeof(double));
    report(progress, "write", 0.9);
  }
  for (std::size_t start = binary && !nrm && attrs.empty() ? n : 0; start < n; start += kBlock) {
    const std::size_t stop = std::min(n, start + kBlock);
    if (binary) {
      // Rows are copied straight into the output buffer: one resize per block.
      std::size_t at = buf.size();
      buf.resize(at + (stop - start) * per_row * sizeof(double));
      char* o = buf.data() + at;
      for (std::size_t j = start; j < stop; ++j) {
        std::memcpy(o, v + 3 * j, 3 * sizeof(double));
        o += 3 * sizeof(double);
        if (nrm) {
          std::memcpy(o, nrm + 3 * j, 3 * sizeof(double));
          o += 3 * sizeof(double);
        }
        for (const double* a : attrs) {
          std::memcpy(o, a + j, sizeof(double));
          o += sizeof(double);
        }
      }
    } else {
      for (std::size_t j = start; j < stop; ++j) {
        for (int c = 0; c < 3; ++c) {
          if (c) buf += ' ';
          append_double(buf, v[3 * j + static_cast<std::size_t>(c)]);
        }
        if (nrm) {
          for (int c = 0; c < 3; ++c) {
            buf += ' ';
            append_double(buf, nrm[3 * j + static_cast<std::size_t>(c)]);
          }
        }
        for (const double* a : attrs) {
          buf += ' ';
          append_double(buf, a[j]);
        }
        buf += '\n';
      }
    }
    out.maybe_flush();
    report(progress, "write", 0.9 * static_cast<double>(stop) / static_cast<double>(n));
  }
  for (std::size_t f = 0; f < g.triangles.size(); ++f) {
    const Triangle& t = g.triangles[f];
    if (binary) {
      char rec[13];
      rec[0] = 3;
      std::memcpy(rec + 1, t.data(), 12);
      out.append(rec, sizeof rec);
    } else {
      buf += "3 ";
      append_uint(buf, t[0]);
      buf += ' ';
      append_uint(buf, t[1]);
      buf += ' ';
      append_uint(buf, t[2]);
      buf += '\n';
    }
    if ((f & 4095) == 0) out.maybe_flush();
  }
}

}  // namespace tessera::io_detail
