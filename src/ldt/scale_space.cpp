// The scale-space pass of reconstruct_ldt (see scale_space.hpp).

#include "ldt/scale_space.hpp"

#include <Eigen/Eigenvalues>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "core/parallel.hpp"
#include "tessera/neighbors/knn_index.hpp"

namespace tessera::detail {

namespace {

template <class F>
void parallel_points(std::size_t n, F&& body) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 512),
                    [&](const tbb::blocked_range<std::size_t>& r) { body(r.begin(), r.end()); });
}

}  // namespace

Eigen::Matrix3Xd smooth_positions(const Eigen::Matrix3Xd& input, const LdtOptions& options) {
  const std::size_t n = static_cast<std::size_t>(input.cols());
  Eigen::Matrix3Xd cur = input, next(3, input.cols());
  detail::with_threads(options.threads, [&] {
    const KnnIndex index(input);
    const KnnGraph g = knn_graph(index, {.k = std::min(options.smoothing_neighbors, n - 1), .threads = options.threads});
    const std::size_t k = g.k;
    for (int it = 0; it < options.smoothing_iterations; ++it) {
      parallel_points(n, [&](std::size_t lo, std::size_t hi) {
        for (std::size_t p = lo; p < hi; ++p) {
          const auto pi = static_cast<Eigen::Index>(p);
          Eigen::Vector3d c = cur.col(pi);
          for (std::size_t j = 0; j < k; ++j) c += cur.col(g.indices[p * k + j]);
          c /= static_cast<double>(k + 1);
          Eigen::Matrix3d cov = (cur.col(pi) - c) * (cur.col(pi) - c).transpose();
          for (std::size_t j = 0; j < k; ++j) {
            const Eigen::Vector3d d = cur.col(g.indices[p * k + j]) - c;
            cov += d * d.transpose();
          }
          Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
          es.computeDirect(cov);
          const Eigen::Vector3d nrm = es.eigenvectors().col(0);
          const Eigen::Vector3d x = cur.col(pi);
          next.col(pi) = std::isfinite(nrm.squaredNorm()) ? Eigen::Vector3d(x - (x - c).dot(nrm) * nrm) : x;
        }
      });
      cur.swap(next);
    }
  });
  return cur;
}

}  // namespace tessera::detail
