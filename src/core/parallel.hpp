#pragma once
// Private helper shared by the stages: run a body under a oneTBB arena of a given size.
// Per-point work writes preallocated slots, so results never depend on the thread count.

#include <tbb/task_arena.h>

#include <thread>

namespace tessera::detail {

/// 0 → all hardware threads.
inline int resolve_threads(int threads) {
  if (threads > 0) return threads;
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(hw);
}

template <class F>
void with_threads(int threads, F&& body) {
  tbb::task_arena arena(resolve_threads(threads));
  arena.execute(body);
}

}  // namespace tessera::detail
