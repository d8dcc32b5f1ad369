#include <cmath>
#include <string>

#include "tessera/core/error.hpp"
#include "tessera/core/point_cloud.hpp"
#include "tessera/core/triangle_mesh.hpp"
#include "tessera/core/version.hpp"

namespace tessera {

const char* to_string(ErrorCode code) noexcept {
  switch (code) {
    case ErrorCode::kIo: return "io";
    case ErrorCode::kParse: return "parse";
    case ErrorCode::kInvalidArgument: return "invalid argument";
    case ErrorCode::kUnsupported: return "unsupported";
    case ErrorCode::kDegenerate: return "degenerate";
    case ErrorCode::kInternal: return "internal";
  }
  return "unknown";
}

const char* version() noexcept { return TESSERA_VERSION_STRING; }

namespace {

void check_finite(const Eigen::Matrix3Xd& m, const char* what, const char* field) {
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    if (!m.col(j).allFinite()) {
      throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": " + field + " of element " +
                                                   std::to_string(j) + " is NaN or infinite");
    }
  }
}

void check_attributes(const Attributes& attributes, std::size_t n, const char* what) {
  for (const auto& [name, values] : attributes) {
    if (values.size() != n) {
      throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": attribute '" + name + "' has " +
                                                   std::to_string(values.size()) + " values for " +
                                                   std::to_string(n) + " elements");
    }
  }
}

}  // namespace

void validate(const PointCloud& cloud, const char* what) {
  check_finite(cloud.positions, what, "position");
  if (cloud.normals.cols() != 0 && cloud.normals.cols() != cloud.positions.cols()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": " + std::to_string(cloud.normals.cols()) +
                                                 " normals for " + std::to_string(cloud.positions.cols()) +
                                                 " points");
  }
  check_finite(cloud.normals, what, "normal");
  check_attributes(cloud.attributes, cloud.size(), what);
}

void validate(const TriangleMesh& mesh, const char* what) {
  check_finite(mesh.vertices, what, "vertex");
  if (mesh.normals.cols() != 0 && mesh.normals.cols() != mesh.vertices.cols()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": " + std::to_string(mesh.normals.cols()) +
                                                 " normals for " + std::to_string(mesh.vertices.cols()) +
                                                 " vertices");
  }
  check_finite(mesh.normals, what, "normal");
  const auto n = mesh.num_vertices();
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    for (VertexIndex v : mesh.triangles[f]) {
      if (v >= n) {
        throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": triangle " + std::to_string(f) +
                                                     " references vertex " + std::to_string(v) + " of " +
                                                     std::to_string(n));
      }
    }
  }
  check_attributes(mesh.vertex_attributes, n, what);
}

PointCloud select_points(const PointCloud& cloud, std::span<const std::uint32_t> ids) {
  const std::size_t n = cloud.size();
  for (const std::uint32_t id : ids) {
    if (id >= n) {
      throw Error(ErrorCode::kInvalidArgument,
                  "select_points: id " + std::to_string(id) + " is out of range for " + std::to_string(n) + " points");
    }
  }
  const auto m = static_cast<Eigen::Index>(ids.size());
  PointCloud out;
  out.positions.resize(3, m);
  for (Eigen::Index s = 0; s < m; ++s) out.positions.col(s) = cloud.positions.col(ids[static_cast<std::size_t>(s)]);
  if (cloud.has_normals()) {
    out.normals.resize(3, m);
    for (Eigen::Index s = 0; s < m; ++s) out.normals.col(s) = cloud.normals.col(ids[static_cast<std::size_t>(s)]);
  }
  check_attributes(cloud.attributes, n, "select_points");
  for (const auto& [name, values] : cloud.attributes) {
    std::vector<double>& dst = out.attributes[name];
    dst.resize(ids.size());
    for (std::size_t s = 0; s < ids.size(); ++s) dst[s] = values[ids[s]];
  }
  return out;
}

}  // namespace tessera
