// Normal orientation (DESIGN.md §1; Hoppe, DeRose, Duchamp, McDonald, Stuetzle 1992, §3.3):
// propagate a sign along a minimum spanning tree of the symmetrised kNN graph, one root per
// connected component, then turn each component outward by a global vote.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <string>

#include "core/parallel.hpp"
#include "normals/normals_detail.hpp"
#include "tessera/core/error.hpp"
#include "tessera/neighbors/graph.hpp"

namespace tessera {

namespace {

// Union–find with path halving and union by size; merges are applied in a fixed order by
// the caller, so the resulting forest is deterministic.
class DisjointSets {
 public:
  explicit DisjointSets(std::size_t n) : parent_(n), size_(n, 1) { std::iota(parent_.begin(), parent_.end(), 0u); }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  bool unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    if (size_[a] < size_[b] || (size_[a] == size_[b] && a > b)) std::swap(a, b);
    parent_[b] = a;
    size_[a] += size_[b];
    return true;
  }
  std::uint32_t size_of(std::uint32_t x) { return size_[find(x)]; }

 private:
  std::vector<std::uint32_t> parent_;
  std::vector<std::uint32_t> size_;
};

// |n_i·ê|·|n_j·ê|: near 1 when the edge runs along both normals (two facing sheets),
// near 0 when it lies in both tangent planes (a walk along one surface).
double normal_alignment(const Eigen::Vector3d& pi, const Eigen::Vector3d& pj, const Eigen::Vector3d& ni,
                        const Eigen::Vector3d& nj) {
  const Eigen::Vector3d e = pj - pi;
  const double len_sq = e.squaredNorm();
  if (!(len_sq > 0.0)) return 0.0;
  return std::abs(ni.dot(e)) * std::abs(nj.dot(e)) / len_sq;
}

// A component's flux must exceed this share of Σ|terms| to count as an inside/outside vote.
constexpr double kMinFluxShare = 0.05;

// A cluster of disagreeing edges' endpoints at least this large (and ≥ 2k) is a seam.
constexpr std::size_t kMinSeamPoints = 24;
// ... and at least this × √(component size): a Möbius seam runs across the whole strip, so
// it grows like the strip's width in samples (∝ √n at a fixed aspect ratio: 200–280 points
// on a 20k-point strip, 4–6× this bound), while a cluster left by a scan's registration
// error stays a fixed size as the scan gets denser (46 points on the 71k-point srb_dc_scan,
// a third of this bound).
constexpr double kMinSeamSqrtShare = 0.5;
// Seam edges lie in both tangent planes: |n_i·ê|·|n_j·ê| below this.
constexpr double kSeamMaxAlignment = 0.05;

constexpr int kRepairSweeps = 8;

// Filter-Kruskal's first round sorts about this many edges per point (a surface's spanning
// tree has one per point; the lightest two per point leave few trees to join).
constexpr std::size_t kLightEdgesPerPoint = 2;

void repair_signs(const Eigen::Matrix3Xd& positions, const Eigen::Matrix3Xd& normals, const UndirectedEdges& edges,
                  int threads, std::vector<std::int8_t>& sign) {
  const std::size_t n = sign.size();
  std::vector<std::uint32_t> offset(n + 1, 0);
  for (std::size_t e = 0; e < edges.size(); ++e) {
    ++offset[edges.u[e] + 1];
    ++offset[edges.v[e] + 1];
  }
  for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
  std::vector<std::uint32_t> adj(offset[n]);
  std::vector<float> dot(offset[n]);
  {
    // Only the scatter into the adjacency is sequential; every graph edge then votes,
    // discounted by how far it leaves the tangent planes (so a point whose own edges were
    // all dropped is still repaired by its neighbours), computed in parallel per adjacency
    // entry straight into place (no per-edge array: less memory at the orientation's peak).
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::size_t e = 0; e < edges.size(); ++e) {
      const std::uint32_t u = edges.u[e], v = edges.v[e];
      adj[fill[u]++] = v;
      adj[fill[v]++] = u;
    }
    detail::with_threads(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          for (std::uint32_t a = offset[i]; a < offset[i + 1]; ++a) {
            // Evaluated as for the edge (u < v), so both entries get the same value.
            const auto ii = static_cast<std::uint32_t>(i);
            const std::uint32_t u = std::min(ii, adj[a]), v = std::max(ii, adj[a]);
            const Eigen::Vector3d nu = normals.col(u), nv = normals.col(v);
            const double align = normal_alignment(positions.col(u), positions.col(v), nu, nv);
            dot[a] = static_cast<float>(nu.dot(nv) * (1.0 - align));
          }
        }
      });
    });
  }
  std::vector<std::int8_t> next(n);
  for (int sweep = 0; sweep < kRepairSweeps; ++sweep) {
    std::size_t changed = 0;
    detail::with_threads(threads, [&] {
      changed = tbb::parallel_reduce(
          tbb::blocked_range<std::size_t>(0, n, 4096), std::size_t{0},
          [&](const tbb::blocked_range<std::size_t>& r, std::size_t acc) {
            for (std::size_t i = r.begin(); i != r.end(); ++i) {
              double vote = 0.0;
              for (std::uint32_t a = offset[i]; a < offset[i + 1]; ++a) vote += sign[adj[a]] * static_cast<double>(dot[a]);
              const double mine = sign[i] * vote;
              next[i] = mine < 0.0 ? static_cast<std::int8_t>(-sign[i]) : sign[i];
              acc += next[i] != sign[i] ? 1 : 0;
            }
            return acc;
          },
          std::plus<>());
    });
    sign.swap(next);
    if (changed == 0) break;
  }
}

