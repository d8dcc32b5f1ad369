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
/// The inverse of parse_file_format ("auto" for kAuto).
const char* to_string(FileFormat format) noexcept;
/// Format implied by the extension of `path`; throws Error(kInvalidArgument) if unknown.
FileFormat format_from_extension(const std::filesystem::path& path);

struct ReadOptions {
  /// kAuto: PLY when the bytes start with "ply", else from the extension (.ply, .obj,
  /// .off, .xyz/.pts/.txt), else OFF when the bytes start with an OFF keyword.
  /// kPlyAscii and kPlyBinary both mean "PLY" (the header says which).
  FileFormat format = FileFormat::kAuto;
  ProgressCallback progress = {};  ///< stage "read" (the "= {}" keeps designated initializers warning-free)
};

struct WriteOptions {
  FileFormat format = FileFormat::kAuto;  ///< kAuto: from the extension (.ply → binary)
  ProgressCallback progress = {};         ///< stage "write"
};

/// Reads vertices (+ normals, + scalar vertex properties as attributes) and faces
/// (polygons fan-triangulated) of any supported file. `triangles` may come back empty.
/// Throws Error: kIo (missing/unreadable path), kParse (empty file, malformed header,
/// truncated body, out-of-range index, NaN/Inf coordinate; the message names the file and
/// the line or byte offset), kUnsupported (unknown format, unsupported property type).
///
/// Format details. PLY: ascii / binary_little_endian / binary_big_endian; any scalar
/// type (char..double, int8..float64); x,y,z required; nx,ny,nz → normals when all three
/// are present; every other scalar vertex property → an attribute of that name; list
/// properties and other elements skipped; faces from the list `vertex_indices` (or
/// `vertex_index`) of element `face`, any integer types, polygons fan-triangulated,
/// polygons of < 3 vertices dropped. XYZ: "x y z" or "x y z nx ny nz" per line, '#'
/// comments, blank lines; a first line holding a single integer (a PTS point count) is
/// skipped. OFF: [ST][C][N]OFF header, '#' comments; vertex colours/texture coordinates
/// and face colours ignored. OBJ: v, vn, f (v, v/vt, v//vn, v/vt/vn, negative = relative);
/// normals kept when they map one-to-one onto vertices; other statements ignored.
TriangleMesh read_geometry(const std::filesystem::path& path, const ReadOptions& options = {});

/// Same, from bytes in memory; `name` is used in error messages and, for kAuto, its
/// extension in format detection (fuzzers, tests).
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
