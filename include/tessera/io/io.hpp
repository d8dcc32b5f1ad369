#pragma once
// Reading and writing point clouds and meshes: PLY (ascii, binary LE/BE), OBJ, OFF,
// XYZ/PTS. Every reader reports bad input as tessera::Error naming the file and the line
// (text) or byte offset (binary). Every writer writes to a temporary file in the same
// folder and renames it over the target only on success, so a failure never leaves a
// half-written or clobbered output.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include "tessera/core/point_cloud.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera {

enum class FileFormat : std::uint8_t {
  kAuto,       ///< from the file extension (write) or the contents + extension (read)
  kPlyBinary,  ///< binary little-endian PLY (the default for .ply output)
  kPlyAscii,
  kObj,
  kOff,
  kXyz,        ///< x y z [nx ny nz] per line; .xyz, .pts, .txt
};

/// "ply", "ply-ascii", "obj", "off", "xyz" → format; nullopt otherwise.
std::optional<FileFormat> parse_file_format(std::string_view name);
/// Format implied by the extension of `path`; throws Error(kInvalidArgument) if unknown.
FileFormat format_from_extension(const std::filesystem::path& path);

struct ReadOptions {
  ProgressCallback progress;  ///< stage "read"
};

struct WriteOptions {
  FileFormat format = FileFormat::kAuto;  ///< kAuto: from the extension (.ply → binary)
  ProgressCallback progress;              ///< stage "write"
};

/// Reads vertices (+ normals, + scalar vertex properties as attributes) and faces
/// (polygons fan-triangulated) of any supported file. `faces` may come back empty.
TriangleMesh read_geometry(const std::filesystem::path& path, const ReadOptions& options = {});

/// Same, from bytes in memory; `name` is used in error messages (fuzzers, tests).
TriangleMesh read_geometry_from_memory(std::string_view bytes, FileFormat format, const std::string& name);

/// A point cloud: throws Error(kInvalidArgument) when the file holds faces (a mesh).
PointCloud read_point_cloud(const std::filesystem::path& path, const ReadOptions& options = {});

/// A mesh: throws Error(kInvalidArgument) when the file holds no faces (a point cloud).
TriangleMesh read_mesh(const std::filesystem::path& path, const ReadOptions& options = {});

/// Writers. Attributes become extra PLY vertex properties (other formats drop them).
void write_point_cloud(const PointCloud& cloud, const std::filesystem::path& path, const WriteOptions& options = {});
void write_mesh(const TriangleMesh& mesh, const std::filesystem::path& path, const WriteOptions& options = {});

/// The cloud formed by a mesh's vertices, normals and vertex attributes.
PointCloud to_point_cloud(const TriangleMesh& mesh);

}  // namespace tessera
