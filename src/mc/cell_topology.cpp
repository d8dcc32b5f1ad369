#include "mc/cell_topology.hpp"

#include <algorithm>
#include <cassert>
#include <limits>

namespace tessera::mc_detail {
namespace {

constexpr std::array<CellEdge, 12> make_edges() {
  std::array<CellEdge, 12> edges{};
  for (int axis = 0; axis < 3; ++axis) {
    int idx = 0;
    for (int c = 0; c < 8; ++c) {
      if ((c >> axis) & 1) continue;
      edges[static_cast<std::size_t>(axis * 4 + idx)] = CellEdge{static_cast<std::uint8_t>(c), static_cast<std::uint8_t>(c + (1 << axis)),
                                                                 static_cast<std::uint8_t>(axis)};
      ++idx;
    }
  }
  return edges;
}

constexpr std::array<std::array<std::int8_t, 8>, 8> make_edge_lookup(const std::array<CellEdge, 12>& edges) {
  std::array<std::array<std::int8_t, 8>, 8> lut{};
  for (auto& row : lut) row.fill(-1);
  for (int e = 0; e < 12; ++e) {
    lut[edges[static_cast<std::size_t>(e)].a][edges[static_cast<std::size_t>(e)].b] = static_cast<std::int8_t>(e);
    lut[edges[static_cast<std::size_t>(e)].b][edges[static_cast<std::size_t>(e)].a] = static_cast<std::int8_t>(e);
  }
  return lut;
}

constexpr auto kEdgeLookup = make_edge_lookup(make_edges());

int edge_between(int a, int b) { return kEdgeLookup[static_cast<std::size_t>(a)][static_cast<std::size_t>(b)]; }

// Tiny union-find over the 8 corners whose roots are always the smallest member, so the
// final labels are canonical without a relabelling pass.
struct CornerSets {
  std::array<std::uint8_t, 8> parent{0, 1, 2, 3, 4, 5, 6, 7};
  int find(int c) {
    while (parent[static_cast<std::size_t>(c)] != c) c = parent[static_cast<std::size_t>(c)];
    return c;
  }
  void unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[static_cast<std::size_t>(a)] = static_cast<std::uint8_t>(b);
  }
  std::array<std::uint8_t, 8> labels() {
    std::array<std::uint8_t, 8> out{};
    for (int c = 0; c < 8; ++c) out[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>(find(c));
    return out;
  }
};

// Corner of face (axis n, side s) at face coordinates (u, v), u along the lower other axis.
int face_corner(int n, int s, int u, int v) {
  const int ua = n == 0 ? 1 : 0;
  const int va = n == 2 ? 1 : 2;
  return (s << n) | (u << ua) | (v << va);
}

bool is_negative(double g) { return g < 0.0; }

}  // namespace

const std::array<CellEdge, 12> kCellEdges = make_edges();

std::uint8_t edge_face_mask(int e) {
  const CellEdge& ce = kCellEdges[static_cast<std::size_t>(e)];
  std::uint8_t mask = 0;
  for (int axis = 0; axis < 3; ++axis) {
    if (axis == ce.axis) continue;
    mask = static_cast<std::uint8_t>(mask | (1u << (2 * axis + ((ce.a >> axis) & 1))));
  }
  return mask;
}

bool face_joins_negatives(double g00, double g10, double g01, double g11) {
  // Saddle value of the bilinear face interpolant: (g00 g11 − g10 g01) / (g00 + g11 − g10 − g01).
  // In an ambiguous face the denominator's sign is known, so only the numerator is compared;
  // the same products in the same order in both cells give the same answer bit for bit.
  const double p = g00 * g11;
  const double q = g10 * g01;
  return g00 < 0.0 ? p - q > 0.0 : q - p > 0.0;
}

// Sweep of the cross-sections z = t (t in [0, 1]) of the trilinear interpolant. Every
// component of {g < 0} in the closed cell contains a corner (a trilinear function is
// harmonic, a bilinear one too, a linear one is monotone: minima of a component lie at
// corners), and every cross-section component contains a point of one of the four vertical
// edges. On a vertical edge the negative set is one interval ("piece"). So the components are
// the classes of pieces under "same cross-section component at some t":
//   - pieces on adjacent vertical edges: both intervals overlap (the square side between them
//     is then negative at that t);
//   - pieces on diagonal vertical edges x, z with the other two y, w non-negative: the bilinear
//     cross-section joins x and z iff its saddle value is negative, i.e. iff
//     det(t) = x(t) z(t) − y(t) w(t) > 0 (the saddle's denominator is negative there). det is
//     quadratic in t, so its maximum over the common interval is checked at the interval ends
//     and the vertex. Times where y or w is negative join x and z through the adjacency rule.
// For {g ≥ 0} the same sweep runs on −g with closed inequalities.
std::array<std::uint8_t, 8> corner_components(const std::array<double, 8>& g, bool negative) {
  std::array<double, 8> v{};
  for (int c = 0; c < 8; ++c) v[static_cast<std::size_t>(c)] = negative ? g[static_cast<std::size_t>(c)] : -g[static_cast<std::size_t>(c)];
  const auto active = [negative](double x) { return negative ? x < 0.0 : x <= 0.0; };
  const auto at = [&v](int q, double t) {
    return (1.0 - t) * v[static_cast<std::size_t>(q)] + t * v[static_cast<std::size_t>(q + 4)];
  };

  struct Piece {
    bool on = false;
    double lo = 0.0, hi = 0.0;
  };
  std::array<Piece, 4> piece{};
  CornerSets sets;
  for (int q = 0; q < 4; ++q) {
    const double a = v[static_cast<std::size_t>(q)];
    const double b = v[static_cast<std::size_t>(q + 4)];
    const bool ia = active(a), ib = active(b);
    Piece& p = piece[static_cast<std::size_t>(q)];
    if (ia && ib) {
      p = {true, 0.0, 1.0};
      sets.unite(q, q + 4);
    } else if (ia) {
      p = {true, 0.0, a / (a - b)};
    } else if (ib) {
      p = {true, a / (a - b), 1.0};
    }
  }
  const auto rep = [&v, &active](int q) { return active(v[static_cast<std::size_t>(q)]) ? q : q + 4; };
  const auto overlap = [&](int q, int r, double& lo, double& hi) {
    const Piece& a = piece[static_cast<std::size_t>(q)];
    const Piece& b = piece[static_cast<std::size_t>(r)];
    if (!a.on || !b.on) return false;
    lo = std::max(a.lo, b.lo);
    hi = std::min(a.hi, b.hi);
    return negative ? lo < hi : lo <= hi;
  };
  static constexpr int kAdjacent[4][2] = {{0, 1}, {2, 3}, {0, 2}, {1, 3}};
  for (const auto& pr : kAdjacent) {
    double lo = 0.0, hi = 0.0;
    if (overlap(pr[0], pr[1], lo, hi)) sets.unite(rep(pr[0]), rep(pr[1]));
  }
  static constexpr int kDiagonal[2][4] = {{0, 3, 1, 2}, {1, 2, 0, 3}};
  for (const auto& d : kDiagonal) {
    const int x = d[0], z = d[1], y = d[2], w = d[3];
    double lo = 0.0, hi = 0.0;
    if (!overlap(x, z, lo, hi)) continue;
    const auto det = [&](double t) { return at(x, t) * at(z, t) - at(y, t) * at(w, t); };
    const auto joins = [negative](double dv) { return negative ? dv > 0.0 : dv >= 0.0; };
    bool joined = joins(det(lo)) || joins(det(hi));
    if (!joined) {
      const auto dx = v[static_cast<std::size_t>(x + 4)] - v[static_cast<std::size_t>(x)];
      const auto dz = v[static_cast<std::size_t>(z + 4)] - v[static_cast<std::size_t>(z)];
      const auto dy = v[static_cast<std::size_t>(y + 4)] - v[static_cast<std::size_t>(y)];
      const auto dw = v[static_cast<std::size_t>(w + 4)] - v[static_cast<std::size_t>(w)];
      const double qa = dx * dz - dy * dw;
      const double qb = v[static_cast<std::size_t>(x)] * dz + v[static_cast<std::size_t>(z)] * dx -
                        v[static_cast<std::size_t>(y)] * dw - v[static_cast<std::size_t>(w)] * dy;
      if (qa < 0.0) {
        const double ts = -qb / (2.0 * qa);
        if (ts > lo && ts < hi) joined = joins(det(ts));
      }
    }
    if (joined) sets.unite(rep(x), rep(z));
  }
  auto labels = sets.labels();
  for (int c = 0; c < 8; ++c)
    if (!active(v[static_cast<std::size_t>(c)])) labels[static_cast<std::size_t>(c)] = 255;
  return labels;
}

CellTopology cell_topology(const std::array<double, 8>& g) {
  CellTopology topo;
  topo.next.fill(-1);
  for (int c = 0; c < 8; ++c)
    if (is_negative(g[static_cast<std::size_t>(c)])) topo.negative_mask = static_cast<std::uint8_t>(topo.negative_mask | (1u << c));
  const auto neg = [&](int c) { return ((topo.negative_mask >> c) & 1) != 0; };

  CornerSets patches;
  for (const CellEdge& e : kCellEdges)
    if (neg(e.a) == neg(e.b)) patches.unite(e.a, e.b);

  // 1. Face segments. Each face's corners are walked counter-clockwise seen from outside the
  // cell; a segment runs from a positive→negative crossing to a negative→positive crossing,
  // which orients every loop so that the triangles built on it face the positive side.
  for (int n = 0; n < 3; ++n) {
    for (int s = 0; s < 2; ++s) {
      const int c00 = face_corner(n, s, 0, 0), c10 = face_corner(n, s, 1, 0);
      const int c01 = face_corner(n, s, 0, 1), c11 = face_corner(n, s, 1, 1);
      // (u, v) order (0,0) (1,0) (1,1) (0,1) turns about e_u × e_v, which is +e_n for n = 0, 2
      // and −e_n for n = 1; the outward normal is +e_n on side 1.
      const bool forward = (n != 1) == (s == 1);
      const std::array<int, 4> ring = forward ? std::array<int, 4>{c00, c10, c11, c01} : std::array<int, 4>{c00, c01, c11, c10};
      int crossings = 0;
      for (int k = 0; k < 4; ++k) crossings += neg(ring[static_cast<std::size_t>(k)]) != neg(ring[static_cast<std::size_t>((k + 1) % 4)]);
      if (crossings == 0) continue;
      bool join = false;
      if (crossings == 4) {
        topo.ambiguous_faces = static_cast<std::uint8_t>(topo.ambiguous_faces | (1u << (2 * n + s)));
        join = face_joins_negatives(g[static_cast<std::size_t>(c00)], g[static_cast<std::size_t>(c10)], g[static_cast<std::size_t>(c01)],
                                    g[static_cast<std::size_t>(c11)]);
        if (join == neg(c00)) {
          patches.unite(c00, c11);
        } else {
          patches.unite(c10, c01);
        }
      }
      for (int k = 0; k < 4; ++k) {
        const int ck = ring[static_cast<std::size_t>(k)], ck1 = ring[static_cast<std::size_t>((k + 1) % 4)];
        if (neg(ck) || !neg(ck1)) continue;  // not a positive→negative crossing
        const int from = edge_between(ck, ck1);
        int to_k = -1;
        if (crossings == 2) {
          for (int j = 1; j < 4; ++j) {
            const int a = ring[static_cast<std::size_t>((k + j) % 4)], b = ring[static_cast<std::size_t>((k + j + 1) % 4)];
            if (neg(a) && !neg(b)) to_k = (k + j) % 4;
          }
        } else {
          // Negatives joined: the segment cuts off the positive corner ck (ends on the edge
          // before it); separated: it cuts off the negative corner ck1 (ends on the next edge).
          to_k = join ? (k + 3) % 4 : (k + 1) % 4;
        }
        assert(to_k >= 0);
        const int to = edge_between(ring[static_cast<std::size_t>(to_k)], ring[static_cast<std::size_t>((to_k + 1) % 4)]);
        topo.next[static_cast<std::size_t>(from)] = static_cast<std::int8_t>(to);
      }
    }
  }
  topo.patch = patches.labels();

  // 2. Loops, each started at its lowest edge.
  std::array<bool, 12> seen{};
  int count = 0;
  for (int e = 0; e < 12; ++e) {
    if (topo.next[static_cast<std::size_t>(e)] < 0 || seen[static_cast<std::size_t>(e)]) continue;
    topo.loop_offset[static_cast<std::size_t>(topo.num_loops)] = static_cast<std::uint8_t>(count);
    for (int x = e; !seen[static_cast<std::size_t>(x)]; x = topo.next[static_cast<std::size_t>(x)]) {
      seen[static_cast<std::size_t>(x)] = true;
      topo.loop_edges[static_cast<std::size_t>(count++)] = static_cast<std::uint8_t>(x);
    }
    ++topo.num_loops;
  }
  topo.loop_offset[static_cast<std::size_t>(topo.num_loops)] = static_cast<std::uint8_t>(count);

  // 3. Interior: the exact components, united with the face patches so that a rounding
  // difference between the sweep and the face decider can only add a connection. With one
  // loop there are two patches, one per sign, and nothing to decide.
  topo.trilinear_region = topo.patch;
  if (topo.num_loops >= 2) {
    const auto nc = corner_components(g, true);
    const auto pc = corner_components(g, false);
    CornerSets tri;
    for (int c = 0; c < 8; ++c) {
      const auto l = neg(c) ? nc[static_cast<std::size_t>(c)] : pc[static_cast<std::size_t>(c)];
      if (l != 255) tri.unite(c, l);
      tri.unite(c, topo.patch[static_cast<std::size_t>(c)]);
    }
    topo.trilinear_region = tri.labels();
  }

  // Patches on either side of each loop.
  std::array<int, 12> side_neg{}, side_pos{};
  for (int l = 0; l < topo.num_loops; ++l) {
    const CellEdge& ce = kCellEdges[topo.loop_edges[topo.loop_offset[static_cast<std::size_t>(l)]]];
    const int nc = neg(ce.a) ? ce.a : ce.b;
    const int pc = neg(ce.a) ? ce.b : ce.a;
    side_neg[static_cast<std::size_t>(l)] = topo.patch[static_cast<std::size_t>(nc)];
    side_pos[static_cast<std::size_t>(l)] = topo.patch[static_cast<std::size_t>(pc)];
  }

  // 4. Tunnel: two loops around one middle patch M whose far-side patches X1, X2 the interior
  // joins (MC33's interior ambiguity; Lewiner et al. 2003 §3.2). The annulus they then bound
  // replaces their two discs. At most one tunnel per cell.
  CornerSets region;
  for (int c = 0; c < 8; ++c) region.unite(c, topo.patch[static_cast<std::size_t>(c)]);
  for (int m = 0; m < 8 && topo.tunnel[0] < 0; ++m) {
    if (topo.patch[static_cast<std::size_t>(m)] != m) continue;
    for (int l1 = 0; l1 < topo.num_loops && topo.tunnel[0] < 0; ++l1) {
      const bool a1 = side_neg[static_cast<std::size_t>(l1)] == m || side_pos[static_cast<std::size_t>(l1)] == m;
      if (!a1) continue;
      for (int l2 = l1 + 1; l2 < topo.num_loops; ++l2) {
        const bool a2 = side_neg[static_cast<std::size_t>(l2)] == m || side_pos[static_cast<std::size_t>(l2)] == m;
        if (!a2) continue;
        const int x1 = side_neg[static_cast<std::size_t>(l1)] == m ? side_pos[static_cast<std::size_t>(l1)] : side_neg[static_cast<std::size_t>(l1)];
        const int x2 = side_neg[static_cast<std::size_t>(l2)] == m ? side_pos[static_cast<std::size_t>(l2)] : side_neg[static_cast<std::size_t>(l2)];
        topo.interior_tested = true;
        if (topo.trilinear_region[static_cast<std::size_t>(x1)] == topo.trilinear_region[static_cast<std::size_t>(x2)]) {
          topo.tunnel = {l1, l2};
          region.unite(x1, x2);
          break;
        }
      }
    }
  }
  topo.region = region.labels();
  topo.conflict = topo.region != topo.trilinear_region;
  return topo;
}

namespace {

double triangle_quality(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const double area2 = (b - a).cross(c - a).norm();
  const double sum_sq = (b - a).squaredNorm() + (c - b).squaredNorm() + (a - c).squaredNorm();
  return sum_sq > 0.0 ? area2 / sum_sq : 0.0;
}

// Disc bounded by one loop. The best triangulation (largest smallest quality) by dynamic
// programming over the polygon, never using a diagonal between two vertices on one cell face:
// the neighbouring cell might use the same pair, and the edge would get four triangles. When
// no such triangulation exists, a centre vertex makes a fan.
void disc(const int* ref, const Eigen::Vector3d* pos, int n, const std::uint8_t* face_mask, CellTriangles& out) {
  if (n == 3) {
    out.triangles.push_back({ref[0], ref[1], ref[2]});
    return;
  }
  constexpr double kInfeasible = -1.0;
  constexpr double kEdge = std::numeric_limits<double>::infinity();
  std::array<std::array<double, 12>, 12> best{};
  std::array<std::array<std::int8_t, 12>, 12> choice{};
  const auto allowed = [&](int i, int j) { return j == i + 1 || (face_mask[i] & face_mask[j]) == 0; };
  for (int len = 2; len < n; ++len) {
    for (int i = 0; i + len < n; ++i) {
      const int j = i + len;
      double b = kInfeasible;
      std::int8_t k_best = -1;
      for (int k = i + 1; k < j; ++k) {
        if (!allowed(i, k) || !allowed(k, j)) continue;
        const double left = k == i + 1 ? kEdge : best[static_cast<std::size_t>(i)][static_cast<std::size_t>(k)];
        const double right = j == k + 1 ? kEdge : best[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)];
        if (left < 0.0 || right < 0.0) continue;
        const double q = std::min({triangle_quality(pos[i], pos[k], pos[j]), left, right});
        if (q > b) {
          b = q;
          k_best = static_cast<std::int8_t>(k);
        }
      }
      best[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)] = b;
      choice[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)] = k_best;
    }
  }
  if (best[0][static_cast<std::size_t>(n - 1)] >= 0.0) {
    std::array<std::pair<int, int>, 12> stack{};
    int top = 0;
    stack[static_cast<std::size_t>(top++)] = {0, n - 1};
    while (top > 0) {
      const auto [i, j] = stack[static_cast<std::size_t>(--top)];
      const int k = choice[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)];
      out.triangles.push_back({ref[i], ref[k], ref[j]});
      if (k > i + 1) stack[static_cast<std::size_t>(top++)] = {i, k};
      if (j > k + 1) stack[static_cast<std::size_t>(top++)] = {k, j};
    }
    return;
  }
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (int i = 0; i < n; ++i) centre += pos[i];
  centre /= static_cast<double>(n);
  const int c = 12 + static_cast<int>(out.extra.size());
  out.extra.push_back(centre);
  ++out.centre_vertices;
  for (int i = 0; i < n; ++i) out.triangles.push_back({ref[i], ref[(i + 1) % n], c});
}

