#pragma once
// Private pieces of the SVDD solver shared with the model and the reconstruction.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace tessera {
class KnnIndex;
namespace detail {

/// One truncated kernel row of the solver, over variables in its internal order: contiguous
/// runs [begin, end) of variables and one value per variable of each run, concatenated;
/// a value is exp(−γ d²) within the cut-off radius and exactly 0 beyond it.
struct KernelRow {
  std::vector<std::array<std::uint32_t, 2>> runs;
  std::vector<double> value;
  std::size_t nonzeros = 0;
};

/// r_c = sqrt(ln(1/tol)/γ): exp(−γ r²) < tol beyond it.
double cutoff_radius(double gamma, double kernel_tolerance);

}  // namespace detail
}  // namespace tessera
