// Scan, compaction and radix sort against plain C++ on random data, including sizes that
// are not multiples of any workgroup or block size.
#include <algorithm>
#include <numeric>
#include <random>

#include "engine/core/error.hpp"
#include "engine/primitives/radix_sort.hpp"
#include "engine/primitives/scan.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using namespace splatpose::gpu;

namespace {

class Primitives : public testkit::DeviceTest {};

std::vector<std::uint32_t> random_u32(std::size_t n, std::uint32_t max, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<std::uint32_t> dist(0, max);
  std::vector<std::uint32_t> v(n);
  for (auto& x : v) x = dist(rng);
  return v;
}

const std::uint32_t kSizes[] = {1, 2, 255, 1000, 1024, 1025, 4097, 65537, 1048576 + 3, 3000001};

TEST_F(Primitives, ExclusiveScanMatchesCpp) {
  PrefixSum scan(ctx());
  for (std::uint32_t n : kSizes) {
    auto in = random_u32(n, 1000, n);
    Buffer a(ctx(), n * 4, "in"), b(ctx(), n * 4, "out"), total(ctx(), 4, "total");
    a.upload(in);
    Commands cmd(ctx());
    scan.record(cmd, a, b, n, &total);
    cmd.submit_and_wait();
    std::vector<std::uint32_t> expect(n);
    std::exclusive_scan(in.begin(), in.end(), expect.begin(), 0u);
    ASSERT_EQ(b.download<std::uint32_t>(n), expect) << "n = " << n;
    EXPECT_EQ(total.download<std::uint32_t>(1)[0], expect.back() + in.back()) << "n = " << n;
  }
}

// A sum past 32 bits saturates rather than wrapping, in the block scan and across blocks
// (the tile-intersection count must not wrap to a small number), and the offsets before
// the overflow stay exact.
TEST_F(Primitives, ExclusiveScanSaturatesInsteadOfWrapping) {
  PrefixSum scan(ctx());
  for (std::uint32_t n : {3u, 5000u, 3000001u}) {
    std::vector<std::uint32_t> in(n, 1500u);  // 3000001 x 1500 = 4.5e9 > 2^32
    if (n < 5000) in = {0xfffffff0u, 0x20u, 5u};
    if (n == 5000) in[4000] = 0xfffff000u;  // wraps in the second block
    Buffer a(ctx(), n * 4, "in"), b(ctx(), n * 4, "out"), total(ctx(), 4, "total");
    a.upload(in);
    Commands cmd(ctx());
    scan.record(cmd, a, b, n, &total);
    cmd.submit_and_wait();
    EXPECT_EQ(total.download<std::uint32_t>(1)[0], PrefixSum::kSaturated) << "n = " << n;
    const std::vector<std::uint32_t> out = b.download<std::uint32_t>(n);
    std::uint64_t exact = 0;
    for (std::uint32_t i = 0; i < n; ++i) {
      const std::uint32_t expect = exact < PrefixSum::kSaturated ? std::uint32_t(exact) : PrefixSum::kSaturated;
      ASSERT_EQ(out[i], expect) << "n = " << n << ", i = " << i;
      exact += in[i];
    }
  }
}

TEST_F(Primitives, ExclusiveScanInPlaceMatchesTheHostSum) {
  PrefixSum scan(ctx());
  const std::uint32_t n = 70001;
  auto in = random_u32(n, 7, 3);
  Buffer a(ctx(), n * 4, "data");
  a.upload(in);
  Commands cmd(ctx());
  scan.record(cmd, a, a, n);
  cmd.submit_and_wait();
  std::vector<std::uint32_t> expect(n);
  std::exclusive_scan(in.begin(), in.end(), expect.begin(), 0u);
  EXPECT_EQ(a.download<std::uint32_t>(n), expect);
}

TEST_F(Primitives, StreamCompactionMatchesCpp) {
  StreamCompactor compact(ctx());
  for (std::uint32_t n : kSizes) {
    // Flags of various non-zero values, about a third kept.
    auto flags = random_u32(n, 5, 100 + n);
    for (auto& f : flags) f = f < 2 ? f * 17 + 1 : 0;
    auto values = random_u32(n, 0xffffffffu, 200 + n);
    Buffer fb(ctx(), n * 4, "flags"), vb(ctx(), n * 4, "values"), out(ctx(), n * 4, "out"), count(ctx(), 4, "count");
    fb.upload(flags);
    vb.upload(values);
    Commands cmd(ctx());
    compact.record(cmd, fb, n, out, count);
    cmd.submit_and_wait();
    std::vector<std::uint32_t> expect_idx, expect_val;
    for (std::uint32_t i = 0; i < n; ++i)
      if (flags[i]) {
        expect_idx.push_back(i);
        expect_val.push_back(values[i]);
      }
    const std::uint32_t kept = count.download<std::uint32_t>(1)[0];
    ASSERT_EQ(kept, expect_idx.size()) << "n = " << n;
    EXPECT_EQ(out.download<std::uint32_t>(kept), expect_idx) << "n = " << n;

    Commands cmd2(ctx());
    compact.record(cmd2, fb, n, out, count, &vb);
    cmd2.submit_and_wait();
    EXPECT_EQ(out.download<std::uint32_t>(kept), expect_val) << "n = " << n;
  }
}

TEST_F(Primitives, StreamCompactionNoneAndAll) {
  StreamCompactor compact(ctx());
  const std::uint32_t n = 5000;
  for (std::uint32_t flag : {0u, 1u}) {
    std::vector<std::uint32_t> flags(n, flag);
    Buffer fb(ctx(), n * 4, "flags"), out(ctx(), n * 4, "out"), count(ctx(), 4, "count");
    fb.upload(flags);
    Commands cmd(ctx());
    compact.record(cmd, fb, n, out, count);
    cmd.submit_and_wait();
    EXPECT_EQ(count.download<std::uint32_t>(1)[0], flag * n);
  }
}

// Reference: std::stable_sort of (key, value) pairs by key.
template <class Key>
void check_sort(Context& ctx, RadixSorter& sorter, std::uint32_t n, std::uint32_t key_bits, std::uint64_t seed) {
  constexpr std::uint32_t words = sizeof(Key) / 4;
  std::mt19937_64 rng(seed);
  const Key mask = key_bits >= 8 * sizeof(Key) ? ~Key(0) : (Key(1) << key_bits) - 1;
  // Few distinct keys in some runs, so stability is actually exercised.
  const Key distinct = (seed % 2) ? Key(7) : mask;
  std::vector<Key> keys(n);
  std::vector<std::uint32_t> values(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    keys[i] = Key(rng()) & mask;
    if (distinct != mask) keys[i] = (Key(rng()) % (distinct + 1)) << (key_bits > 3 ? key_bits - 3 : 0) & mask;
    values[i] = i;
  }
  Buffer kb(ctx, std::size_t(n) * sizeof(Key), "keys"), vb(ctx, std::size_t(n) * 4, "values");
  kb.upload(keys);
  vb.upload(values);
  Commands cmd(ctx);
  sorter.record(cmd, kb, vb, n, words, key_bits);
  cmd.submit_and_wait();

  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return keys[a] < keys[b]; });
  std::vector<Key> expect_keys(n);
  for (std::uint32_t i = 0; i < n; ++i) expect_keys[i] = keys[order[i]];
  ASSERT_EQ(kb.download<Key>(n), expect_keys) << "n = " << n << " bits = " << key_bits;
  ASSERT_EQ(vb.download<std::uint32_t>(n), order) << "stability, n = " << n << " bits = " << key_bits;
}

