#pragma once
// TriangleMesh: an indexed face set. Vertices 3 × n, optional vertex normals,
// triangles as index triples (counter-clockwise seen from outside = outward normal).

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "tessera/core/attributes.hpp"

namespace tessera {

using VertexIndex = std::uint32_t;
using Triangle = std::array<VertexIndex, 3>;

struct TriangleMesh {
  Eigen::Matrix3Xd vertices;        ///< 3 × n
  Eigen::Matrix3Xd normals;         ///< 3 × n or 3 × 0 when absent
  std::vector<Triangle> triangles;  ///< indices into vertices
  Attributes vertex_attributes;     ///< each vector has n entries

  std::size_t num_vertices() const noexcept { return static_cast<std::size_t>(vertices.cols()); }
  std::size_t num_triangles() const noexcept { return triangles.size(); }
  bool has_normals() const noexcept { return normals.cols() == vertices.cols() && normals.cols() > 0; }
};

/// Throws Error(kInvalidArgument) on an out-of-range index, NaN/Inf coordinate or
/// attribute/normal arrays of the wrong length.
void validate(const TriangleMesh& mesh, const char* what = "mesh");

}  // namespace tessera
