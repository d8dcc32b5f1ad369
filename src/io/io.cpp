// Format dispatch, whole-file mapping for reads and temp-file-then-rename for writes.

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <functional>

#include "io/io_detail.hpp"
#include "tessera/io/io.hpp"

namespace tessera {

namespace fs = std::filesystem;
using namespace io_detail;

namespace io_detail {

void fail(ErrorCode code, const std::string& file, const std::string& message) {
  throw Error(code, file + ": " + message);
}

void fail_line(ErrorCode code, const std::string& file, std::size_t line, const std::string& message) {
  throw Error(code, file + ":" + std::to_string(line) + ": " + message);
}

void fail_offset(ErrorCode code, const std::string& file, std::size_t offset, const std::string& message) {
  throw Error(code, file + ": byte " + std::to_string(offset) + ": " + message);
}

namespace {

void write_all(int fd, const char* p, std::size_t left, const std::string& name) {
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail(ErrorCode::kIo, name, std::string("write failed: ") + std::strerror(errno));
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
}

}  // namespace

void OutputBuffer::flush() {
  write_all(fd_, buf_.data(), buf_.size(), name_);
  buf_.clear();
}

void OutputBuffer::write_direct(const void* data, std::size_t size) {
  flush();
  write_all(fd_, static_cast<const char*>(data), size, name_);
}

void advise_huge_pages(void* data, std::size_t bytes) {
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  if (bytes < 4 * kHuge) return;
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(kHuge - 1);
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

}  // namespace io_detail

namespace {

std::string lower_extension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

bool starts_with_ply_magic(std::string_view bytes) {
  return bytes.size() >= 4 && bytes.substr(0, 3) == "ply" && (bytes[3] == '\n' || bytes[3] == '\r');
}

bool starts_with_off_keyword(std::string_view bytes) {
  std::size_t i = 0;
  while (i < bytes.size() && (bytes[i] == 'S' || bytes[i] == 'T' || bytes[i] == 'C' || bytes[i] == 'N')) ++i;
  return bytes.substr(i, 3) == "OFF";
}

FileFormat detect_read_format(std::string_view bytes, const std::string& name) {
  if (starts_with_ply_magic(bytes)) return FileFormat::kPlyBinary;
  const std::string ext = lower_extension(fs::path(name));
  if (ext == ".ply") return FileFormat::kPlyBinary;
  if (ext == ".obj") return FileFormat::kObj;
  if (ext == ".off") return FileFormat::kOff;
  if (ext == ".xyz" || ext == ".pts" || ext == ".txt") return FileFormat::kXyz;
  if (starts_with_off_keyword(bytes)) return FileFormat::kOff;
  fail(ErrorCode::kUnsupported, name,
       "cannot tell the file format (extension '" + ext + "'; expected .ply, .obj, .off, .xyz, .pts or .txt)");
}

TriangleMesh parse(std::string_view bytes, FileFormat format, const std::string& name,
                   const ProgressCallback& progress) {
  if (bytes.empty()) fail(ErrorCode::kParse, name, "empty file");
  if (format == FileFormat::kAuto) format = detect_read_format(bytes, name);
  switch (format) {
    case FileFormat::kPlyAscii:
    case FileFormat::kPlyBinary: return read_ply(bytes, name, progress);
    case FileFormat::kObj: return read_obj(bytes, name, progress);
    case FileFormat::kOff: return read_off(bytes, name, progress);
    case FileFormat::kXyz: return read_xyz(bytes, name, progress);
    case FileFormat::kAuto: break;
  }
  fail(ErrorCode::kInternal, name, "no reader for the format");
}

/// A read-only view of a whole file: mmap for regular files (one copy-free pass over the
/// page cache), a plain read loop for anything else (pipes, /dev/stdin).
class FileBytes {
 public:
  explicit FileBytes(const fs::path& path) : name_(path.string()) {
    fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) fail(ErrorCode::kIo, name_, std::string("cannot open: ") + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd_, &st) != 0) fail_errno("cannot stat");
    if (S_ISDIR(st.st_mode)) fail_close(ErrorCode::kIo, "is a directory, not a file");
    if (S_ISREG(st.st_mode)) {
      size_ = static_cast<std::size_t>(st.st_size);
      if (size_ == 0) return;
      void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd_, 0);
      if (p == MAP_FAILED) fail_errno("cannot map");
      map_ = p;
      return;
    }
    char chunk[1 << 16];
    for (;;) {
      const ssize_t n = ::read(fd_, chunk, sizeof chunk);
      if (n < 0) {
        if (errno == EINTR) continue;
        fail_errno("read failed");
      }
      if (n == 0) break;
      copy_.append(chunk, static_cast<std::size_t>(n));
    }
    size_ = copy_.size();
  }
  ~FileBytes() {
    if (map_) ::munmap(map_, size_);
    if (fd_ >= 0) ::close(fd_);
  }
  FileBytes(const FileBytes&) = delete;
  FileBytes& operator=(const FileBytes&) = delete;

