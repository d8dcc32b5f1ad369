#pragma once
// Progress reporting. The library never prints: long stages call an optional callback
// that the caller (the CLI) turns into a bar, log lines or nothing.

#include <functional>
#include <string_view>

namespace tessera {

/// Called with a stage name ("read", "knn", "normals", ...) and the completed fraction
/// in [0, 1]. A stage reports 0 when it starts and 1 when it ends. May be called from
/// the calling thread only (never concurrently). Return value ignored.
using ProgressCallback = std::function<void(std::string_view stage, double fraction)>;

/// Calls `cb(stage, fraction)` when cb is set.
inline void report(const ProgressCallback& cb, std::string_view stage, double fraction) {
  if (cb) cb(stage, fraction);
}

}  // namespace tessera
