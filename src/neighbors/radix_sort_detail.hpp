// One pass of a parallel stable LSD radix sort, shared by the Morton order (knn_index.cpp)
// and the grid's cell sort (grid_knn.cpp).
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace tessera::detail {

/// Moves the n entries (key_in[i], rank_in[i]) to key_out/rank_out ordered by the digit
/// (key >> shift) & (2^kDigitBits − 1), equal digits in input order (stable), so a sequence
/// of passes over increasing shifts sorts by key, then by input order. rank_in == nullptr
/// stands for the identity (the first pass). Fixed chunks each count their digits, a chunk's
/// buckets are laid out chunk after chunk within each bucket, and every chunk scatters in
/// order: the output is the same for any thread count. Runs in the caller's arena; the
/// outputs must not alias the inputs.
template <int kDigitBits, class Key>
void stable_radix_pass(const Key* key_in, const std::uint32_t* rank_in, Key* key_out, std::uint32_t* rank_out,
                       std::size_t n, int shift) {
  constexpr std::size_t kBuckets = std::size_t{1} << kDigitBits;
  constexpr std::size_t kChunk = 32768;
  const std::size_t chunks = (n + kChunk - 1) / kChunk;
  std::vector<std::uint32_t> offset(chunks * kBuckets);
  auto digit = [shift](Key k) { return static_cast<std::size_t>(k >> shift) & (kBuckets - 1); };
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t c = r.begin(); c != r.end(); ++c) {
      std::uint32_t* count = offset.data() + c * kBuckets;
      for (std::size_t i = c * kChunk, end = std::min(n, i + kChunk); i < end; ++i) ++count[digit(key_in[i])];
    }
  });
  std::uint32_t total = 0;
  for (std::size_t b = 0; b < kBuckets; ++b) {
    for (std::size_t c = 0; c < chunks; ++c) {
      const std::uint32_t count = offset[c * kBuckets + b];
      offset[c * kBuckets + b] = total;
      total += count;
    }
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t c = r.begin(); c != r.end(); ++c) {
      std::uint32_t* at = offset.data() + c * kBuckets;
      for (std::size_t i = c * kChunk, end = std::min(n, i + kChunk); i < end; ++i) {
        const std::uint32_t to = at[digit(key_in[i])]++;
        key_out[to] = key_in[i];
        rank_out[to] = rank_in != nullptr ? rank_in[i] : static_cast<std::uint32_t>(i);
      }
    }
  });
}

}  // namespace tessera::detail