  std::string_view bytes() const {
    return map_ ? std::string_view(static_cast<const char*>(map_), size_) : std::string_view(copy_);
  }
  const std::string& name() const { return name_; }

 private:
  [[noreturn]] void fail_errno(const char* what) { fail_close(ErrorCode::kIo, std::string(what) + ": " + std::strerror(errno)); }
  [[noreturn]] void fail_close(ErrorCode code, const std::string& message) {
    ::close(fd_);
    fd_ = -1;
    fail(code, name_, message);
  }
  std::string name_;
  int fd_ = -1;
  void* map_ = nullptr;
  std::size_t size_ = 0;
  std::string copy_;
};

FileFormat resolve_write_format(const fs::path& path, FileFormat format) {
  return format == FileFormat::kAuto ? format_from_extension(path) : format;
}

/// Writes through `body` into a fresh temp file beside `path`, then renames it over
/// `path`. Any failure removes the temp file and leaves an existing `path` untouched.
void write_atomically(const fs::path& path, const std::function<void(OutputBuffer&)>& body) {
  static std::atomic<unsigned> counter{0};
  const std::string name = path.string();
  if (path.filename().empty()) fail(ErrorCode::kIo, name, "not a file name");
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  fs::path temp;
  int fd = -1;
  for (int attempt = 0; attempt < 64 && fd < 0; ++attempt) {
    std::string leaf(".");  // hidden, and never matching the target's own extension
    leaf += path.filename().string();
    leaf += '.';
    leaf += std::to_string(::getpid());
    leaf += '.';
    leaf += std::to_string(counter++);
    leaf += ".tmp";
    temp = dir / leaf;
    fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0 && errno != EEXIST) break;
  }
  if (fd < 0) fail(ErrorCode::kIo, name, std::string("cannot create a temporary file beside it: ") + std::strerror(errno));
  try {
    OutputBuffer out(fd, name);
    body(out);
    out.flush();
    const int rc = ::close(fd);
    fd = -1;
    if (rc != 0) fail(ErrorCode::kIo, name, std::string("write failed: ") + std::strerror(errno));
    if (::rename(temp.c_str(), path.c_str()) != 0) {
      fail(ErrorCode::kIo, name, std::string("cannot replace the file: ") + std::strerror(errno));
    }
  } catch (...) {
    if (fd >= 0) ::close(fd);
    ::unlink(temp.c_str());
    throw;
  }
}

void write_any(const GeometryView& mesh, const fs::path& path, const WriteOptions& options) {
  const FileFormat format = resolve_write_format(path, options.format);
  // Attribute names become PLY property names: one token each, not clashing with ours.
  if (format == FileFormat::kPlyAscii || format == FileFormat::kPlyBinary) {
    for (const auto& [attr, values] : mesh.attributes) {
      const bool bad_char = std::any_of(attr.begin(), attr.end(), [](unsigned char c) { return c <= ' ' || c >= 127; });
      if (attr.empty() || bad_char || attr == "x" || attr == "y" || attr == "z" ||
          (mesh.normals && (attr == "nx" || attr == "ny" || attr == "nz"))) {
        fail(ErrorCode::kInvalidArgument, path.string(),
             "attribute name '" + attr + "' cannot be a PLY property name (empty, whitespace or taken)");
      }
    }
  }
  report(options.progress, "write", 0.0);
  write_atomically(path, [&](OutputBuffer& out) {
    switch (format) {
      case FileFormat::kPlyBinary: write_ply(mesh, true, out, options.progress); break;
      case FileFormat::kPlyAscii: write_ply(mesh, false, out, options.progress); break;
      case FileFormat::kObj: write_obj(mesh, out, options.progress); break;
      case FileFormat::kOff: write_off(mesh, out, options.progress); break;
      case FileFormat::kXyz: write_xyz(mesh, out, options.progress); break;
      case FileFormat::kAuto: fail(ErrorCode::kInternal, path.string(), "unresolved output format");
    }
  });
  report(options.progress, "write", 1.0);
}

}  // namespace