// Pieces = components of the agreeing kept edges. Every kept edge between two pieces
// disagrees. Pieces other than the largest are visited by size (descending, ties by lowest
// point index) and flipped when the |n·n|-weighted vote of their boundary edges under the
// current signs is negative; sequential, so deterministic. A Möbius seam does not separate
// the strip, so it survives this and is reported in step 7.
std::size_t repair_patches(const Eigen::Matrix3Xd& normals, const UndirectedEdges& edges,
                           const std::vector<std::uint8_t>& kept, int threads, std::vector<std::int8_t>& sign) {
  const std::size_t n = sign.size();
  const std::size_t m = edges.size();
  std::size_t flipped_patches = 0;
  std::vector<float> dot(m, 0.0f);  // n_u·n_v of kept edges (parallel; the unions are sequential)
  detail::with_threads(threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t e = r.begin(); e != r.end(); ++e) {
        if (kept[e]) dot[e] = static_cast<float>(normals.col(edges.u[e]).dot(normals.col(edges.v[e])));
      }
    });
  });
  for (int pass = 0; pass < 2; ++pass) {
    DisjointSets pieces(n);
    for (std::size_t e = 0; e < m; ++e) {
      if (!kept[e]) continue;
      const std::uint32_t u = edges.u[e], v = edges.v[e];
      if (sign[u] * sign[v] * dot[e] > 0.0f) pieces.unite(u, v);
    }
    std::vector<std::uint32_t> root(n);
    for (std::uint32_t i = 0; i < n; ++i) root[i] = pieces.find(i);
    // Boundary edges per piece (CSR over piece roots).
    std::vector<std::uint32_t> offset(n + 1, 0);
    for (std::size_t e = 0; e < m; ++e) {
      if (!kept[e] || root[edges.u[e]] == root[edges.v[e]]) continue;
      ++offset[root[edges.u[e]] + 1];
      ++offset[root[edges.v[e]] + 1];
    }
    if (offset == std::vector<std::uint32_t>(n + 1, 0)) break;
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    std::vector<std::uint32_t> boundary(offset[n]);
    {
      std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
      for (std::size_t e = 0; e < m; ++e) {
        if (!kept[e] || root[edges.u[e]] == root[edges.v[e]]) continue;
        boundary[fill[root[edges.u[e]]]++] = static_cast<std::uint32_t>(e);
        boundary[fill[root[edges.v[e]]]++] = static_cast<std::uint32_t>(e);
      }
    }
    std::vector<std::uint32_t> order;  // piece roots with a boundary, lowest member first
    std::vector<std::uint8_t> seen(n, 0);
    for (std::uint32_t i = 0; i < n; ++i) {
      if (seen[root[i]] || offset[root[i] + 1] == offset[root[i]]) continue;
      seen[root[i]] = 1;
      order.push_back(root[i]);
    }
    std::stable_sort(order.begin(), order.end(),
                     [&](std::uint32_t a, std::uint32_t b) { return pieces.size_of(a) > pieces.size_of(b); });
    std::vector<std::uint8_t> flip(n, 0);
    std::size_t flips_this_pass = 0;
    // The largest piece anchors its component; the others may flip.
    for (std::size_t o = 1; o < order.size(); ++o) {
      const std::uint32_t r = order[o];
      double vote = 0.0;
      for (std::uint32_t a = offset[r]; a < offset[r + 1]; ++a) {
        const std::uint32_t e = boundary[a];
        const std::uint32_t u = edges.u[e], v = edges.v[e];
        const double su = sign[u] * (flip[root[u]] ? -1 : 1), sv = sign[v] * (flip[root[v]] ? -1 : 1);
        vote += su * sv * static_cast<double>(dot[e]);
      }
      if (vote < 0.0) {
        flip[r] = 1;
        ++flips_this_pass;
      }
    }
    if (flips_this_pass == 0) break;
    for (std::uint32_t i = 0; i < n; ++i) {
      if (flip[root[i]]) sign[i] = static_cast<std::int8_t>(-sign[i]);
    }
    flipped_patches += flips_this_pass;
  }
  return flipped_patches;
}

