// The repair's step A (adding the triangles seen by all three vertices) runs in parallel:
// claims per directed edge, a replay of the few triangles whose order matters. Its serial
// reference (RepairSettings::serial_step_a, the triangles one by one in candidate order) is
// the oracle: on every input below both must give the same outcome, for any thread count.

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <span>
#include <set>
#include <string>
#include <vector>

#include "ldt/repair.hpp"
#include "repair_input.hpp"

namespace tessera::detail {
namespace {

using Input = RepairInput;

/// A periodic nu × nv grid on a torus (major radius 2, minor 0.7) with outward normals; the
/// candidate graph joins grid neighbours up to two steps apart in each direction.
Input torus_input(int nu, int nv) {
  Input in;
  const int n = nu * nv;
  in.positions.resize(3, n);
  in.normals.resize(3, n);
  auto id = [&](int i, int j) { return static_cast<std::uint32_t>(((i + nu) % nu) * nv + (j + nv) % nv); };
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const double u = 2.0 * std::numbers::pi * i / nu, v = 2.0 * std::numbers::pi * j / nv;
      const Eigen::Vector3d n_out(std::cos(u) * std::cos(v), std::sin(u) * std::cos(v), std::sin(v));
      in.positions.col(id(i, j)) = Eigen::Vector3d(2.0 * std::cos(u), 2.0 * std::sin(u), 0.0) + 0.7 * n_out;
      in.normals.col(id(i, j)) = n_out;
    }
  }
  std::vector<std::set<std::uint32_t>> rows(static_cast<std::size_t>(n));
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      for (int di = -2; di <= 2; ++di) {
        for (int dj = -2; dj <= 2; ++dj) {
          if (di != 0 || dj != 0) rows[id(i, j)].insert(id(i + di, j + dj));
        }
      }
    }
  }
  std::vector<std::vector<std::uint32_t>> sorted;
  for (const auto& row : rows) sorted.emplace_back(row.begin(), row.end());
  in.graph = CandidateGraph::from_rows(sorted);
  // The grid's own triangles, counter-clockwise seen from outside, listed by lowest vertex.
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const std::uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
      in.candidates.push_back({a, b, c, 3});
      in.candidates.push_back({a, c, d, 3});
    }
  }
  in.open_cell.assign(static_cast<std::size_t>(n), 0);
  return in;
}

/// Damage a torus input (seeded): drop triangles or lower how many vertices saw them, add
/// the other diagonal of quads (overlaps: a directed edge claimed twice), reversed copies
/// (pillows), random triangles of graph neighbours, triangles with a non-graph edge, and a
/// few vertices moved onto their neighbour (zero-area triangles); shuffle part of the order.
Input damaged(unsigned seed, int nu, int nv) {
  Input in = torus_input(nu, nv);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const std::size_t n = in.graph.size();
  std::uniform_int_distribution<std::uint32_t> vertex(0, static_cast<std::uint32_t>(n - 1));
  const double drop = 0.02 + 0.1 * uni(rng), extra = 0.01 + 0.05 * uni(rng);
  std::vector<FanTriangle> out;
  for (const FanTriangle& t : in.candidates) {
    const double r = uni(rng);
    if (r < drop) continue;
    FanTriangle f = t;
    if (r < 2 * drop) f.seen = static_cast<std::uint8_t>(1 + rng() % 2);
    out.push_back(f);
    if (uni(rng) < extra) out.push_back({t.a, t.c, t.b, static_cast<std::uint8_t>(1 + rng() % 3)});  // reversed
    if (uni(rng) < extra) {
      // The other diagonal of the quad: shares the directed edge a→b with t.
      const std::uint32_t a = t.a, b = t.b;
      const auto row_b = in.graph.row(b);
      const std::uint32_t x = row_b[rng() % row_b.size()];
      if (x != a) out.push_back({a, b, x, static_cast<std::uint8_t>(1 + rng() % 3)});
    }
    if (uni(rng) < extra) {
      const std::uint32_t a = vertex(rng);
      const auto row = in.graph.row(a);
      out.push_back({a, row[rng() % row.size()], row[rng() % row.size()], static_cast<std::uint8_t>(1 + rng() % 3)});
    }
    if (uni(rng) < extra / 4) out.push_back({t.a, t.b, vertex(rng), 3});  // often no graph edge
  }
  // Partial shuffle: swap some pairs (the order decides which of two rivals wins).
  for (std::size_t k = 0; k < out.size() / 20; ++k) std::swap(out[rng() % out.size()], out[rng() % out.size()]);
  in.candidates = std::move(out);
  for (int k = 0; k < 3; ++k) {
    const std::uint32_t v = vertex(rng);
    in.positions.col(v) = in.positions.col(in.graph.at(v, in.graph.offsets[v]));
  }
  for (auto& o : in.open_cell) o = uni(rng) < 0.05 ? 1 : 0;
  return in;
}

