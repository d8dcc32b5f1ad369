// Marching cubes over sparse blocks (DESIGN.md §3). Per block, in parallel: evaluate the
// lattice values, build each cell's topology from the trilinear interpolant
// (mc/cell_topology.hpp) and its triangles. Then, in block order: crossing vertices are keyed
// by their global lattice edge, owned by the first active block that touches the edge, and
// numbered block by block, so the mesh is indexed, crack-free and independent of the thread
// count.

#include "tessera/mc/marching_cubes.hpp"

#include <Eigen/Geometry>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <string>

#include "core/parallel.hpp"
#include "mc/cell_topology.hpp"
#include "tessera/core/error.hpp"

namespace tessera {
namespace {

using mc_detail::CellTopology;
using mc_detail::kCellEdges;

constexpr double kEdgeClamp = 1e-3;  // crossing parameter kept in [kEdgeClamp, 1 − kEdgeClamp]
constexpr std::uint64_t kExtraRef = std::uint64_t{1} << 63;
constexpr int kMaxBlockCells = 1024;
constexpr std::uint64_t kMaxLatticePoints = std::uint64_t{1} << 40;

[[noreturn]] void fail(const std::string& what) { throw Error(ErrorCode::kInvalidArgument, "marching_cubes: " + what); }

void validate_grid(const GridSpec& grid) {
  if (!(grid.cell_size > 0.0) || !std::isfinite(grid.cell_size)) fail("grid.cell_size must be finite and > 0");
  if (!grid.origin.allFinite()) fail("grid.origin must be finite");
  std::uint64_t points = 1;
  for (int a = 0; a < 3; ++a) {
    if (grid.cells[static_cast<std::size_t>(a)] < 1) fail("grid.cells[" + std::to_string(a) + "] must be >= 1");
    points *= static_cast<std::uint64_t>(grid.cells[static_cast<std::size_t>(a)]) + 1;
    if (points > kMaxLatticePoints) fail("grid has more than 2^40 lattice points");
  }
}

void validate_options(const McOptions& options) {
  if (options.block_cells < 1 || options.block_cells > kMaxBlockCells) fail("block_cells must be in [1, 1024]");
  if (options.threads < 0) fail("threads must be >= 0");
  if (!std::isfinite(options.iso)) fail("iso must be finite");
}

struct Lattice {
  std::array<std::int64_t, 3> points{};  // lattice points per axis
  std::array<std::int64_t, 3> cells{};
  std::array<std::int64_t, 3> blocks{};  // blocks per axis
  std::int64_t bc = 8;

  explicit Lattice(const GridSpec& grid, int block_cells) : bc(block_cells) {
    for (std::size_t a = 0; a < 3; ++a) {
      cells[a] = grid.cells[a];
      points[a] = cells[a] + 1;
      blocks[a] = (cells[a] + bc - 1) / bc;
    }
  }
  std::uint64_t edge_key(std::int64_t i, std::int64_t j, std::int64_t k, int axis) const {
    return (static_cast<std::uint64_t>((k * points[1] + j) * points[0] + i)) * 3 + static_cast<std::uint64_t>(axis);
  }
  std::uint64_t block_key(std::int64_t bx, std::int64_t by, std::int64_t bz) const {
    return static_cast<std::uint64_t>((bz * blocks[1] + by) * blocks[0] + bx);
  }
};

struct BlockResult {
  std::vector<std::uint64_t> keys;          // edge keys referenced, sorted, unique
  std::vector<Eigen::Vector3d> key_pos;     // position of each key
  std::vector<std::uint32_t> owner;         // index (into the sorted blocks) of the block numbering the key
  std::vector<std::uint32_t> owned_rank;    // rank among this block's owned keys (when owner is this block)
  std::uint32_t owned = 0;
  std::vector<Eigen::Vector3d> extra;       // centre and ring vertices
  std::vector<std::array<std::uint64_t, 3>> tris;  // local key index, or kExtraRef | extra index
  std::size_t ambiguous_faces = 0, interior = 0, tunnels = 0, centres = 0, conflicts = 0, surface_cells = 0;
  std::uint64_t vertex_offset = 0, triangle_offset = 0;
};

class Mesher {
 public:
  Mesher(const GridSpec& grid, const Lattice& lat, const LatticeField& field, const McOptions& options,
         std::vector<std::uint64_t> block_keys, std::vector<LatticeIndex> block_coords)
      : grid_(grid), lat_(lat), field_(field), options_(options), block_keys_(std::move(block_keys)),
        block_coords_(std::move(block_coords)) {}