struct BridgeCandidate {
  double dist_sq;
  std::uint32_t u, v;
  bool operator<(const BridgeCandidate& o) const {
    return dist_sq != o.dist_sq ? dist_sq < o.dist_sq : (u != o.u ? u < o.u : v < o.v);
  }
};

// Joins spanning-forest components through their closest tangential pairs. Each point of a
// component other than the largest looks at its 2k + 1 nearest points and proposes, per
// foreign component, the nearest one within bridge_factor × its k-th-neighbour distance.
// Proposals are merged Kruskal-style by (distance, u, v), so the result is deterministic.
std::size_t bridge_components(const PointCloud& cloud, const Eigen::Matrix3Xd& normals, const KnnGraph& graph,
                              const OrientOptions& options, DisjointSets& sets, std::vector<std::uint32_t>& tree_u,
                              std::vector<std::uint32_t>& tree_v) {
  const std::size_t n = cloud.size();
  const std::size_t stride = graph.k;
  const std::size_t k = std::min(options.k, stride);
  if (k == 0) return 0;
  std::vector<std::uint32_t> label(n);
  std::uint32_t largest = 0;
  for (std::uint32_t i = 0; i < n; ++i) {
    label[i] = sets.find(i);
    if (sets.size_of(i) > sets.size_of(largest) || (sets.size_of(i) == sets.size_of(largest) && label[i] < label[largest])) {
      largest = i;
    }
  }
  const std::uint32_t largest_label = label[largest];
  const KnnIndex index(cloud.positions);
  const std::size_t kb = std::min(n, 2 * k + 2);
  std::vector<std::vector<BridgeCandidate>> proposals(n);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<std::uint32_t> idx, seen;
      std::vector<double> d2;
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        if (label[i] == largest_label) continue;
        const Eigen::Vector3d pi = cloud.positions.col(static_cast<Eigen::Index>(i));
        const Eigen::Vector3d ni = normals.col(static_cast<Eigen::Index>(i));
        const double reach = options.bridge_factor * std::sqrt(static_cast<double>(graph.dist_sq[i * stride + k - 1]));
        const double reach_sq = reach * reach;
        index.knn(pi, kb, idx, d2);
        seen.clear();
        for (std::size_t t = 0; t < idx.size() && d2[t] <= reach_sq; ++t) {
          const std::uint32_t j = idx[t];
          const std::uint32_t lj = label[j];
          if (lj == label[i] || std::find(seen.begin(), seen.end(), lj) != seen.end()) continue;
          const Eigen::Vector3d pj = cloud.positions.col(static_cast<Eigen::Index>(j));
          const Eigen::Vector3d nj = normals.col(static_cast<Eigen::Index>(j));
          if (normal_alignment(pi, pj, ni, nj) > options.max_normal_alignment) continue;
          seen.push_back(lj);
          const auto ii = static_cast<std::uint32_t>(i);
          proposals[i].push_back({d2[t], std::min(ii, j), std::max(ii, j)});
        }
      }
    });
  });
  std::vector<BridgeCandidate> all;
  for (auto& p : proposals) all.insert(all.end(), p.begin(), p.end());
  std::sort(all.begin(), all.end());
  std::size_t bridges = 0;
  for (const auto& b : all) {
    if (sets.unite(b.u, b.v)) {
      tree_u.push_back(b.u);
      tree_v.push_back(b.v);
      ++bridges;
    }
  }
  return bridges;
}

}  // namespace