std::string describe(const RepairOutcome& r) {
  std::string s = "faces " + std::to_string(r.triangles.size()) + " added_back " + std::to_string(r.added_back) +
                  " three " + std::to_string(r.three_edge_holes) + " holes " + std::to_string(r.holes_filled) + " hole_tris " +
                  std::to_string(r.hole_triangles) + " notches " + std::to_string(r.notch_triangles) + " debris " +
                  std::to_string(r.removed_debris) + " bridges " + std::to_string(r.bridges) + " removed " +
                  std::to_string(r.removed_nonmanifold);
  return s;
}

void expect_same(const RepairOutcome& a, const RepairOutcome& b, const std::string& what) {
  EXPECT_EQ(describe(a), describe(b)) << what;
  EXPECT_TRUE(a.triangles == b.triangles) << what;
  EXPECT_TRUE(a.vertex_faces == b.vertex_faces) << what;
  EXPECT_TRUE(a.vertex_open == b.vertex_open) << what;
}

RepairOutcome run(const Input& in, RepairSettings settings, int threads) {
  RepairOutcome out;
  tbb::task_arena arena(threads);
  arena.execute([&] { out = repair_mesh(in.graph, in.candidates, in.positions, in.normals, in.open_cell, settings); });
  return out;
}

void expect_paths_agree(const Input& in, const std::string& what) {
  for (bool add_back : {true, false}) {
    for (bool debris : {false, true}) {
      RepairSettings s{.add_back = add_back, .max_hole_edges = 40, .remove_debris = debris};
      s.serial_step_a = true;
      const RepairOutcome oracle = run(in, s, 1);
      s.serial_step_a = false;
      const std::string label = what + (add_back ? ", add-back" : ", no add-back") + (debris ? ", debris" : "");
      expect_same(run(in, s, 1), oracle, label + ", 1 thread");
      expect_same(run(in, s, 2), oracle, label + ", 2 threads");
    }
  }
}

TEST(RepairPaths, CleanTorusIsClosedAndBothPathsAgree) {
  const Input in = torus_input(40, 24);
  RepairSettings s;
  const RepairOutcome r = run(in, s, 2);
  EXPECT_EQ(r.triangles.size(), 2u * 40 * 24);
  EXPECT_TRUE(std::all_of(r.vertex_open.begin(), r.vertex_open.end(), [](std::uint32_t o) { return o == 0; }));
  EXPECT_TRUE(std::all_of(r.vertex_faces.begin(), r.vertex_faces.end(), [](std::uint32_t f) { return f == 6; }));
  expect_paths_agree(in, "clean torus");
}

// The LDT producer hands over CandidateTriangles with unique_directed_edges (step A then
// claims without atomic read-modify-writes): on inputs that keep that promise the outcome is
// the FanTriangle path's, serial oracle included, for 1 and 2 threads.
TEST(RepairPaths, UniqueEdgeClaimsEqualTheAtomicClaims) {
  for (int variant = 0; variant < 3; ++variant) {
    Input in = torus_input(40 + variant, 24 + 2 * variant);
    if (variant > 0) {
      // Lower how many vertices saw some triangles (they go to the add-back steps), and drop
      // a few (holes): seen-by-three triangles still never share a directed edge.
      std::mt19937 rng(static_cast<unsigned>(17 + variant));
      std::vector<FanTriangle> kept;
      for (FanTriangle t : in.candidates) {
        const unsigned r = rng() % 100;
        if (r < 3) continue;
        if (r < 10) t.seen = static_cast<std::uint8_t>(1 + rng() % 2);
        kept.push_back(t);
      }
      in.candidates = std::move(kept);
    }
    for (bool add_back : {true, false}) {
      RepairSettings s{.add_back = add_back, .max_hole_edges = 40, .remove_debris = false};
      s.serial_step_a = true;
      const RepairOutcome oracle = run(in, s, 1);
      s.serial_step_a = false;
      for (int threads : {1, 2}) {
        CandidateTriangles list;
        for (const FanTriangle& t : in.candidates) {
          list.faces.push_back({t.a, t.b, t.c});
          list.seen.push_back(t.seen);
        }
        list.unique_directed_edges = true;
        RepairOutcome got;
        tbb::task_arena arena(threads);
        arena.execute([&] { got = repair_mesh(in.graph, std::move(list), in.positions, in.normals, in.open_cell, s); });
        expect_same(got, oracle, "variant " + std::to_string(variant) + (add_back ? ", add-back, " : ", no add-back, ") +
                                     std::to_string(threads) + " threads");
      }
    }
  }
}