std::optional<FileFormat> parse_file_format(std::string_view name) {
  if (name == "ply") return FileFormat::kPlyBinary;
  if (name == "ply-ascii") return FileFormat::kPlyAscii;
  if (name == "obj") return FileFormat::kObj;
  if (name == "off") return FileFormat::kOff;
  if (name == "xyz") return FileFormat::kXyz;
  return std::nullopt;
}

const char* to_string(FileFormat format) noexcept {
  switch (format) {
    case FileFormat::kAuto: return "auto";
    case FileFormat::kPlyBinary: return "ply";
    case FileFormat::kPlyAscii: return "ply-ascii";
    case FileFormat::kObj: return "obj";
    case FileFormat::kOff: return "off";
    case FileFormat::kXyz: return "xyz";
  }
  return "unknown";
}

FileFormat format_from_extension(const fs::path& path) {
  const std::string ext = lower_extension(path);
  if (ext == ".ply") return FileFormat::kPlyBinary;
  if (ext == ".obj") return FileFormat::kObj;
  if (ext == ".off") return FileFormat::kOff;
  if (ext == ".xyz" || ext == ".pts" || ext == ".txt") return FileFormat::kXyz;
  throw Error(ErrorCode::kInvalidArgument, path.string() + ": unknown file extension '" + ext +
                                               "' (use .ply, .obj, .off, .xyz, .pts or .txt, or give a format)");
}

TriangleMesh read_geometry(const fs::path& path, const ReadOptions& options) {
  report(options.progress, "read", 0.0);
  FileBytes file(path);
  TriangleMesh mesh = parse(file.bytes(), options.format, file.name(), options.progress);
  report(options.progress, "read", 1.0);
  return mesh;
}

TriangleMesh read_geometry_from_memory(std::string_view bytes, FileFormat format, const std::string& name) {
  return parse(bytes, format, name, {});
}

PointCloud to_point_cloud(const TriangleMesh& mesh) {
  PointCloud cloud;
  cloud.positions = mesh.vertices;
  cloud.normals = mesh.has_normals() ? mesh.normals : Eigen::Matrix3Xd(3, 0);
  cloud.attributes = mesh.vertex_attributes;
  return cloud;
}

PointCloud read_point_cloud(const fs::path& path, const ReadOptions& options) {
  TriangleMesh mesh = read_geometry(path, options);
  if (!mesh.triangles.empty()) {
    fail(ErrorCode::kInvalidArgument, path.string(),
         "holds a mesh (" + std::to_string(mesh.triangles.size()) + " triangles) where a point cloud is required");
  }
  PointCloud cloud;
  cloud.positions = std::move(mesh.vertices);
  cloud.normals = std::move(mesh.normals);
  cloud.attributes = std::move(mesh.vertex_attributes);
  return cloud;
}

TriangleMesh read_mesh(const fs::path& path, const ReadOptions& options) {
  TriangleMesh mesh = read_geometry(path, options);
  if (mesh.triangles.empty()) {
    fail(ErrorCode::kInvalidArgument, path.string(),
         "holds a point cloud (" + std::to_string(mesh.num_vertices()) + " points, no faces) where a mesh is required");
  }
  return mesh;
}

void write_point_cloud(const PointCloud& cloud, const fs::path& path, const WriteOptions& options) {
  validate(cloud, "write_point_cloud");
  static const std::vector<Triangle> kNoTriangles;
  write_any(GeometryView{cloud.positions, cloud.has_normals() ? &cloud.normals : nullptr, cloud.attributes, kNoTriangles},
            path, options);
}

void write_mesh(const TriangleMesh& mesh, const fs::path& path, const WriteOptions& options) {
  validate(mesh, "write_mesh");
  write_any(GeometryView{mesh.vertices, mesh.has_normals() ? &mesh.normals : nullptr, mesh.vertex_attributes,
                         mesh.triangles},
            path, options);
}

}  // namespace tessera