// Annulus between two loops p and q, both given as oriented boundary loops of the annulus
// (they run in opposite directions around it). Walks p and reversed q together; p moves at
// evenly spaced times with the first and the last move on p, q moves strictly in between, so
// no p–q edge is used by more than two triangles.
void annulus(const std::vector<int>& p, const std::vector<int>& q, const std::vector<Eigen::Vector3d>& p_pos,
             const std::vector<Eigen::Vector3d>& q_pos, CellTriangles& out) {
  const int n = static_cast<int>(p.size()), m = static_cast<int>(q.size());
  assert(n >= 3 && m >= 2);
  // qb = reverse(q), rotated so that it starts at the vertex nearest p[0].
  const auto qb_index = [m](int j) { return (m - 1 - j % m + m) % m; };
  int j0 = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int j = 0; j < m; ++j) {
    const double d = (p_pos[0] - q_pos[static_cast<std::size_t>(qb_index(j))]).squaredNorm();
    if (d < best) {
      best = d;
      j0 = j;
    }
  }
  const auto P = [&](int a) { return p[static_cast<std::size_t>(a % n)]; };
  const auto Q = [&](int b) { return q[static_cast<std::size_t>(qb_index(j0 + b))]; };
  int a = 0, b = 0;
  while (a < n || b < m) {
    const double tp = a < n ? static_cast<double>(a) / static_cast<double>(n - 1) : 2.0;
    const double tq = b < m ? (static_cast<double>(b) + 0.5) / static_cast<double>(m) : 2.0;
    if (tp <= tq) {
      out.triangles.push_back({P(a), P(a + 1), Q(b)});
      ++a;
    } else {
      out.triangles.push_back({P(a), Q(b + 1), Q(b)});
      ++b;
    }
  }
}

}  // namespace

