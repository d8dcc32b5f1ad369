// The repair's steps after A (add-back, bridges, hole and notch filling, one fan per vertex)
// skip work where nothing changed: retries of step B whose vertices did not change, results
// of read-only parallel passes reused at unchanged vertices, step E only where a fan may
// have split. RepairSettings::reference_steps runs them without those shortcuts: it is the
// oracle here, on damaged and on two-layer ("overlapping scans") inputs, for 1 and 2 threads.
// Small hand-made holes check what steps D fills and what it leaves open.

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "ldt/repair.hpp"
#include "repair_input.hpp"

namespace tessera::detail {
namespace {

using Input = RepairInput;

void set_graph(Input& in, const std::vector<std::set<std::uint32_t>>& rows) {
  std::vector<std::vector<std::uint32_t>> sorted;
  for (const auto& row : rows) sorted.emplace_back(row.begin(), row.end());
  in.graph = CandidateGraph::from_rows(sorted);
}

/// `layers` copies of a periodic nu × nv torus grid (major radius 2, minor 0.7 + 0.004·layer,
/// outward normals), each vertex joined to grid neighbours up to two steps away in its own
/// layer and, with several layers, to the nearest point and its grid neighbours in the others
/// (overlapping scans of one surface). Candidates: each layer's grid triangles, seen by all.
Input torus_layers(int nu, int nv, int layers) {
  Input in;
  const int per = nu * nv, n = per * layers;
  in.positions.resize(3, n);
  in.normals.resize(3, n);
  auto id = [&](int l, int i, int j) { return static_cast<std::uint32_t>(l * per + ((i + nu) % nu) * nv + (j + nv) % nv); };
  for (int l = 0; l < layers; ++l) {
    for (int i = 0; i < nu; ++i) {
      for (int j = 0; j < nv; ++j) {
        // Later layers are shifted by a third of a grid step, so their samples interleave.
        const double u = 2.0 * std::numbers::pi * (i + l / 3.0) / nu, v = 2.0 * std::numbers::pi * (j + l / 3.0) / nv;
        const Eigen::Vector3d n_out(std::cos(u) * std::cos(v), std::sin(u) * std::cos(v), std::sin(v));
        in.positions.col(id(l, i, j)) = Eigen::Vector3d(2.0 * std::cos(u), 2.0 * std::sin(u), 0.0) + (0.7 + 0.004 * l) * n_out;
        in.normals.col(id(l, i, j)) = n_out;
      }
    }
  }
  std::vector<std::set<std::uint32_t>> rows(static_cast<std::size_t>(n));
  for (int l = 0; l < layers; ++l) {
    for (int i = 0; i < nu; ++i) {
      for (int j = 0; j < nv; ++j) {
        for (int di = -2; di <= 2; ++di) {
          for (int dj = -2; dj <= 2; ++dj) {
            if (di == 0 && dj == 0) continue;
            rows[id(l, i, j)].insert(id(l, i + di, j + dj));
          }
        }
        for (int m = 0; m < layers; ++m) {
          if (m == l) continue;
          for (int di = -1; di <= 1; ++di) {
            for (int dj = -1; dj <= 1; ++dj) {
              rows[id(l, i, j)].insert(id(m, i + di, j + dj));
              rows[id(m, i + di, j + dj)].insert(id(l, i, j));
            }
          }
        }
      }
    }
  }
  set_graph(in, rows);
  for (int l = 0; l < layers; ++l) {
    for (int i = 0; i < nu; ++i) {
      for (int j = 0; j < nv; ++j) {
        const std::uint32_t a = id(l, i, j), b = id(l, i + 1, j), c = id(l, i + 1, j + 1), d = id(l, i, j + 1);
        in.candidates.push_back({a, b, c, 3});
        in.candidates.push_back({a, c, d, 3});
      }
    }
  }
  std::sort(in.candidates.begin(), in.candidates.end(), [](const FanTriangle& p, const FanTriangle& q) {
    return std::min({p.a, p.b, p.c}) < std::min({q.a, q.b, q.c});
  });
  in.open_cell.assign(static_cast<std::size_t>(n), 0);
  return in;
}

/// Damage (seeded): drop triangles, lower how many vertices saw others, drop every triangle
/// at a few vertices (holes of six edges and larger), add reversed copies, the other
/// diagonal of quads, random triangles of graph neighbours (also across layers), partly
/// shuffle the order and mark some samples as having open cells.
Input damaged(Input in, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const std::size_t n = in.graph.size();
  std::uniform_int_distribution<std::uint32_t> vertex(0, static_cast<std::uint32_t>(n - 1));
  std::set<std::uint32_t> holes;
  for (int k = 0; k < 4 + static_cast<int>(seed % 5); ++k) holes.insert(vertex(rng));
  const double drop = 0.01 + 0.08 * uni(rng), extra = 0.01 + 0.05 * uni(rng);
  auto row = [&](std::uint32_t v) { return in.graph.row(v); };
  std::vector<FanTriangle> out;
  for (const FanTriangle& t : in.candidates) {
    if (holes.count(t.a) || holes.count(t.b) || holes.count(t.c)) continue;
    const double r = uni(rng);
    if (r < drop) continue;
    FanTriangle f = t;
    if (r < 3 * drop) f.seen = static_cast<std::uint8_t>(1 + rng() % 2);
    out.push_back(f);
    if (uni(rng) < extra) out.push_back({t.a, t.c, t.b, static_cast<std::uint8_t>(1 + rng() % 3)});
    if (uni(rng) < extra) {
      const auto rb = row(t.b);
      const std::uint32_t x = rb[rng() % rb.size()];
      if (x != t.a) out.push_back({t.a, t.b, x, static_cast<std::uint8_t>(1 + rng() % 3)});
    }
    if (uni(rng) < extra) {
      const std::uint32_t a = vertex(rng);
      const auto ra = row(a);
      out.push_back({a, ra[rng() % ra.size()], ra[rng() % ra.size()], static_cast<std::uint8_t>(1 + rng() % 2)});
    }
  }
  for (std::size_t k = 0; k < out.size() / 40; ++k) std::swap(out[rng() % out.size()], out[rng() % out.size()]);
  in.candidates = std::move(out);
  for (auto& o : in.open_cell) o = uni(rng) < 0.1 ? 1 : 0;
  return in;
}

RepairOutcome run(const Input& in, RepairSettings settings, int threads) {
  RepairOutcome out;
  tbb::task_arena arena(threads);
  arena.execute([&] { out = repair_mesh(in.graph, in.candidates, in.positions, in.normals, in.open_cell, settings); });
  return out;
}

std::string describe(const RepairOutcome& r) {
  return "faces " + std::to_string(r.triangles.size()) + " added_back " + std::to_string(r.added_back) + " three " +
         std::to_string(r.three_edge_holes) + " holes " + std::to_string(r.holes_filled) + " in 3d " +
         std::to_string(r.holes_filled_3d) + " slits " + std::to_string(r.slits_filled) + " hole_tris " +
         std::to_string(r.hole_triangles) + " notches " + std::to_string(r.notch_triangles) + " debris " +
         std::to_string(r.removed_debris) + " joined " + std::to_string(r.islands_joined) + " bridges " + std::to_string(r.bridges) + " removed " +
         std::to_string(r.removed_nonmanifold);
}

void expect_same(const RepairOutcome& a, const RepairOutcome& b, const std::string& what) {
  EXPECT_EQ(describe(a), describe(b)) << what;
  EXPECT_TRUE(a.triangles == b.triangles) << what;
  EXPECT_TRUE(a.vertex_faces == b.vertex_faces) << what;
  EXPECT_TRUE(a.vertex_open == b.vertex_open) << what;
}

/// Brute force: every directed edge used once at most, one fan per vertex (its link, the
/// directed edges w → u of its faces (v, w, u), is one path or one cycle), and the per-vertex
/// counts match the faces.
void expect_oriented_manifold(const RepairOutcome& r, std::size_t n, const std::string& what) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> directed;
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> link(n);
  for (const Triangle& t : r.triangles) {
    for (int i = 0; i < 3; ++i) {
      ++directed[{t[i], t[(i + 1) % 3]}];
      link[t[i]].emplace_back(t[(i + 1) % 3], t[(i + 2) % 3]);
    }
  }
  std::size_t repeated = 0, split = 0, wrong_counts = 0;
  for (const auto& [e, k] : directed) repeated += k > 1 ? 1 : 0;
  for (std::size_t v = 0; v < n; ++v) {
    std::uint32_t open = 0;
    for (const auto& [w, u] : link[v]) {
      // Edge v→w of face (v, w, u) is open when w→v is unused; edge u→v when v→u is unused.
      open += directed.count({w, static_cast<std::uint32_t>(v)}) ? 0 : 1;
      open += directed.count({static_cast<std::uint32_t>(v), u}) ? 0 : 1;
    }
    if (r.vertex_faces[v] != link[v].size() || r.vertex_open[v] != open) ++wrong_counts;
    if (link[v].size() <= 1) continue;
    // Union of link edges: one component.
    std::map<std::uint32_t, std::uint32_t> parent;
    auto find = [&](std::uint32_t x) {
      while (parent[x] != x) x = parent[x];
      return x;
    };
    for (const auto& [w, u] : link[v]) parent.emplace(w, w), parent.emplace(u, u);
    for (const auto& [w, u] : link[v]) parent[find(w)] = find(u);
    std::set<std::uint32_t> roots;
    for (const auto& [x, p] : parent) roots.insert(find(x));
    if (roots.size() != 1) ++split;
  }
  EXPECT_EQ(repeated, 0u) << what;
  EXPECT_EQ(split, 0u) << what;
  EXPECT_EQ(wrong_counts, 0u) << what;
}

void expect_matches_reference(const Input& in, const std::string& what) {
  for (bool debris : {false, true}) {
    for (std::size_t max_hole : {std::size_t{40}, std::size_t{8}}) {
      RepairSettings s{.add_back = true, .max_hole_edges = max_hole, .remove_debris = debris};
      s.reference_steps = true;
      const RepairOutcome oracle = run(in, s, 1);
      s.reference_steps = false;
      const std::string label = what + (debris ? ", debris" : "") + ", max hole " + std::to_string(max_hole);
      const RepairOutcome one = run(in, s, 1);
      expect_same(one, oracle, label + ", 1 thread");
      expect_same(run(in, s, 2), oracle, label + ", 2 threads");
      expect_oriented_manifold(one, in.graph.size(), label);
    }
  }
}

TEST(RepairSteps, DamagedTorusMatchesReference) {
  for (unsigned seed = 1; seed <= 12; ++seed) {
    const Input in = damaged(torus_layers(30 + static_cast<int>(seed % 4), 18 + static_cast<int>(seed % 5), 1), seed);
    expect_matches_reference(in, "damaged torus, seed " + std::to_string(seed));
  }
}

TEST(RepairSteps, OverlappingLayersMatchReference) {
  // Two and three layers: bridges between the layers' pieces, flaps, many boundary loops.
  for (unsigned seed = 1; seed <= 6; ++seed) {
    const int layers = 2 + static_cast<int>(seed % 2);
    const Input in = damaged(torus_layers(24, 16, layers), 100 + seed);
    const RepairOutcome r = run(in, {}, 2);
    EXPECT_GT(r.triangles.size(), 0u);
    expect_matches_reference(in, std::to_string(layers) + " layers, seed " + std::to_string(100 + seed));
  }
}

// Compact slots (repair.cpp build_slots()): only the candidates' own edges have a slot from
// the start; other candidate edges get one when hole filling, a bridge or a notch first puts
// a face on them. The oracle gives every candidate edge a slot up front (the layout before),
// so any difference in which edge has which slot, in the order rows and hole half-edges are
// visited, or a face lost on an edge without a slot, would show here.
TEST(RepairSteps, CompactSlotsMatchOneSlotPerCandidateEdge) {
  std::size_t spare = 0;
  for (unsigned seed = 1; seed <= 10; ++seed) {
    const int layers = 1 + static_cast<int>(seed % 3);
    const Input in = damaged(torus_layers(24 + static_cast<int>(seed % 4), 16 + static_cast<int>(seed % 3), layers), 200 + seed);
    for (bool reference : {false, true}) {
      RepairSettings s{.add_back = true, .max_hole_edges = 40, .remove_debris = layers > 1};
      s.reference_steps = reference;
      s.all_slots = true;
      const RepairOutcome oracle = run(in, s, 1);
      EXPECT_EQ(oracle.spare_slots, 0u);
      s.all_slots = false;
      const std::string label = std::to_string(layers) + " layers, seed " + std::to_string(200 + seed) + (reference ? ", reference" : "");
      const RepairOutcome one = run(in, s, 1);
      expect_same(one, oracle, label + ", 1 thread");
      expect_same(run(in, s, 2), oracle, label + ", 2 threads");
      expect_oriented_manifold(one, in.graph.size(), label);
      spare += one.spare_slots;
    }
  }
  // The inputs do exercise edges that get their slot late (hole diagonals, bridges).
  EXPECT_GT(spare, 0u);
}

TEST(RepairSteps, CompactSlotsMatchWhenMarkedInManyBlocks) {
  // build_slots() marks the compact slots in blocks of 8192 candidates that each own a range
  // of graph rows, and marks the edges outside it afterwards. Tens of thousands of candidates
  // make several blocks; shuffling them (seed printed) puts most edges outside their block.
  for (unsigned seed : {301u, 302u}) {
    const int layers = seed == 301 ? 1 : 2;
    Input in = damaged(layers == 1 ? torus_layers(128, 96, 1) : torus_layers(96, 64, 2), seed);
    for (bool shuffled : {false, true}) {
      if (shuffled) {
        std::mt19937 rng(seed);
        std::shuffle(in.candidates.begin(), in.candidates.end(), rng);
      }
      ASSERT_GT(in.candidates.size(), 2u * 8192u);
      RepairSettings s{.add_back = true, .max_hole_edges = 40, .remove_debris = layers > 1};
      s.all_slots = true;
      const RepairOutcome oracle = run(in, s, 1);
      EXPECT_EQ(oracle.spare_slots, 0u);
      s.all_slots = false;
      const std::string label = std::to_string(layers) + " layers, seed " + std::to_string(seed) + (shuffled ? ", shuffled" : "");
      const RepairOutcome one = run(in, s, 1);
      expect_same(one, oracle, label + ", 1 thread");
      expect_same(run(in, s, 2), oracle, label + ", 2 threads");
      expect_oriented_manifold(one, in.graph.size(), label);
    }
  }
}

/// A single-layer torus without the triangles at `holes` (each leaves a hexagonal hole, its
/// six neighbours on the rim), everything else seen by all three vertices.
Input torus_with_holes(const std::vector<std::uint32_t>& holes) {
  Input in = torus_layers(30, 20, 1);
  std::erase_if(in.candidates, [&](const FanTriangle& t) {
    return std::any_of(holes.begin(), holes.end(), [&](std::uint32_t h) { return t.a == h || t.b == h || t.c == h; });
  });
  return in;
}

std::size_t open_vertices(const RepairOutcome& r) {
  return static_cast<std::size_t>(std::count_if(r.vertex_open.begin(), r.vertex_open.end(), [](std::uint32_t o) { return o > 0; }));
}

TEST(RepairSteps, HexagonalHolesAreClippedIntoFourTriangles) {
  // Vertices (i, j) = 20 i + j, far apart: two independent holes.
  const Input in = torus_with_holes({5 * 20 + 5, 15 * 20 + 12});
  const RepairOutcome r = run(in, {}, 2);
  EXPECT_EQ(r.holes_filled, 2u);
  EXPECT_EQ(r.hole_triangles, 8u);
  EXPECT_EQ(r.triangles.size(), 2u * 30 * 20 - 12 + 8);
  EXPECT_EQ(open_vertices(r), 0u);                   // closed again
  EXPECT_EQ(r.vertex_faces[5 * 20 + 5], 0u);          // the centres are left out
  EXPECT_EQ(r.vertex_faces[15 * 20 + 12], 0u);
  expect_oriented_manifold(r, in.graph.size(), "hexagonal holes");
  expect_matches_reference(in, "hexagonal holes");
}

TEST(RepairSteps, LongLoopsAndSampledBoundariesAreLeftToNotches) {
  // The hexagon's rim in this grid has two right-angled corners: step D leaves a loop that
  // is too long or mostly made of open-cell samples, and step F closes it corner by corner.
  const std::uint32_t centre = 8 * 20 + 8;
  Input in = torus_with_holes({centre});
  RepairSettings s;
  s.max_hole_edges = 5;
  RepairOutcome r = run(in, s, 2);
  EXPECT_EQ(r.holes_filled, 0u) << describe(r);
  EXPECT_EQ(r.notch_triangles, 4u) << describe(r);
  EXPECT_EQ(open_vertices(r), 0u);
  expect_matches_reference(in, "long loop");
  for (int di = -1; di <= 1; ++di) {
    for (int dj = -1; dj <= 1; ++dj) in.open_cell[static_cast<std::size_t>((8 + di) * 20 + 8 + dj)] = 1;
  }
  r = run(in, {}, 2);
  EXPECT_EQ(r.holes_filled, 0u) << describe(r);
  EXPECT_EQ(r.notch_triangles, 4u) << describe(r);
  EXPECT_EQ(open_vertices(r), 0u);
  expect_oriented_manifold(r, in.graph.size(), "sampled boundary");
  expect_matches_reference(in, "sampled boundary");
  // Without the add-back steps nothing is filled: the six rim vertices stay open.
  s = RepairSettings{};
  s.add_back = false;
  r = run(in, s, 2);
  EXPECT_EQ(r.hole_triangles, 0u);
  EXPECT_EQ(open_vertices(r), 6u);
}

/// A 60 × 20 torus without the quads (i, j) for i in [10, 40), j in [5, 5 + width): a gap
/// of 30 quads along the surface. The normals of its rim samples are tilted 70° away from
/// the gap, as PCA blends them across a crease: step F's ears then agree with none of them.
Input torus_with_gap(int width) {
  constexpr int nu = 60, nv = 20;
  Input in = torus_layers(nu, nv, 1);
  auto id = [&](int i, int j) { return static_cast<std::uint32_t>(i * nv + j); };
  std::set<std::uint32_t> corner;  // the removed quads' first corners
  for (int i = 10; i < 40; ++i) {
    for (int j = 5; j < 5 + width; ++j) corner.insert(id(i, j));
  }
  std::erase_if(in.candidates, [&](const FanTriangle& t) { return corner.count(std::min({t.a, t.b, t.c})) > 0; });
  for (int i = 10; i <= 40; ++i) {
    for (const int j : {5, 5 + width}) {
      const std::uint32_t v = id(i, j);
      const Eigen::Vector3d across = (in.positions.col(id(i, j + 1)) - in.positions.col(id(i, j - 1))).normalized();
      const double side = j == 5 ? -1.0 : 1.0;  // away from the gap
      in.normals.col(v) = (std::cos(70.0 * std::numbers::pi / 180.0) * in.normals.col(v) +
                           side * std::sin(70.0 * std::numbers::pi / 180.0) * across).normalized();
    }
  }
  return in;
}

TEST(RepairSteps, SlitLongerThanTheHoleLimitIsFilledIn3d) {
  // One quad wide: a loop of 62 edges (over max_hole_edges) whose sides are one grid step
  // apart. The last step D fills it as a slit, in 3D.
  const Input in = torus_with_gap(1);
  const RepairOutcome r = run(in, {}, 2);
  EXPECT_EQ(r.slits_filled, 1u) << describe(r);
  EXPECT_EQ(r.holes_filled_3d, 1u) << describe(r);
  EXPECT_EQ(open_vertices(r), 0u) << describe(r);  // closed again
  EXPECT_EQ(r.triangles.size(), 2u * 60 * 20) << describe(r);
  expect_oriented_manifold(r, in.graph.size(), "slit");
  expect_matches_reference(in, "slit");
}

TEST(RepairSteps, WideGapIsNoSlit) {
  // Three quads wide: its sides are three grid steps apart, not a slit; it stays open.
  const Input in = torus_with_gap(3);
  const RepairOutcome r = run(in, {}, 2);
  EXPECT_EQ(r.slits_filled, 0u) << describe(r);
  EXPECT_GT(open_vertices(r), 40u) << describe(r);
  expect_oriented_manifold(r, in.graph.size(), "wide gap");
  expect_matches_reference(in, "wide gap");
}

TEST(RepairSteps, HoleThatDoesNotProjectIsFilledIn3d) {
  // The rim's normals cancel (three point one way along the surface, three the other), so
  // ear clipping has no plane to work in (and step F's ears face none of them): only the 3D
  // fallback of the last step D fills the hexagon, with four triangles.
  const std::uint32_t centre = 8 * 20 + 8;
  Input in = torus_with_holes({centre});
  const Eigen::Vector3d along = (in.positions.col(centre + 20) - in.positions.col(centre)).normalized();
  int k = 0;
  for (int di = -1; di <= 1; ++di) {
    for (int dj = -1; dj <= 1; ++dj) {
      const std::uint32_t v = static_cast<std::uint32_t>(centre + 20 * di + dj);
      if (v != centre) in.normals.col(v) = (k++ % 2 == 0 ? 1.0 : -1.0) * along;
    }
  }
  const RepairOutcome r = run(in, {}, 2);
  EXPECT_EQ(r.holes_filled, 1u) << describe(r);
  EXPECT_EQ(r.holes_filled_3d, 1u) << describe(r);
  EXPECT_EQ(r.hole_triangles, 4u) << describe(r);
  EXPECT_EQ(open_vertices(r), 0u);
  EXPECT_EQ(r.triangles.size(), 2u * 30 * 20 - 6 + 4);
  expect_oriented_manifold(r, in.graph.size(), "hole in 3d");
  expect_matches_reference(in, "hole in 3d");
}

TEST(RepairSteps, IslandOutlineIsNotFilled) {
  // A two-triangle island away from the torus: its outline runs the other way round (its
  // faces are inside it), and no fallback closes it into a two-sided bubble.
  Input in = torus_layers(30, 20, 1);
  const std::uint32_t n = static_cast<std::uint32_t>(in.graph.size());
  in.positions.conservativeResize(3, n + 4);
  in.normals.conservativeResize(3, n + 4);
  const Eigen::Vector3d corner[4] = {{5, 0, 0}, {5.3, 0, 0}, {5.3, 0.3, 0}, {5, 0.3, 0}};
  for (std::uint32_t i = 0; i < 4; ++i) {
    in.positions.col(n + i) = corner[i];
    in.normals.col(n + i) = Eigen::Vector3d(0, 0, 1);
  }
  std::vector<std::set<std::uint32_t>> rows(n + 4);
  for (std::uint32_t v = 0; v < n; ++v) {
    for (const std::uint32_t x : in.graph.row(v)) rows[v].insert(x);
  }
  for (std::uint32_t i = 0; i < 4; ++i) {
    for (std::uint32_t j = 0; j < 4; ++j) {
      if (i != j) rows[n + i].insert(n + j);
    }
  }
  set_graph(in, rows);
  in.candidates.push_back({n, n + 1, n + 2, 3});
  in.candidates.push_back({n, n + 2, n + 3, 3});
  in.open_cell.resize(n + 4, 0);
  const RepairOutcome r = run(in, {}, 2);
  EXPECT_EQ(r.holes_filled_3d, 0u) << describe(r);
  EXPECT_EQ(r.triangles.size(), 2u * 30 * 20 + 2) << describe(r);
  EXPECT_EQ(open_vertices(r), 4u);
  expect_oriented_manifold(r, in.graph.size(), "island");
  expect_matches_reference(in, "island");
}

TEST(RepairSteps, IslandInAHoleJoinsTheSurface) {
  // One grid triangle left alone in a hole: the triangles joining it to the rim are seen by
  // one vertex only, and steps B/C cannot attach them while it has its face (each would
  // start a second fan at a rim vertex). Step I removes the island's face, attaches its
  // samples to the rim, and the last step D closes what is left.
  Input in = torus_layers(30, 20, 1);
  const std::uint32_t a = 8 * 20 + 8, b = 9 * 20 + 8, c = 9 * 20 + 9;
  for (FanTriangle& t : in.candidates) {
    const bool island = (t.a == a && t.b == b && t.c == c);
    const bool at = t.a == a || t.b == a || t.c == a || t.a == b || t.b == b || t.c == b || t.a == c || t.b == c || t.c == c;
    if (at && !island) t.seen = 1;
  }
  // The normals around the island lie in the surface: no bridge (step G) or notch (step F)
  // triangle there faces them, so only step I can close the hole.
  const Eigen::Vector3d along = (in.positions.col(b) - in.positions.col(a)).normalized();
  for (int i = 7; i <= 10; ++i) {
    for (int j = 7; j <= 10; ++j) in.normals.col(i * 20 + j) = along;
  }
  RepairSettings s;
  s.max_hole_edges = 5;  // the rim's loop stays open until the island has joined
  const RepairOutcome r = run(in, s, 2);
  EXPECT_EQ(r.islands_joined, 1u) << describe(r);
  EXPECT_EQ(open_vertices(r), 0u) << describe(r);
  EXPECT_EQ(std::count(r.vertex_faces.begin(), r.vertex_faces.end(), 0u), 0) << describe(r);
  expect_oriented_manifold(r, in.graph.size(), "island in a hole");
  expect_matches_reference(in, "island in a hole");
}

TEST(RepairSteps, ThreeEdgeHoleGetsItsTriangle) {
  Input in = torus_layers(30, 20, 1);
  const FanTriangle gone = in.candidates[400];
  in.candidates.erase(in.candidates.begin() + 400);
  const RepairOutcome r = run(in, {}, 1);
  EXPECT_EQ(r.three_edge_holes, 1u);
  EXPECT_EQ(r.triangles.size(), 2u * 30 * 20);
  EXPECT_EQ(open_vertices(r), 0u);
  // The same oriented triangle, starting at any of its vertices.
  const auto same = [&](const Triangle& t) {
    for (int k = 0; k < 3; ++k) {
      if (t[k] == gone.a && t[(k + 1) % 3] == gone.b && t[(k + 2) % 3] == gone.c) return true;
    }
    return false;
  };
  EXPECT_EQ(std::count_if(r.triangles.begin(), r.triangles.end(), same), 1);
}

}  // namespace
}  // namespace tessera::detail