  McResult run() {
    const std::size_t nb = block_keys_.size();
    results_.resize(nb);
    report(options_.progress, "mesh", 0.0);
    detail::with_threads(options_.threads, [&] {
      // Blocks in batches so that progress is reported from the calling thread.
      const std::size_t batches = std::min<std::size_t>(nb, 32);
      for (std::size_t bi = 0; bi < batches; ++bi) {
        const std::size_t lo = nb * bi / batches, hi = nb * (bi + 1) / batches;
        tbb::parallel_for(tbb::blocked_range<std::size_t>(lo, hi, 1), [&](const tbb::blocked_range<std::size_t>& r) {
          std::vector<double> g;
          std::vector<std::int32_t> slot;
          for (std::size_t b = r.begin(); b != r.end(); ++b) process_block(b, g, slot);
        });
        report(options_.progress, "mesh", 0.9 * static_cast<double>(hi) / static_cast<double>(nb));
      }
    });
    McResult result;
    detail::with_threads(options_.threads, [&] { result = assemble(); });
    report(options_.progress, "mesh", 1.0);
    return result;
  }

 private:
  bool block_active(std::int64_t bx, std::int64_t by, std::int64_t bz, std::uint32_t& index) const {
    const std::uint64_t key = lat_.block_key(bx, by, bz);
    const auto it = std::lower_bound(block_keys_.begin(), block_keys_.end(), key);
    if (it == block_keys_.end() || *it != key) return false;
    index = static_cast<std::uint32_t>(it - block_keys_.begin());
    return true;
  }

  // The first active block (in block order) containing a cell that has this edge.
  std::uint32_t edge_owner(std::uint64_t key, std::uint32_t self, const std::array<std::int64_t, 3>& c0,
                           const std::array<std::int64_t, 3>& c1) const {
    const int axis = static_cast<int>(key % 3);
    std::uint64_t rest = key / 3;
    std::array<std::int64_t, 3> p{};
    p[0] = static_cast<std::int64_t>(rest % static_cast<std::uint64_t>(lat_.points[0]));
    rest /= static_cast<std::uint64_t>(lat_.points[0]);
    p[1] = static_cast<std::int64_t>(rest % static_cast<std::uint64_t>(lat_.points[1]));
    p[2] = static_cast<std::int64_t>(rest / static_cast<std::uint64_t>(lat_.points[1]));
    const int u = axis == 0 ? 1 : 0, v = axis == 2 ? 1 : 2;
    bool all_inside = true;
    std::array<std::array<std::int64_t, 3>, 4> cells{};
    std::array<bool, 4> valid{};
    for (int d = 0; d < 4; ++d) {
      auto c = p;
      c[static_cast<std::size_t>(u)] -= d & 1;
      c[static_cast<std::size_t>(v)] -= (d >> 1) & 1;
      bool ok = true;
      for (std::size_t a = 0; a < 3; ++a) ok = ok && c[a] >= 0 && c[a] < lat_.cells[a];
      valid[static_cast<std::size_t>(d)] = ok;
      cells[static_cast<std::size_t>(d)] = c;
      if (ok)
        for (std::size_t a = 0; a < 3; ++a) all_inside = all_inside && c[a] >= c0[a] && c[a] < c1[a];
    }
    if (all_inside) return self;
    std::uint32_t best = self;
    for (int d = 0; d < 4; ++d) {
      if (!valid[static_cast<std::size_t>(d)]) continue;
      const auto& c = cells[static_cast<std::size_t>(d)];
      std::uint32_t idx = 0;
      if (block_active(c[0] / lat_.bc, c[1] / lat_.bc, c[2] / lat_.bc, idx)) best = std::min(best, idx);
    }
    return best;
  }

