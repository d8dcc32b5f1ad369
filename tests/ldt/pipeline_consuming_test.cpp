// reconstruct_ldt_from_points taking its cloud over (PointCloud&&, as the CLI calls it) must
// give what the const& overload gives, bit for bit, and leave the cloud released: for a
// shuffled cloud (sorted copy made, then the input freed) and for one already in spatial
// order (the cloud itself handed to the normals).

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <vector>

#include "tessera/ldt/ldt.hpp"
#include "tessera/neighbors/knn_index.hpp"
#include "tessera/synth/shapes.hpp"

namespace tessera {
namespace {

void expect_same(const LdtPipelineResult& a, const LdtPipelineResult& b) {
  EXPECT_EQ(a.ldt.mesh.triangles, b.ldt.mesh.triangles);
  EXPECT_TRUE(a.ldt.mesh.vertices == b.ldt.mesh.vertices);
  EXPECT_TRUE(a.ldt.mesh.normals == b.ldt.mesh.normals);
  EXPECT_EQ(a.ldt.status, b.ldt.status);
  EXPECT_EQ(a.ldt.representative, b.ldt.representative);
  EXPECT_EQ(a.normals_estimated, b.normals_estimated);
  EXPECT_EQ(a.normals_orientable, b.normals_orientable);
}

PointCloud reordered(const PointCloud& c, const std::vector<std::uint32_t>& order) {
  PointCloud out;
  out.positions.resize(3, c.positions.cols());
  for (std::size_t i = 0; i < order.size(); ++i) out.positions.col(static_cast<Eigen::Index>(i)) = c.positions.col(order[i]);
  return out;
}

TEST(LdtPipelineConsuming, SameMeshAsTheConstOverloadAndTheCloudIsReleased) {
  PointCloud base = sample_shape(Shape::kKnottedTorus, {.n = 6000, .seed = 5});
  base.normals.resize(3, 0);
  std::vector<std::uint32_t> shuffle(base.size());
  std::iota(shuffle.begin(), shuffle.end(), 0u);
  std::shuffle(shuffle.begin(), shuffle.end(), std::mt19937(5));
  const PointCloud shuffled = reordered(base, shuffle);
  const PointCloud in_order = reordered(base, spatial_order(base.positions));
  for (const PointCloud* cloud : {&shuffled, &in_order}) {
    SCOPED_TRACE(cloud == &shuffled ? "shuffled" : "in spatial order");
    LdtPipelineOptions po;
    po.normals = NormalsPolicy::kEstimate;
    po.ldt.threads = 2;
    const LdtPipelineResult kept = reconstruct_ldt_from_points(*cloud, po);
    PointCloud given = *cloud;
    const LdtPipelineResult taken = reconstruct_ldt_from_points(std::move(given), po);
    expect_same(kept, taken);
    EXPECT_EQ(given.size(), 0u);
    EXPECT_EQ(kept.ldt.mesh.vertices.cols(), cloud->positions.cols());
    EXPECT_GT(kept.ldt.stats.faces, 11000u);
  }
}

}  // namespace
}  // namespace tessera