TEST(RepairPaths, DamagedInputs) {
  for (unsigned seed = 1; seed <= 24; ++seed) {
    const Input in = damaged(seed, 36 + static_cast<int>(seed % 5), 20 + static_cast<int>(seed % 7));
    expect_paths_agree(in, "damaged torus, seed " + std::to_string(seed));
  }
}

// The same input with every vertex v renamed factor·v (the others isolated, far away): the
// repair's order decisions are by index, so a rename that keeps the order keeps the outcome.
// With factor 16 the torus seam's candidates are > 32k ids apart, so they are the candidate
// graph's escaped (far) entries (candidate_graph.hpp) in every row, search and slot there.
Input spread(const Input& in, std::uint32_t factor) {
  const std::size_t n = in.graph.size(), m = n * factor;
  Input out;
  out.positions = Eigen::Matrix3Xd::Constant(3, static_cast<Eigen::Index>(m), 100.0);
  out.normals = Eigen::Matrix3Xd::Zero(3, static_cast<Eigen::Index>(m));
  out.normals.row(2).setOnes();
  out.open_cell.assign(m, 0);
  std::vector<std::vector<std::uint32_t>> rows(m);
  for (std::uint32_t v = 0; v < n; ++v) {
    out.positions.col(v * factor) = in.positions.col(v);
    out.normals.col(v * factor) = in.normals.col(v);
    out.open_cell[v * factor] = in.open_cell[v];
    for (const std::uint32_t x : in.graph.row(v)) rows[v * factor].push_back(x * factor);
  }
  out.graph = CandidateGraph::from_rows(rows);
  for (const FanTriangle& t : in.candidates) out.candidates.push_back({t.a * factor, t.b * factor, t.c * factor, t.seen});
  return out;
}

TEST(RepairPaths, FarCandidateIdsGiveTheSameRepair) {
  constexpr std::uint32_t kFactor = 16;
  for (unsigned seed : {3u, 11u, 20u}) {
    const Input in = damaged(seed, 60, 40);
    const Input far = spread(in, kFactor);
    ASSERT_GT(far.graph.far.size(), 1000u);  // the seam rows: escaped entries
    const RepairOutcome base = run(in, RepairSettings{}, 2);
    RepairOutcome got = run(far, RepairSettings{}, 2);
    ASSERT_FALSE(base.triangles.empty());
    for (Triangle& t : got.triangles) {
      for (auto& v : t) {
        ASSERT_EQ(v % kFactor, 0u);
        v /= kFactor;
      }
    }
    EXPECT_TRUE(got.triangles == base.triangles) << "seed " << seed;
    EXPECT_EQ(got.holes_filled, base.holes_filled) << "seed " << seed;
    EXPECT_EQ(got.added_back, base.added_back) << "seed " << seed;
  }
}

// Pinches at a vertex: two closed fans (two cycles of its link) or a cycle plus a strip; the
// triangle order decides what survives, so these always take the replay.
TEST(RepairPaths, TwoFansAtAVertex) {
  Input in = torus_input(30, 20);
  // Vertex 0's second ring: a cycle of triangles (0, x_k, x_{k+1}) through grid distance-2 points.
  const int nv = 20, nu = 30;
  auto id = [&](int i, int j) { return static_cast<std::uint32_t>(((i + nu) % nu) * nv + (j + nv) % nv); };
  const std::uint32_t ring[] = {id(2, 0), id(2, 2), id(0, 2), id(-2, 2), id(-2, 0), id(-2, -2), id(0, -2), id(2, -2)};
  std::vector<FanTriangle> extra;
  for (int k = 0; k < 8; ++k) extra.push_back({0, ring[k], ring[(k + 1) % 8], 3});
  for (int pos : {0, 1, 2}) {
    Input copy = in;
    const auto at = copy.candidates.begin() + (pos == 0 ? 0 : (pos == 1 ? 20 : static_cast<std::ptrdiff_t>(copy.candidates.size())));
    copy.candidates.insert(at, extra.begin(), extra.end());
    expect_paths_agree(copy, "second fan at vertex 0, inserted at " + std::to_string(pos));
  }
}

}  // namespace
}  // namespace tessera::detail