TEST_F(Primitives, RadixSort32MatchesStableSort) {
  RadixSorter sorter(ctx());
  std::uint64_t seed = 1;
  for (std::uint32_t n : kSizes)
    for (std::uint32_t bits : {32u, 13u}) check_sort<std::uint32_t>(ctx(), sorter, n, bits, seed++);
}

TEST_F(Primitives, RadixSortSmallBlocksAsOnGpus) {
  RadixSorter sorter(ctx(), 64, /*texel_reads=*/false);
  EXPECT_FALSE(sorter.takes_texel_reads(1000, 2));
  std::uint64_t seed = 50;
  for (std::uint32_t n : {3u, 2049u, 100003u, 1048576u + 7u}) {
    check_sort<std::uint32_t>(ctx(), sorter, n, 32, seed++);
    check_sort<std::uint64_t>(ctx(), sorter, n, 64, seed++);
  }
}

TEST_F(Primitives, RadixSort64MatchesStableSort) {
  RadixSorter sorter(ctx());
  std::uint64_t seed = 10;
  for (std::uint32_t n : {1u, 2u, 2047u, 2049u, 100003u, 1048576u + 5u})
    for (std::uint32_t bits : {64u, 45u, 32u}) check_sort<std::uint64_t>(ctx(), sorter, n, bits, seed++);
}

TEST_F(Primitives, RadixSortStorageAndTexelReadsAgree) {
  // The two kernel sets on the same inputs (the tests above take the device's default).
  for (bool texels : {false, true}) {
    RadixSorter sorter(ctx(), 0, texels);
    EXPECT_EQ(sorter.takes_texel_reads(100003, 3), texels && 300009 <= ctx().info().max_texel_buffer_elements);
    std::uint64_t seed = 70;
    for (std::uint32_t n : {2u, 100003u}) {
      check_sort<std::uint32_t>(ctx(), sorter, n, 32, seed++);
      check_sort<std::uint64_t>(ctx(), sorter, n, 45, seed++);
    }
  }
}

TEST_F(Primitives, RadixSortEightMillionPairs) {
  RadixSorter sorter(ctx());
  check_sort<std::uint32_t>(ctx(), sorter, 8u << 20, 32, 99);
}

TEST_F(Primitives, RadixSortRejectsBadArguments) {
  RadixSorter sorter(ctx());
  Buffer kb(ctx(), 64, "keys"), vb(ctx(), 64, "values");
  Commands cmd(ctx());
  EXPECT_THROW(sorter.record(cmd, kb, vb, 100, 1, 32), Error);  // buffers too small
  EXPECT_THROW(sorter.record(cmd, kb, vb, 4, 3, 32), Error);
  EXPECT_THROW(sorter.record(cmd, kb, vb, 4, 1, 33), Error);
}

}  // namespace