  void process_block(std::size_t b, std::vector<double>& g, std::vector<std::int32_t>& slot) {
    BlockResult& out = results_[b];
    const LatticeIndex& bcrd = block_coords_[b];
    std::array<std::int64_t, 3> c0{}, c1{};
    LatticeIndex first{}, count{};
    for (std::size_t a = 0; a < 3; ++a) {
      c0[a] = bcrd[a] * lat_.bc;
      c1[a] = std::min(c0[a] + lat_.bc, lat_.cells[a]);
      first[a] = static_cast<int>(c0[a]);
      count[a] = static_cast<int>(c1[a] - c0[a] + 1);
    }
    const std::size_t nx = static_cast<std::size_t>(count[0]), ny = static_cast<std::size_t>(count[1]),
                      nz = static_cast<std::size_t>(count[2]);
    g.assign(nx * ny * nz, 0.0);
    field_(first, count, std::span<double>(g));
    for (std::size_t i = 0; i < g.size(); ++i) {
      if (!std::isfinite(g[i])) {
        std::ostringstream msg;
        msg << "field value at lattice point (" << first[0] + static_cast<int>(i % nx) << ", "
            << first[1] + static_cast<int>((i / nx) % ny) << ", " << first[2] + static_cast<int>(i / (nx * ny))
            << ") is not finite";
        fail(msg.str());
      }
      g[i] -= options_.iso;  // the same subtraction in every block: shared points stay bit-identical
    }

    // One slot per lattice edge of the block (x fastest, then y, z, axis last), so each
    // crossing is computed once and the block's keys come out sorted without a sort.
    slot.assign(nx * ny * nz * 3, -1);
    std::vector<std::uint64_t> tmp_key;
    std::vector<Eigen::Vector3d> tmp_pos;
    mc_detail::CellTriangles cell;
    const double h = grid_.cell_size;
    for (std::size_t z = 0; z + 1 < nz; ++z) {
      for (std::size_t y = 0; y + 1 < ny; ++y) {
        for (std::size_t x = 0; x + 1 < nx; ++x) {
          std::array<double, 8> cg{};
          std::uint8_t mask = 0;
          for (int c = 0; c < 8; ++c) {
            const std::size_t idx = (x + (c & 1)) + nx * ((y + ((c >> 1) & 1)) + ny * (z + ((c >> 2) & 1)));
            cg[static_cast<std::size_t>(c)] = g[idx];
            if (g[idx] < 0.0) mask = static_cast<std::uint8_t>(mask | (1u << c));
          }
          if (mask == 0 || mask == 255) continue;
          const CellTopology topo = mc_detail::cell_topology(cg);
          const std::array<std::int64_t, 3> cc{c0[0] + static_cast<std::int64_t>(x), c0[1] + static_cast<std::int64_t>(y),
                                               c0[2] + static_cast<std::int64_t>(z)};
          std::array<Eigen::Vector3d, 12> pos;
          std::array<std::int32_t, 12> tmp{};
          for (int e = 0; e < 12; ++e) {
            if (topo.next[static_cast<std::size_t>(e)] < 0) continue;
            const auto& ce = kCellEdges[static_cast<std::size_t>(e)];
            const std::size_t lx = x + (ce.a & 1), ly = y + ((ce.a >> 1) & 1), lz = z + ((ce.a >> 2) & 1);
            std::int32_t& sl = slot[((lz * ny + ly) * nx + lx) * 3 + ce.axis];
            if (sl < 0) {
              const std::array<std::int64_t, 3> lp{c0[0] + static_cast<std::int64_t>(lx), c0[1] + static_cast<std::int64_t>(ly),
                                                   c0[2] + static_cast<std::int64_t>(lz)};
              const double ga = cg[ce.a], gb = cg[ce.b];
              const double t = std::clamp(ga / (ga - gb), kEdgeClamp, 1.0 - kEdgeClamp);
              Eigen::Vector3d p;
              for (int a = 0; a < 3; ++a)
                p[a] = grid_.origin[a] + h * (static_cast<double>(lp[static_cast<std::size_t>(a)]) + (a == ce.axis ? t : 0.0));
              sl = static_cast<std::int32_t>(tmp_key.size());
              tmp_key.push_back(lat_.edge_key(lp[0], lp[1], lp[2], ce.axis));
              tmp_pos.push_back(p);
            }
            tmp[static_cast<std::size_t>(e)] = sl;
            pos[static_cast<std::size_t>(e)] = tmp_pos[static_cast<std::size_t>(sl)];
          }
          cell.triangles.clear();
          cell.extra.clear();
          cell.centre_vertices = 0;
          mc_detail::triangulate_cell(topo, pos, cell);
          const std::uint64_t extra_base = out.extra.size();
          for (const auto& p : cell.extra) out.extra.push_back(p);
          for (const auto& t : cell.triangles) {
            std::array<std::uint64_t, 3> r{};
            for (int i = 0; i < 3; ++i) {
              const int v = t[static_cast<std::size_t>(i)];
              r[static_cast<std::size_t>(i)] =
                  v < 12 ? static_cast<std::uint64_t>(tmp[static_cast<std::size_t>(v)])
                         : (kExtraRef | (extra_base + static_cast<std::uint64_t>(v - 12)));
            }
            out.tris.push_back(r);
          }
          ++out.surface_cells;
          out.centres += static_cast<std::size_t>(cell.centre_vertices);
          out.interior += topo.interior_tested ? 1 : 0;
          out.tunnels += topo.tunnel[0] >= 0 ? 1 : 0;
          out.conflicts += topo.conflict ? 1 : 0;
          // Each ambiguous face once: by the cell below it, or by this cell when the cell
          // above it is not meshed.
          for (int f = 0; f < 6; ++f) {
            if (((topo.ambiguous_faces >> f) & 1) == 0) continue;
            const int n = f / 2;
            if ((f & 1) == 0) {
              auto nbr = cc;
              --nbr[static_cast<std::size_t>(n)];
              std::uint32_t idx = 0;
              const bool below_meshed = nbr[static_cast<std::size_t>(n)] >= 0 &&
                                        block_active(nbr[0] / lat_.bc, nbr[1] / lat_.bc, nbr[2] / lat_.bc, idx);
              if (!below_meshed) ++out.ambiguous_faces;
            } else {
              ++out.ambiguous_faces;
            }
          }
        }
      }
    }

    // Keys in slot order (= global key order), their owners and the triangles' local references.
    std::vector<std::uint32_t> rank(tmp_key.size());
    out.keys.reserve(tmp_key.size());
    out.key_pos.reserve(tmp_key.size());
    for (const std::int32_t sl : slot) {
      if (sl < 0) continue;
      rank[static_cast<std::size_t>(sl)] = static_cast<std::uint32_t>(out.keys.size());
      out.keys.push_back(tmp_key[static_cast<std::size_t>(sl)]);
      out.key_pos.push_back(tmp_pos[static_cast<std::size_t>(sl)]);
    }
    out.owner.resize(out.keys.size());
    out.owned_rank.resize(out.keys.size());
    const auto self = static_cast<std::uint32_t>(b);
    for (std::size_t i = 0; i < out.keys.size(); ++i) {
      out.owner[i] = edge_owner(out.keys[i], self, c0, c1);
      out.owned_rank[i] = out.owned;
      if (out.owner[i] == self) ++out.owned;
    }
    for (auto& t : out.tris) {
      for (auto& r : t) {
        if (r & kExtraRef) continue;
        r = rank[static_cast<std::size_t>(r)];
      }
    }
  }

