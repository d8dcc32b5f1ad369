#pragma once
// Private pieces of the SVDD solver shared with the model and the reconstruction.

#include <cstdint>
#include <vector>

namespace tessera {
class KnnIndex;
namespace detail {

/// One truncated kernel row: the neighbours within the cut-off radius (self included),
/// ascending by distance, and their kernel values exp(−γ d²).
struct KernelRow {
  std::vector<std::uint32_t> index;
  std::vector<double> value;
};

/// r_c = sqrt(ln(1/tol)/γ): exp(−γ r²) < tol beyond it.
double cutoff_radius(double gamma, double kernel_tolerance);

void compute_row(const KnnIndex& index, std::uint32_t i, double gamma, double cutoff, KernelRow& row,
                 std::vector<double>& dist_sq_scratch);

}  // namespace detail
}  // namespace tessera
