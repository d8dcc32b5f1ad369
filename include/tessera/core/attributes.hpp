#pragma once
// Named per-element scalar attributes (per point of a cloud, per vertex of a mesh).

#include <map>
#include <string>
#include <vector>

namespace tessera {

/// Name → one value per element. Ordered by name so files and reports are deterministic.
/// Integer-valued attributes (e.g. `status`) are stored as exact doubles.
using Attributes = std::map<std::string, std::vector<double>>;

}  // namespace tessera