  McResult assemble() {
    McResult result;
    result.blocks = results_.size();
    std::uint64_t nv = 0, nt = 0;
    for (auto& r : results_) {
      r.vertex_offset = nv;
      r.triangle_offset = nt;
      nv += r.owned + r.extra.size();
      nt += r.tris.size();
      result.ambiguous_faces += r.ambiguous_faces;
      result.interior_ambiguities += r.interior;
      result.tunnels += r.tunnels;
      result.centre_vertices += r.centres;
      result.topology_conflicts += r.conflicts;
      result.surface_cells += r.surface_cells;
    }
    if (nv >= std::numeric_limits<VertexIndex>::max())
      throw Error(ErrorCode::kDegenerate, "marching_cubes: the mesh would have more than 2^32 - 1 vertices; use a coarser grid");
    TriangleMesh& mesh = result.mesh;
    mesh.vertices.resize(3, static_cast<Eigen::Index>(nv));
    mesh.triangles.resize(nt);
    tbb::parallel_for(std::size_t{0}, results_.size(), [&](std::size_t b) {
      const BlockResult& r = results_[b];
      std::vector<VertexIndex> id(r.keys.size());
      for (std::size_t i = 0; i < r.keys.size(); ++i) {
        if (r.owner[i] == b) {
          id[i] = static_cast<VertexIndex>(r.vertex_offset + r.owned_rank[i]);
          mesh.vertices.col(static_cast<Eigen::Index>(id[i])) = r.key_pos[i];
        } else {
          const BlockResult& o = results_[r.owner[i]];
          const auto it = std::lower_bound(o.keys.begin(), o.keys.end(), r.keys[i]);
          if (it == o.keys.end() || *it != r.keys[i] || o.owner[static_cast<std::size_t>(it - o.keys.begin())] != r.owner[i])
            throw Error(ErrorCode::kInternal, "marching_cubes: edge vertex missing in its owner block");
          id[i] = static_cast<VertexIndex>(o.vertex_offset + o.owned_rank[static_cast<std::size_t>(it - o.keys.begin())]);
        }
      }
      for (std::size_t e = 0; e < r.extra.size(); ++e)
        mesh.vertices.col(static_cast<Eigen::Index>(r.vertex_offset + r.owned + e)) = r.extra[e];
      for (std::size_t t = 0; t < r.tris.size(); ++t) {
        Triangle tri{};
        for (std::size_t i = 0; i < 3; ++i) {
          const std::uint64_t ref = r.tris[t][i];
          tri[i] = (ref & kExtraRef) ? static_cast<VertexIndex>(r.vertex_offset + r.owned + (ref & ~kExtraRef)) : id[ref];
        }
        mesh.triangles[r.triangle_offset + t] = tri;
      }
    });
    if (options_.normals) {
      mesh.normals = Eigen::Matrix3Xd::Zero(3, mesh.vertices.cols());
      for (const Triangle& t : mesh.triangles) {
        const Eigen::Vector3d a = mesh.vertices.col(t[0]), b = mesh.vertices.col(t[1]), c = mesh.vertices.col(t[2]);
        const Eigen::Vector3d n = (b - a).cross(c - a);  // length = 2·area: area weighting
        for (VertexIndex v : t) mesh.normals.col(v) += n;
      }
      for (Eigen::Index v = 0; v < mesh.normals.cols(); ++v) {
        const double len = mesh.normals.col(v).norm();
        if (len > 0.0) mesh.normals.col(v) /= len;
      }
    }
    return result;
  }

