#pragma once
// Private helper shared by the stages: a union–find that threads may unite in concurrently.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "core/parallel.hpp"

namespace tessera::detail {

/// Union–find shared by threads. A root is only ever hooked (by compare-and-swap) under a
/// smaller index, so every set's root is its lowest member whatever order the unions run
/// in: partition and roots do not depend on the thread count.
/// `threads` as with_threads() takes it, or -1: run in the caller's task arena (inside a
/// stage that already runs under with_threads()).
class ConcurrentSets {
 public:
  ConcurrentSets(std::size_t n, int threads) : parent_(n) {
    run(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) parent_[i] = static_cast<std::uint32_t>(i);
      });
    });
  }
  std::uint32_t find(std::uint32_t x) {
    for (;;) {
      const std::uint32_t p = at(x).load(std::memory_order_relaxed);
      if (p == x) return x;
      const std::uint32_t g = at(p).load(std::memory_order_relaxed);
      if (g == p) return p;
      // Path halving: g stays an ancestor of x for good (roots get hooked, never unhooked).
      at(x).store(g, std::memory_order_relaxed);
      x = g;
    }
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    for (;;) {
      a = find(a);
      b = find(b);
      if (a == b) return;
      if (a < b) std::swap(a, b);
      std::uint32_t expected = a;
      if (at(a).compare_exchange_weak(expected, b, std::memory_order_relaxed)) return;
    }
  }
  /// Each point's root (its set's lowest member); call after all unions. Consumes the sets:
  /// the roots are written over the parents (a root is an ancestor, so finds running
  /// beside the writes stay right) instead of into a second array of n.
  std::vector<std::uint32_t> roots(int threads) && {
    run(threads, [&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, parent_.size(), 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const std::uint32_t root = find(static_cast<std::uint32_t>(i));
          at(static_cast<std::uint32_t>(i)).store(root, std::memory_order_relaxed);
        }
      });
    });
    return std::move(parent_);
  }

 private:
  template <class F>
  static void run(int threads, F&& body) {
    if (threads < 0) {
      body();
    } else {
      with_threads(threads, body);
    }
  }
  std::atomic_ref<std::uint32_t> at(std::uint32_t i) { return std::atomic_ref<std::uint32_t>(parent_[i]); }
  std::vector<std::uint32_t> parent_;
};

}  // namespace tessera::detail
