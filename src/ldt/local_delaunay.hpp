#pragma once
// Private: the per-point 2D step of LDT (dissertation §4.4–4.5, DESIGN.md §2 steps 4–5).
// Given p's candidates projected into its tangent plane (p at the origin), return its
// Delaunay neighbours in counter-clockwise order.

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace tessera::detail {

struct LocalFan {
  /// Indices into the input span, counter-clockwise around the origin.
  std::vector<std::uint32_t> neighbors;
  /// true when the Voronoi cell of the origin is unbounded: some angular gap between
  /// consecutive neighbours is ≥ π, and the origin lies on a boundary there.
  bool open = false;
  /// For each i, whether (neighbors[i], neighbors[i+1 mod k]) spans a triangle with the
  /// origin, i.e. the angular gap from one to the next is in (0, π).
  std::vector<std::uint8_t> closes;
};

/// Scratch buffers reused across calls by one thread.
struct LocalFanScratch {
  /// Per input point (by its position in the span): pseudo-angle, ‖·‖², dual point q/‖q‖².
  std::vector<double> key, len_sq, dual_x, dual_y;
  /// The points seen so far in angular order (their key and position): local_delaunay_grow
  /// sorts only the added points and merges them in. `merged` is the merge's target.
  std::vector<double> sorted_key;
  std::vector<std::uint32_t> sorted, merged;
  /// Positions of the kept points (one per direction) in angular order.
  std::vector<std::uint32_t> order;
  /// The kept points in angular order, as flat arrays (x, y, ‖·‖², dual x, dual y), so that
  /// the scan reads them without indirection; one slot past the last is the origin.
  std::vector<double> x, y, r_sq, dx, dy;
  std::vector<std::uint32_t> stack;
};

/// Diamond pseudo-angle in [0, 4): monotone in the polar angle of (x, y), (x, y) ≠ 0.
/// Piecewise-rational, no trig — the same idea as the dissertation's per-quadrant sin²
/// ordering (§4.4). Inline: it runs once per candidate of every sample.
/// Written as base + n / d with n, d, base picked by masks instead of branches (the quadrant
/// of a candidate is a coin flip, so the branches mispredicted): the same roundings as
/// y / (x + y), 1 − x / (y − x), 2 − y / (−x − y), 3 + x / (x − y), bit for bit.
inline double pseudo_angle(double x, double y) {
#if defined(__SSE2__)
  const __m128d vx = _mm_set_sd(x), vy = _mm_set_sd(y), zero = _mm_setzero_pd();
  const __m128d up = _mm_cmpge_sd(vy, zero), right = _mm_cmpge_sd(vx, zero);
  auto pick = [](__m128d mask, __m128d a, __m128d b) { return _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b)); };
  const __m128d nx = _mm_sub_sd(zero, vx), ny = _mm_sub_sd(zero, vy);  // −x, −y (exact; the sign of a zero is never read)
  const __m128d n = pick(up, pick(right, vy, nx), pick(right, vx, ny));
  const __m128d d = pick(up, pick(right, _mm_add_sd(vx, vy), _mm_sub_sd(vy, vx)),
                         pick(right, _mm_sub_sd(vx, vy), _mm_sub_sd(nx, vy)));
  const __m128d base = pick(up, pick(right, zero, _mm_set_sd(1.0)), pick(right, _mm_set_sd(3.0), _mm_set_sd(2.0)));
  const __m128d q = _mm_div_sd(n, d);
  // q itself in the first quadrant (0 + q would turn a −0 into +0).
  return _mm_cvtsd_f64(pick(_mm_and_pd(up, right), q, _mm_add_sd(base, q)));
#else
  if (y >= 0.0) return x >= 0.0 ? y / (x + y) : 1.0 - x / (-x + y);
  return x < 0.0 ? 2.0 - y / (-x - y) : 3.0 + x / (x - y);
#endif
}

#if defined(__SSE2__)
/// pseudo_angle of two points at once (lane i: (x[i], y[i])), the same bits per lane: the
/// same masks and roundings (divpd rounds as divsd).
inline __m128d pseudo_angle2(__m128d vx, __m128d vy) {
  const __m128d zero = _mm_setzero_pd();
  const __m128d up = _mm_cmpge_pd(vy, zero), right = _mm_cmpge_pd(vx, zero);
  auto pick = [](__m128d mask, __m128d a, __m128d b) { return _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b)); };
  const __m128d nx = _mm_sub_pd(zero, vx), ny = _mm_sub_pd(zero, vy);
  const __m128d n = pick(up, pick(right, vy, nx), pick(right, vx, ny));
  const __m128d d = pick(up, pick(right, _mm_add_pd(vx, vy), _mm_sub_pd(vy, vx)),
                         pick(right, _mm_sub_pd(vx, vy), _mm_sub_pd(nx, vy)));
  const __m128d base = pick(up, pick(right, zero, _mm_set1_pd(1.0)), pick(right, _mm_set1_pd(3.0), _mm_set1_pd(2.0)));
  const __m128d q = _mm_div_pd(n, d);
  return pick(_mm_and_pd(up, right), q, _mm_add_pd(base, q));
}
#endif

/// Delaunay neighbours of the origin among `points` (none at the origin). Points in the same
/// direction keep only the nearest. Among cocircular configurations the pass drops a point
/// whose bisector only touches the cell in a vertex. The pass is Graham's scan on the dual
/// points q/‖q‖² in angular order: B survives between A and C iff the bisectors of A and C
/// meet at a point closer to B than to the origin (§4.5), which is exactly a strict left
/// turn A→B→C in the dual; a failing B is popped and its predecessor re-tested.
///
/// With `ids` (the samples' global ids, one per point) and `self` (the centre's id), exactly
/// cocircular quads — the centre p and A, B, C on one circle, common on scanners' regular grids
/// — are decided by a rule all four corners share: the quad's diagonal through the lowest id
/// of the four is kept (at p: B stays iff min(p, A, B, C) ∈ {p, B}). Deciding each corner by
/// its own rounding left the two diagonals half chosen and the quad a hole. "Exactly" means a
/// dual turn below 1e-10 of its edge lengths' product, far under any real sampling noise.
void local_delaunay(std::span<const Eigen::Vector2d> points, LocalFanScratch& scratch, LocalFan& out,
                    std::span<const std::uint32_t> ids = {}, std::uint32_t self = 0);

/// local_delaunay on a prefix that grows: the Delaunay neighbours of the origin among
/// points[0, n), n = points.size(), given that the previous call with this scratch was on the
/// same sample's points[0, from) (from = 0: a new sample). What that call computed per point
/// (angle key, ‖·‖², dual point) and its angular order are kept, so only points[from, n) are
/// keyed and sorted, then merged in. `rank` (size n, pairwise distinct) replaces the position
/// as the last tie-break of the angular order (same direction and length), so that the result
/// is that of local_delaunay on the points listed in rank order: ldt.cpp passes the nearest
/// candidates first and ranks them in the sample's candidate order. `ids` (size n) and
/// `self` are those of local_delaunay (the tie rule is always on). out.neighbors hold
/// positions in `points`.
void local_delaunay_grow(std::span<const Eigen::Vector2d> points, std::span<const std::uint32_t> rank,
                         std::span<const std::uint32_t> ids, std::uint32_t self, std::size_t from,
                         LocalFanScratch& scratch, LocalFan& out);

}  // namespace tessera::detail
