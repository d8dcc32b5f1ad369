#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/core/point_cloud.hpp"

namespace tessera {
namespace {

PointCloud three_points() {
  PointCloud c;
  c.positions.resize(3, 3);
  c.positions << 0, 1, 2,  //
      10, 11, 12,          //
      20, 21, 22;
  c.normals = Eigen::Matrix3Xd::Zero(3, 3);
  c.normals.row(2).setOnes();
  c.normals(0, 1) = 1.0;
  c.attributes["confidence"] = {0.5, 0.25, 0.125};
  return c;
}

TEST(SelectPoints, PermutesEveryField) {
  const PointCloud c = three_points();
  const std::vector<std::uint32_t> ids{2, 0, 1};
  const PointCloud s = select_points(c, ids);
  ASSERT_EQ(s.size(), 3u);
  for (Eigen::Index j = 0; j < 3; ++j) {
    EXPECT_EQ(s.positions.col(j), c.positions.col(ids[static_cast<std::size_t>(j)]));
    EXPECT_EQ(s.normals.col(j), c.normals.col(ids[static_cast<std::size_t>(j)]));
  }
  EXPECT_EQ(s.attributes.at("confidence"), (std::vector<double>{0.125, 0.5, 0.25}));
}

TEST(SelectPoints, SubsetsRepeatsAndNoNormals) {
  PointCloud c = three_points();
  c.normals.resize(3, 0);
  const std::vector<std::uint32_t> ids{1, 1};
  const PointCloud s = select_points(c, ids);
  ASSERT_EQ(s.size(), 2u);
  EXPECT_FALSE(s.has_normals());
  EXPECT_EQ(s.positions(1, 0), 11.0);
  EXPECT_EQ(s.positions(1, 1), 11.0);
  EXPECT_EQ(s.attributes.at("confidence"), (std::vector<double>{0.25, 0.25}));
}

TEST(SelectPoints, RejectsOutOfRangeIdsAndBadAttributes) {
  PointCloud c = three_points();
  const std::vector<std::uint32_t> bad{0, 3};
  EXPECT_THROW(select_points(c, bad), Error);
  c.attributes["short"] = {1.0};
  const std::vector<std::uint32_t> ok{0};
  EXPECT_THROW(select_points(c, ok), Error);
}

}  // namespace
}  // namespace tessera