  const GridSpec& grid_;
  const Lattice& lat_;
  const LatticeField& field_;
  const McOptions& options_;
  std::vector<std::uint64_t> block_keys_;
  std::vector<LatticeIndex> block_coords_;
  std::vector<BlockResult> results_;
};

}  // namespace

McResult marching_cubes(const GridSpec& grid, std::span<const LatticeIndex> active_blocks, const LatticeField& field,
                        const McOptions& options) {
  validate_grid(grid);
  validate_options(options);
  if (!field) fail("field callback is empty");
  const Lattice lat(grid, options.block_cells);
  std::vector<std::uint64_t> keys;
  keys.reserve(active_blocks.size());
  for (const LatticeIndex& b : active_blocks) {
    bool inside = true;
    for (std::size_t a = 0; a < 3; ++a) inside = inside && b[a] >= 0 && b[a] < lat.blocks[a];
    if (inside) keys.push_back(lat.block_key(b[0], b[1], b[2]));
  }
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  std::vector<LatticeIndex> coords(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const auto bx = static_cast<std::uint64_t>(lat.blocks[0]), by = static_cast<std::uint64_t>(lat.blocks[1]);
    coords[i] = {static_cast<int>(keys[i] % bx), static_cast<int>((keys[i] / bx) % by), static_cast<int>(keys[i] / (bx * by))};
  }
  Mesher mesher(grid, lat, field, options, std::move(keys), std::move(coords));
  return mesher.run();
}

McResult marching_cubes_dense(const GridSpec& grid, std::span<const double> values, const McOptions& options) {
  validate_grid(grid);
  validate_options(options);
  const std::size_t px = static_cast<std::size_t>(grid.cells[0]) + 1, py = static_cast<std::size_t>(grid.cells[1]) + 1,
                    pz = static_cast<std::size_t>(grid.cells[2]) + 1;
  if (values.size() != px * py * pz)
    fail("dense values: expected " + std::to_string(px * py * pz) + " values, got " + std::to_string(values.size()));
  const Lattice lat(grid, options.block_cells);
  std::vector<LatticeIndex> blocks;
  for (int z = 0; z < lat.blocks[2]; ++z)
    for (int y = 0; y < lat.blocks[1]; ++y)
      for (int x = 0; x < lat.blocks[0]; ++x) blocks.push_back({x, y, z});
  const LatticeField field = [&](const LatticeIndex& first, const LatticeIndex& count, std::span<double> out) {
    std::size_t i = 0;
    for (int c = 0; c < count[2]; ++c)
      for (int b = 0; b < count[1]; ++b)
        for (int a = 0; a < count[0]; ++a)
          out[i++] = values[static_cast<std::size_t>(first[0] + a) +
                            px * (static_cast<std::size_t>(first[1] + b) + py * static_cast<std::size_t>(first[2] + c))];
  };
  return marching_cubes(grid, blocks, field, options);
}

std::vector<LatticeIndex> blocks_near_points(const GridSpec& grid, const Eigen::Matrix3Xd& points, double radius, int block_cells) {
  validate_grid(grid);
  if (block_cells < 1 || block_cells > kMaxBlockCells) fail("block_cells must be in [1, 1024]");
  if (!(radius >= 0.0) || !std::isfinite(radius)) fail("blocks_near_points: radius must be finite and >= 0");
  if (!points.allFinite()) fail("blocks_near_points: points must be finite");
  const Lattice lat(grid, block_cells);
  const auto nblocks = static_cast<std::uint64_t>(lat.blocks[0] * lat.blocks[1] * lat.blocks[2]);
  std::vector<std::uint64_t> keys;
  std::vector<std::uint8_t> mark;
  const bool use_mark = nblocks <= (std::uint64_t{1} << 27);
  if (use_mark) mark.assign(nblocks, 0);
  for (Eigen::Index j = 0; j < points.cols(); ++j) {
    std::array<std::int64_t, 3> lo{}, hi{};
    bool empty = false;
    for (std::size_t a = 0; a < 3; ++a) {
      const double l = std::floor((points(static_cast<Eigen::Index>(a), j) - radius - grid.origin[static_cast<Eigen::Index>(a)]) / grid.cell_size);
      const double u = std::floor((points(static_cast<Eigen::Index>(a), j) + radius - grid.origin[static_cast<Eigen::Index>(a)]) / grid.cell_size);
      const double top = static_cast<double>(lat.cells[a] - 1);
      if (u < 0.0 || l > top) {
        empty = true;
        break;
      }
      lo[a] = static_cast<std::int64_t>(std::max(l, 0.0)) / lat.bc;
      hi[a] = static_cast<std::int64_t>(std::min(u, top)) / lat.bc;
    }
    if (empty) continue;
    for (std::int64_t z = lo[2]; z <= hi[2]; ++z)
      for (std::int64_t y = lo[1]; y <= hi[1]; ++y)
        for (std::int64_t x = lo[0]; x <= hi[0]; ++x) {
          const std::uint64_t key = lat.block_key(x, y, z);
          if (use_mark) {
            mark[key] = 1;
          } else {
            keys.push_back(key);
          }
        }
  }
  if (use_mark) {
    for (std::uint64_t k = 0; k < nblocks; ++k)
      if (mark[k]) keys.push_back(k);
  } else {
    std::sort(keys.begin(), keys.end());
    keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  }
  std::vector<LatticeIndex> out(keys.size());
  const auto bx = static_cast<std::uint64_t>(lat.blocks[0]), by = static_cast<std::uint64_t>(lat.blocks[1]);
  for (std::size_t i = 0; i < keys.size(); ++i)
    out[i] = {static_cast<int>(keys[i] % bx), static_cast<int>((keys[i] / bx) % by), static_cast<int>(keys[i] / (bx * by))};
  return out;
}

}  // namespace tessera