void triangulate_cell(const CellTopology& topo, const std::array<Eigen::Vector3d, 12>& edge_pos, CellTriangles& out) {
  static const std::array<std::uint8_t, 12> masks = [] {
    std::array<std::uint8_t, 12> m{};
    for (int e = 0; e < 12; ++e) m[static_cast<std::size_t>(e)] = edge_face_mask(e);
    return m;
  }();
  for (int l = 0; l < topo.num_loops; ++l) {
    if (l == topo.tunnel[0] || l == topo.tunnel[1]) continue;
    const int begin = topo.loop_offset[static_cast<std::size_t>(l)], end = topo.loop_offset[static_cast<std::size_t>(l + 1)];
    std::array<int, 12> ref{};
    std::array<Eigen::Vector3d, 12> pos;
    std::array<std::uint8_t, 12> fm{};
    for (int i = begin; i < end; ++i) {
      const int e = topo.loop_edges[static_cast<std::size_t>(i)];
      ref[static_cast<std::size_t>(i - begin)] = e;
      pos[static_cast<std::size_t>(i - begin)] = edge_pos[static_cast<std::size_t>(e)];
      fm[static_cast<std::size_t>(i - begin)] = masks[static_cast<std::size_t>(e)];
    }
    disc(ref.data(), pos.data(), end - begin, fm.data(), out);
  }
  if (topo.tunnel[0] < 0) return;

  // Tunnel: the annulus is split by a ring of new interior vertices (a shrunken copy of the
  // first loop, centred between the two loops) so that no edge joins two vertices of one face.
  const auto loop = [&](int l, std::vector<int>& refs, std::vector<Eigen::Vector3d>& pos, Eigen::Vector3d& centroid) {
    centroid.setZero();
    for (int i = topo.loop_offset[static_cast<std::size_t>(l)]; i < topo.loop_offset[static_cast<std::size_t>(l + 1)]; ++i) {
      const int e = topo.loop_edges[static_cast<std::size_t>(i)];
      refs.push_back(e);
      pos.push_back(edge_pos[static_cast<std::size_t>(e)]);
      centroid += edge_pos[static_cast<std::size_t>(e)];
    }
    centroid /= static_cast<double>(refs.size());
  };
  std::vector<int> a_ref, b_ref;
  std::vector<Eigen::Vector3d> a_pos, b_pos;
  Eigen::Vector3d ca, cb;
  loop(topo.tunnel[0], a_ref, a_pos, ca);
  loop(topo.tunnel[1], b_ref, b_pos, cb);
  const Eigen::Vector3d mid = 0.5 * (ca + cb);
  std::vector<int> ring_ref, ring_rev_ref;
  std::vector<Eigen::Vector3d> ring_pos, ring_rev_pos;
  for (std::size_t i = 0; i < a_pos.size(); ++i) {
    ring_ref.push_back(12 + static_cast<int>(out.extra.size()));
    out.extra.push_back(mid + 0.5 * (a_pos[i] - ca));
    ring_pos.push_back(out.extra.back());
  }
  ring_rev_ref.assign(ring_ref.rbegin(), ring_ref.rend());
  ring_rev_pos.assign(ring_pos.rbegin(), ring_pos.rend());
  annulus(a_ref, ring_rev_ref, a_pos, ring_rev_pos, out);  // boundary: loop a and the ring backwards
  annulus(ring_ref, b_ref, ring_pos, b_pos, out);          // boundary: the ring and loop b
}

}  // namespace tessera::mc_detail
