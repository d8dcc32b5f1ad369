#pragma once
// The kernel-miniball branch of `tessera reconstruct --method kernel`. reconstruct.cpp owns
// the command (reading the input, --method, writing the output); this file adds the kernel
// method's options and runs it.

#include <memory>
#include <nlohmann/json.hpp>

#include "cli.hpp"
#include "tessera/core/point_cloud.hpp"
#include "tessera/core/triangle_mesh.hpp"

namespace tessera::cli {

struct KernelCliOptions;  // defined in reconstruct_kernel.cpp

/// Adds --gamma, --spacing-factor, --C, --outlier-fraction, --resolution, --save-weights...
std::shared_ptr<KernelCliOptions> add_kernel_options(CLI::App& sub);

struct MethodOutput {
  TriangleMesh mesh;
  nlohmann::json summary;  ///< resolved parameters and counts, merged into the command's JSON
};

/// Runs the kernel method on `cloud` (throws tessera::Error on bad parameters).
MethodOutput run_kernel_method(const KernelCliOptions& options, const PointCloud& cloud, const GlobalOptions& global,
                               Progress& progress);

}  // namespace tessera::cli
