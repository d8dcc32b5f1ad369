#pragma once
// Statistical outlier removal before reconstruction: stray samples far from every surface
// (scanner noise, mixed pixels, reflections) otherwise become vertices of long, thin
// triangles or small floating pieces, since LDT interpolates every sample it is given.
//
// The test is the one users know from PCL's StatisticalOutlierRemoval and Open3D's
// remove_statistical_outlier — a point's mean distance to its k nearest neighbours against
// the distribution of that mean over the cloud — but with robust statistics: the centre is
// the median and the spread 1.4826 × the median absolute deviation (the standard deviation
// for normally distributed values), so the outliers being removed cannot inflate the
// threshold that should catch them. Three guards keep real samples that a plain global test
// (PCL, Open3D) removes:
// - the threshold is never below `min_factor` × the median (boundary rows and corners have
//   one-sided neighbourhoods; a square's corner sees a quarter disc, about twice the mean);
// - a point above it must also be isolated from its own neighbours — its mean over the median
//   of theirs above `local_ratio` — unless it is beyond `far_factor` × the median, far from
//   everything: a coarsely sampled patch of a mesh (big flat triangles) has neighbours as
//   sparse as itself, a stray next to a surface does not;
// - points go only in small groups: points above `link_factor` × the median, joined through
//   kNN edges, form groups, and only a group holding less than `max_group_fraction` of the
//   cloud is stray. The sparse side of an uneven scan is one large group and stays.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "tessera/core/point_cloud.hpp"

namespace tessera {

struct OutlierOptions {
  std::size_t neighbors = 16;  ///< k of the mean neighbour distance, in [1, 256]
  /// Candidates: mean distance above max(median + ratio × spread, min_factor × median),
  /// spread = 1.4826 × the median absolute deviation. ratio > 0, min_factor ≥ 1.
  double ratio = 3.0;
  double min_factor = 2.5;
  /// Isolation: mean over the median of the neighbours' means above local_ratio (≥ 1), or the
  /// mean above far_factor × the median (≥ min_factor).
  double local_ratio = 3.0;
  double far_factor = 8.0;
  /// Groups: points with mean distance above link_factor × the median, connected through kNN
  /// edges; in [1, min_factor].
  double link_factor = 1.5;
  /// Candidates in groups of fewer than this fraction of the points (at least one point) are
  /// removed; in (0, 1].
  double max_group_fraction = 0.01;
  int threads = 0;  ///< 0 = all cores; the result does not depend on it
};

struct OutlierResult {
  std::vector<std::uint8_t> outlier;  ///< per point: 1 = outlier
  std::vector<std::uint32_t> kept;    ///< ids of the other points, ascending
  std::size_t removed = 0;
  double median = 0.0;     ///< median of the mean neighbour distances
  double spread = 0.0;     ///< the robust spread used
  double threshold = 0.0;  ///< max(median + ratio × spread, min_factor × median)
  std::size_t candidates = 0;  ///< points above the threshold (removed or kept in large groups)
};

/// Classifies every point of `positions` (3 × n, n ≥ 2, finite). Exact duplicates count as
/// neighbours at distance 0. Throws Error(kInvalidArgument) for bad options or fewer than two
/// points or non-finite coordinates, Error(kDegenerate) when the median mean distance is 0
/// (more than half of the points coincide with all their neighbours).
OutlierResult find_statistical_outliers(const Eigen::Matrix3Xd& positions, const OutlierOptions& options = {});

/// The cloud without the points `result` marks (positions, normals and attributes, in order).
PointCloud remove_outliers(const PointCloud& cloud, const OutlierResult& result);

}  // namespace tessera