namespace detail {

// Sorts Kruskal keys (float weight bits << 32 | edge index; dropped edges all ones) and
// drops the dropped ones: the kept keys are packed in edge order, then sorted by a stable
// LSD radix sort on the 32 weight bits only (11-bit digits; a digit all keys share is
// skipped). Stable on edge order = the same order as a full sort of the 64-bit keys, so the
// spanning tree is the one std::sort would give, for any thread count.
void sort_edge_keys(std::vector<std::uint64_t>& keys, int threads) {
  constexpr std::uint64_t kDropped = std::numeric_limits<std::uint64_t>::max();
  keys.erase(std::remove(keys.begin(), keys.end(), kDropped), keys.end());
  const std::size_t m = keys.size();
  if (m < 2) return;
  constexpr int kBits = 11;
  constexpr std::size_t kBuckets = std::size_t{1} << kBits;
  constexpr std::size_t kChunks = 64;  // fixed: the layout does not depend on the thread count
  const std::size_t chunk = (m + kChunks - 1) / kChunks;
  std::vector<std::uint64_t> tmp(m);
  std::vector<std::size_t> hist(kChunks * kBuckets);
  for (int shift = 32; shift < 64; shift += kBits) {
    auto digit = [shift](std::uint64_t key) { return static_cast<std::size_t>((key >> shift) & (kBuckets - 1)); };
    std::fill(hist.begin(), hist.end(), 0);
    detail::with_threads(threads, [&] {
      tbb::parallel_for(std::size_t{0}, kChunks, [&](std::size_t c) {
        std::size_t* h = hist.data() + c * kBuckets;
        for (std::size_t t = c * chunk; t < std::min(m, (c + 1) * chunk); ++t) ++h[digit(keys[t])];
      });
    });
    // Exclusive prefix over (bucket, chunk): chunk c's keys of bucket b follow those of
    // chunks < c, which keeps the sort stable.
    std::size_t total = 0;
    bool one_bucket = false;
    for (std::size_t b = 0; b < kBuckets; ++b) {
      std::size_t in_bucket = 0;
      for (std::size_t c = 0; c < kChunks; ++c) in_bucket += hist[c * kBuckets + b];
      if (in_bucket == m) one_bucket = true;
      for (std::size_t c = 0; c < kChunks; ++c) {
        const std::size_t count = hist[c * kBuckets + b];
        hist[c * kBuckets + b] = total;
        total += count;
      }
    }
    if (one_bucket) continue;
    detail::with_threads(threads, [&] {
      tbb::parallel_for(std::size_t{0}, kChunks, [&](std::size_t c) {
        std::size_t* h = hist.data() + c * kBuckets;
        for (std::size_t t = c * chunk; t < std::min(m, (c + 1) * chunk); ++t) tmp[h[digit(keys[t])]++] = keys[t];
      });
    });
    keys.swap(tmp);
  }
}

std::uint64_t light_edge_pivot(const std::vector<std::uint64_t>& keys, std::size_t wanted) {
  constexpr std::uint64_t kDropped = std::numeric_limits<std::uint64_t>::max();
  if (keys.size() <= wanted) return kDropped;
  // A fixed sample (every stride-th key, kDropped ones included: they sort last) gives a
  // pivot that depends only on the keys.
  const std::size_t stride = std::max<std::size_t>(1, keys.size() / 8192);
  std::vector<std::uint64_t> sample;
  sample.reserve(keys.size() / stride + 1);
  for (std::size_t t = 0; t < keys.size(); t += stride) sample.push_back(keys[t]);
  const double share = static_cast<double>(wanted) / static_cast<double>(keys.size());
  const auto at = std::min(sample.size() - 1, static_cast<std::size_t>(share * static_cast<double>(sample.size())));
  std::nth_element(sample.begin(), sample.begin() + static_cast<std::ptrdiff_t>(at), sample.end());
  return sample[at];
}

std::vector<std::uint64_t> split_light_edge_keys(std::vector<std::uint64_t>& keys, std::uint64_t pivot, int threads) {
  constexpr std::uint64_t kDropped = std::numeric_limits<std::uint64_t>::max();
  // Both halves keep the input (ascending edge) order that sort_edge_keys' stability relies
  // on: the light ones by a block-wise parallel compaction into a new (small) array, the
  // heavy ones compacted in place (no second full-size array at the orientation's peak).
  const std::size_t m = keys.size();
  constexpr std::size_t kBlock = 1 << 16;
  const std::size_t blocks = (m + kBlock - 1) / kBlock;
  std::vector<std::size_t> light_at(blocks + 1, 0);
  with_threads(threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t l = 0;
      for (std::size_t t = b * kBlock; t < std::min(m, (b + 1) * kBlock); ++t) l += keys[t] < pivot ? 1 : 0;
      light_at[b + 1] = l;
    });
  });
  for (std::size_t b = 0; b < blocks; ++b) light_at[b + 1] += light_at[b];
  std::vector<std::uint64_t> light(light_at[blocks]);
  with_threads(threads, [&] {
    tbb::parallel_for(std::size_t{0}, blocks, [&](std::size_t b) {
      std::size_t l = light_at[b];
      for (std::size_t t = b * kBlock; t < std::min(m, (b + 1) * kBlock); ++t) {
        if (keys[t] < pivot) light[l++] = keys[t];
      }
    });
  });
  std::size_t h = 0;
  for (std::size_t t = 0; t < m; ++t) {
    if (keys[t] >= pivot && keys[t] != kDropped) keys[h++] = keys[t];
  }
  keys.resize(h);
  return light;
}

