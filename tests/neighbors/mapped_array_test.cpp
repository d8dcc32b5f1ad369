// MappedArray (the LDT candidate stage's per-block rows): appends keep every entry through
// the growth of the mapping, moves hand the storage over, release empties it.

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <utility>
#include <vector>

#include "neighbors/grid_knn_detail.hpp"

namespace tessera {
namespace {

TEST(MappedArray, AppendsSurviveGrowthAndEqualAVector) {
  // Seed 20261215: chunk lengths 0..40, from an empty array and from a small reservation
  // (several mremap growths past page boundaries either way).
  for (const std::size_t reserved : {std::size_t{0}, std::size_t{10}}) {
    std::mt19937 rng(20261215);
    std::uniform_int_distribution<std::uint32_t> len(0, 40), value(0, 0xffffffffu);
    detail::MappedArray<std::uint32_t> a;
    if (reserved > 0) a.reserve(reserved);
    std::vector<std::uint32_t> oracle, chunk;
    for (int round = 0; round < 3000; ++round) {
      chunk.resize(len(rng));
      for (auto& v : chunk) v = value(rng);
      a.append(chunk.data(), chunk.size());
      oracle.insert(oracle.end(), chunk.begin(), chunk.end());
      ASSERT_EQ(a.size(), oracle.size());
    }
    ASSERT_GT(oracle.size(), 4096u);  // grew over several pages
    EXPECT_EQ(std::vector<std::uint32_t>(a.data(), a.data() + a.size()), oracle);

    detail::MappedArray<std::uint32_t> b(std::move(a));
    EXPECT_EQ(a.size(), 0u);
    EXPECT_EQ(a.data(), nullptr);
    EXPECT_EQ(std::vector<std::uint32_t>(b.data(), b.data() + b.size()), oracle);
    detail::MappedArray<std::uint32_t> c;
    const std::uint32_t one = 7;
    c.append(&one, 1);
    c = std::move(b);  // frees c's own mapping, takes b's
    EXPECT_EQ(std::vector<std::uint32_t>(c.data(), c.data() + c.size()), oracle);
    c.release();
    EXPECT_EQ(c.size(), 0u);
    EXPECT_EQ(c.data(), nullptr);
    c.append(&one, 1);  // usable again after release
    ASSERT_EQ(c.size(), 1u);
    EXPECT_EQ(c.data()[0], 7u);
  }
}

TEST(MappedArray, ReleaseUnusedKeepsTheEntriesAndTheCapacity) {
  // A large first reservation (faulted in whole), filled to a third across page boundaries:
  // handing back the pages past size() keeps every entry, and appends after it (into pages
  // handed back, then past the reservation) still equal a vector's.
  detail::MappedArray<std::uint32_t> a;
  a.reserve(30000);
  std::vector<std::uint32_t> oracle;
  for (std::uint32_t v = 0; v < 10001; ++v) oracle.push_back(v * 2654435761u);
  a.append(oracle.data(), oracle.size());
  a.release_unused();
  ASSERT_EQ(a.size(), oracle.size());
  EXPECT_EQ(std::vector<std::uint32_t>(a.data(), a.data() + a.size()), oracle);
  std::vector<std::uint32_t> more(25000);
  for (std::size_t i = 0; i < more.size(); ++i) more[i] = static_cast<std::uint32_t>(i) ^ 0x9e3779b9u;
  a.append(more.data(), more.size());
  oracle.insert(oracle.end(), more.begin(), more.end());
  EXPECT_EQ(std::vector<std::uint32_t>(a.data(), a.data() + a.size()), oracle);
  // Written in place at tail(), a part committed: the same as appending that part.
  std::uint32_t* at = a.tail(5000);
  for (std::uint32_t i = 0; i < 5000; ++i) at[i] = i * 7u;
  a.commit(3000);
  for (std::uint32_t i = 0; i < 3000; ++i) oracle.push_back(i * 7u);
  EXPECT_EQ(std::vector<std::uint32_t>(a.data(), a.data() + a.size()), oracle);
  detail::MappedArray<std::uint32_t> heap(false);  // not mapped: nothing to hand back
  heap.append(more.data(), 5);
  heap.release_unused();
  EXPECT_EQ(std::vector<std::uint32_t>(heap.data(), heap.data() + heap.size()),
            std::vector<std::uint32_t>(more.begin(), more.begin() + 5));
}

TEST(MappedArray, EmptyAppendsAllocateNothing) {
  detail::MappedArray<double> a;
  a.append(nullptr, 0);
  EXPECT_EQ(a.size(), 0u);
  EXPECT_EQ(a.data(), nullptr);
}

}  // namespace
}  // namespace tessera
