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
/// a value is exp(−γ d²) within the cut-off radius and exactly 0 beyond it, stored as Value
/// (double, or float when the stopping tolerance allows it: see svdd.hpp).
template <class Value>
struct KernelRow {
  std::vector<std::array<std::uint32_t, 2>> runs;
  std::vector<Value> value;
  std::size_t nonzeros = 0;
};

/// r_c = sqrt(ln(1/tol)/γ): exp(−γ r²) < tol beyond it.
double cutoff_radius(double gamma, double kernel_tolerance);

/// exp(x) for x ∈ [−700, 0] without a libm call, written so that a loop over an array
/// vectorises (range reduction x = k ln2 + r with |r| ≤ ln2/2, degree-13 Taylor polynomial of
/// e^r, 2^k built in the exponent bits). Relative error to std::exp ≤ 1e-15 (a few ulp;
/// tests/kernel checks it). Outside [−700, 0] the result is meaningless.
double exp_nonpositive(double x);

/// In place over v[0, n): a squared distance d² becomes exp(−γ d²) (exp_nonpositive) when
/// d² ≤ cut_sq and exactly 0 otherwise; needs 0 ≤ d² and γ·cut_sq ≤ 700. Returns the number
/// of entries with d² ≤ cut_sq.
std::size_t gaussian_from_dist_sq(double* v, std::size_t n, double gamma, double cut_sq);

}  // namespace detail
}  // namespace tessera