Eigen::Matrix3Xd normalized_normals(const PointCloud& cloud, const char* what) {
  if (!cloud.has_normals()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": the cloud has no normals");
  }
  Eigen::Matrix3Xd out(3, cloud.normals.cols());
  for (Eigen::Index j = 0; j < cloud.normals.cols(); ++j) {
    const Eigen::Vector3d v = cloud.normals.col(j);
    const double len = v.norm();
    if (!std::isfinite(len) || !(len > 0.0)) {
      throw Error(ErrorCode::kInvalidArgument,
                  std::string(what) + ": normal of point " + std::to_string(j) + " is zero or not finite");
    }
    out.col(j) = v / len;
  }
  return out;
}

}  // namespace detail

OrientResult orient_normals_with_graph(const PointCloud& cloud, const KnnGraph& graph, const OrientOptions& options) {
  const std::size_t n = cloud.size();
  const Eigen::Matrix3Xd normals = detail::normalized_normals(cloud, "orient_normals");
  if (graph.size() != n) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: kNN graph has " + std::to_string(graph.size()) +
                                                 " rows for " + std::to_string(n) + " points");
  }
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: k must be at least 2, got " + std::to_string(options.k));
  }
  // The first k entries of each row are the k-nearest graph (KnnGraph's prefix property).
  const std::size_t stride = graph.k;
  const std::size_t k = std::min(options.k, stride);
  if (!(options.max_normal_alignment >= 0.0 && options.max_normal_alignment <= 1.0)) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: max_normal_alignment must be in [0, 1]");
  }
  if (!(options.bridge_factor >= 0.0) || !std::isfinite(options.bridge_factor)) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: bridge_factor must be finite and ≥ 0");
  }
  report(options.progress, "orient", 0.0);
  const Eigen::Matrix3Xd& pos = cloud.positions;
  auto col = [](const Eigen::Matrix3Xd& m, std::uint32_t i) { return m.col(static_cast<Eigen::Index>(i)); };

  OrientResult result;
  result.normals = normals;
  result.component.assign(n, 0);
  if (n == 0) {
    report(options.progress, "orient", 1.0);
    return result;
  }

  // 1. Symmetrised kNN graph, weights, and the sort order of the kept edges.
  const UndirectedEdges edges = symmetric_edges(graph, {.threads = options.threads, .k = k});
  const std::size_t m = edges.size();
  if (m >= std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: more than 2^32 graph edges");
  }
  constexpr std::uint64_t kDropped = std::numeric_limits<std::uint64_t>::max();
  std::vector<std::uint64_t> keys(m);
  std::vector<std::uint8_t> kept(m);
  detail::with_threads(options.threads, [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t e = r.begin(); e != r.end(); ++e) {
        const std::uint32_t u = edges.u[e], v = edges.v[e];
        const Eigen::Vector3d nu = col(normals, u), nv = col(normals, v);
        const double align = normal_alignment(col(pos, u), col(pos, v), nu, nv);
        kept[e] = align <= options.max_normal_alignment ? 1 : 0;
        // Hoppe's 1 − |n_i·n_j| plus the alignment penalty, so that walks along a sheet are
        // preferred to hops between sheets. Non-negative floats order like their bit patterns;
        // the edge index in the low bits breaks ties deterministically.
        const double w = std::max(0.0, 1.0 - std::abs(nu.dot(nv)) + align);
        keys[e] = kept[e] ? (std::uint64_t{std::bit_cast<std::uint32_t>(static_cast<float>(w))} << 32) | e
                          : kDropped;
      }
    });
  });
  // 2. Kruskal's minimum spanning forest over the kept edges, filtered (Osipov, Sanders,
  //    Singler 2009, "The filter-Kruskal minimum spanning tree algorithm"): only the
  //    lightest ~kLightEdgesPerPoint·n edges are sorted and scanned first; of the rest only
  //    those joining two different trees of that forest can still enter, so the others are
  //    dropped by one parallel test before the second sort. Kruskal would reject exactly
  //    those, so the forest is the one of the full sorted scan (same keys, same ties).
  DisjointSets sets(n);
  std::vector<std::uint32_t> tree_u, tree_v;
  tree_u.reserve(n);
  tree_v.reserve(n);
  auto kruskal = [&](const std::vector<std::uint64_t>& sorted) {
    for (std::size_t t = 0; t < sorted.size() && tree_u.size() + 1 < n; ++t) {
      const auto e = static_cast<std::size_t>(sorted[t] & 0xffffffffu);
      if (sets.unite(edges.u[e], edges.v[e])) {
        tree_u.push_back(edges.u[e]);
        tree_v.push_back(edges.v[e]);
      }
    }
  };
  {
    const std::uint64_t pivot = detail::light_edge_pivot(keys, kLightEdgesPerPoint * n);
    std::vector<std::uint64_t> light = detail::split_light_edge_keys(keys, pivot, options.threads);
    std::vector<std::uint64_t>& heavy = keys;
    detail::sort_edge_keys(light, options.threads);
    report(options.progress, "orient", 0.3);
    kruskal(light);
    std::vector<std::uint64_t>().swap(light);
    if (tree_u.size() + 1 < n && !heavy.empty()) {
      std::vector<std::uint32_t> root(n);
      for (std::uint32_t i = 0; i < n; ++i) root[i] = sets.find(i);
      detail::with_threads(options.threads, [&] {
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, heavy.size(), 8192), [&](const tbb::blocked_range<std::size_t>& r) {
          for (std::size_t t = r.begin(); t != r.end(); ++t) {
            const auto e = static_cast<std::size_t>(heavy[t] & 0xffffffffu);
            if (root[edges.u[e]] == root[edges.v[e]]) heavy[t] = kDropped;
          }
        });
      });
      detail::sort_edge_keys(heavy, options.threads);  // drops the kDropped ones
      kruskal(heavy);
    }
    std::vector<std::uint64_t>().swap(keys);
  }
  report(options.progress, "orient", 0.5);

  // 3. Bridge kNN components that continue one surface: the closest tangential pair
  //    between two components, when close relative to the local spacing.
  if (tree_u.size() + 1 < n && options.bridge_factor > 0.0) {
    result.bridges = bridge_components(cloud, normals, graph, options, sets, tree_u, tree_v);
  }
  report(options.progress, "orient", 0.6);

  // 4. Propagate signs from one root per component (the lowest index) along the tree:
  //    a child is flipped when its normal disagrees with its parent's (Hoppe §3.3).
  std::vector<std::int8_t> sign(n, 0);
  std::vector<std::uint32_t> comp_of(n, 0);
  std::vector<std::uint32_t> comp_root;
  {
    std::vector<std::uint32_t> offset(n + 1, 0), adj(2 * tree_u.size());
    for (std::size_t t = 0; t < tree_u.size(); ++t) {
      ++offset[tree_u[t] + 1];
      ++offset[tree_v[t] + 1];
    }
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::size_t t = 0; t < tree_u.size(); ++t) {
      adj[fill[tree_u[t]]++] = tree_v[t];
      adj[fill[tree_v[t]]++] = tree_u[t];
    }
    std::vector<std::uint32_t> queue;
    queue.reserve(n);
    for (std::uint32_t root = 0; root < n; ++root) {
      if (sign[root] != 0) continue;
      const auto c = static_cast<std::uint32_t>(comp_root.size());
      comp_root.push_back(root);
      sign[root] = 1;
      comp_of[root] = c;
      queue.clear();
      queue.push_back(root);
      for (std::size_t head = 0; head < queue.size(); ++head) {
        const std::uint32_t p = queue[head];
        const Eigen::Vector3d np = static_cast<double>(sign[p]) * col(normals, p);
        for (std::uint32_t a = offset[p]; a < offset[p + 1]; ++a) {
          const std::uint32_t q = adj[a];
          if (sign[q] != 0) continue;
          sign[q] = np.dot(col(normals, q)) < 0.0 ? -1 : 1;
          comp_of[q] = c;
          queue.push_back(q);
        }
      }
    }
  }
  report(options.progress, "orient", 0.7);

  // 4b. Local repair: a point whose graph edges, weighted by |n_i·n_j|, mostly disagree with
  //     it was reached through one bad tree edge (a noisy normal near 90°); flip it. Jacobi
  //     sweeps (all points read the previous signs) keep this independent of the thread
  //     count; a few sweeps suffice because wrong points are isolated.
  repair_signs(pos, normals, edges, options.threads, sign);
  // 4c. Patch repair: a patch reached through one bad tree edge is cut off from the rest by
  //     disagreeing edges only; flip it when they outweigh the agreeing ones.
  result.repaired_patches = repair_patches(normals, edges, kept, options.threads, sign);
  report(options.progress, "orient", 0.8);

  // 5. Outward vote per component. By the divergence theorem the flux ∮ n·(p − c) dA of a
  //    closed surface is 3·volume > 0 for outward normals; the area element of a sample is
  //    taken ∝ its squared k-th-neighbour distance so uneven density does not bias it.
  const std::size_t comps = comp_root.size();
  std::vector<Eigen::Vector3d> centroid(comps, Eigen::Vector3d::Zero());
  std::vector<std::size_t> count(comps, 0);
  for (std::size_t i = 0; i < n; ++i) {
    centroid[comp_of[i]] += col(pos, static_cast<std::uint32_t>(i));
    ++count[comp_of[i]];
  }
  for (std::size_t c = 0; c < comps; ++c) centroid[c] /= static_cast<double>(count[c]);
  std::vector<double> flux(comps, 0.0), flux_abs(comps, 0.0);
  std::vector<Eigen::Vector3d> mean_normal(comps, Eigen::Vector3d::Zero());
  for (std::size_t i = 0; i < n; ++i) {
    const auto ii = static_cast<std::uint32_t>(i);
    const std::uint32_t c = comp_of[i];
    const double area = k > 0 ? static_cast<double>(graph.dist_sq[i * stride + k - 1]) : 1.0;
    const Eigen::Vector3d ni = static_cast<double>(sign[i]) * col(normals, ii);
    const double f = area * ni.dot(col(pos, ii) - centroid[c]);
    flux[c] += f;
    flux_abs[c] += std::abs(f);
    mean_normal[c] += area * ni;
  }
  std::vector<std::int8_t> comp_flip(comps, 1);
  for (std::size_t c = 0; c < comps; ++c) {
    if (std::abs(flux[c]) > kMinFluxShare * flux_abs[c]) {
      comp_flip[c] = flux[c] < 0.0 ? -1 : 1;
    } else {
      // A flat open sheet has no inside: point the mean normal along + of its dominant axis.
      Eigen::Index axis = 0;
      mean_normal[c].cwiseAbs().maxCoeff(&axis);
      comp_flip[c] = mean_normal[c](axis) < 0.0 ? -1 : 1;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    sign[i] = static_cast<std::int8_t>(sign[i] * comp_flip[comp_of[i]]);
    if (sign[i] < 0) {
      result.normals.col(static_cast<Eigen::Index>(i)) *= -1.0;
      ++result.flipped;
    }
  }

  // 6. Component ids: by size, descending; ties by the lowest point index (= root order).
  std::vector<std::uint32_t> order(comps);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return count[a] > count[b]; });
  std::vector<std::uint32_t> rank(comps);
  for (std::uint32_t r = 0; r < comps; ++r) rank[order[r]] = r;
  for (std::size_t i = 0; i < n; ++i) result.component[i] = rank[comp_of[i]];
  result.components = comps;

  // 7. Consistency check: kept (tangential) graph edges whose oriented normals disagree.
  //    On an orientable surface the repair leaves few, scattered ones; a Möbius strip keeps
  //    a seam of them across its width that no choice of signs removes. The seam is found as
  //    the largest connected cluster of their endpoints (linked by bad or kept edges), which
  //    grows with the strip's width in samples while noise clusters stay a few points.
  std::vector<std::uint8_t> marked(n, 0);
  std::vector<std::uint8_t> bad_edge(m, 0);
  for (std::size_t e = 0; e < m; ++e) {
    if (!kept[e]) continue;
    const std::uint32_t u = edges.u[e], v = edges.v[e];
    if (comp_of[u] != comp_of[v]) continue;
    // Clear disagreement only (> 120°): a lone normal near 90° to its neighbours is noise.
    // And clearly tangential edges only: across a thin wall, correctly oriented normals are
    // antiparallel too, but such an edge leaves the tangent planes; a seam edge does not.
    const Eigen::Vector3d nu = result.normals.col(u), nv = result.normals.col(v);
    if (nu.dot(nv) < -0.5 && normal_alignment(pos.col(u), pos.col(v), nu, nv) < kSeamMaxAlignment) {
      bad_edge[e] = 1;
      marked[u] = marked[v] = 1;
      ++result.inconsistent_edges;
    }
  }
  std::vector<std::size_t> seam(comps, 0);
  if (result.inconsistent_edges > 0) {
    DisjointSets clusters(n);
    for (std::size_t e = 0; e < m; ++e) {
      if (bad_edge[e] || (kept[e] && marked[edges.u[e]] && marked[edges.v[e]])) clusters.unite(edges.u[e], edges.v[e]);
    }
    for (std::uint32_t i = 0; i < n; ++i) {
      if (marked[i]) seam[comp_of[i]] = std::max<std::size_t>(seam[comp_of[i]], clusters.size_of(i));
    }
  }
  for (std::size_t c = 0; c < comps; ++c) {
    const auto by_size = static_cast<std::size_t>(std::ceil(kMinSeamSqrtShare * std::sqrt(static_cast<double>(count[c]))));
    const std::size_t min_seam = std::max({kMinSeamPoints, 2 * k, by_size});
    result.largest_seam = std::max(result.largest_seam, seam[c]);
    if (seam[c] >= min_seam) result.non_orientable_components.push_back(rank[c]);
  }
  std::sort(result.non_orientable_components.begin(), result.non_orientable_components.end());
  result.orientable = result.non_orientable_components.empty();
  report(options.progress, "orient", 1.0);
  return result;
}

OrientResult orient_normals(const PointCloud& cloud, const OrientOptions& options) {
  if (options.k < 2) {
    throw Error(ErrorCode::kInvalidArgument, "orient_normals: k must be at least 2, got " + std::to_string(options.k));
  }
  validate(cloud, "orient_normals");
  detail::normalized_normals(cloud, "orient_normals");
  report(options.progress, "knn", 0.0);
  const KnnIndex index(cloud.positions);
  const KnnGraph graph = knn_graph(index, {.k = options.k, .threads = options.threads});
  report(options.progress, "knn", 1.0);
  return orient_normals_with_graph(cloud, graph, options);
}

}  // namespace tessera
