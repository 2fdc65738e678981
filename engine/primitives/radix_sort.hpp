#pragma once
// Stable least-significant-digit radix sort of (key, uint32 value) pairs on the device,
// 8 bits per pass, for 32- and 64-bit keys. 64-bit keys are stored as two little-endian
// uint32 words. Pass only the key bits that can be non-zero to skip passes.
#include <optional>

#include "engine/primitives/scan.hpp"

namespace splatpose::gpu {

class RadixSorter {
 public:
  // items_per_thread: keys each thread counts serially (block = 32 threads x items).
  // 0 picks by device: large blocks on CPU drivers, where per-block overhead dominates,
  // small ones on GPUs, which need many workgroups. At most 1024 (16-bit counters).
  // texel_reads: read keys and values as texel buffers (the _texel kernels); default: on
  // CPU drivers, where a texel fetch is cheaper than a storage-buffer load.
  explicit RadixSorter(const Context& ctx, std::uint32_t items_per_thread = 0, std::optional<bool> texel_reads = {});
  std::uint32_t block_size() const { return kThreads * items_; }
  // Whether a pass over n elements of `stride` words takes the texel kernels: chosen, and
  // the keys' view within the device's texel limit.
  bool takes_texel_reads(std::uint32_t n, std::uint32_t stride) const;

  // Sorts keys/values in place (the result ends in the caller's buffers). key_words is 1
  // or 2; key_bits (1..32*key_words) limits the passes to ceil(key_bits / 8).
  void record(Commands& cmd, const Buffer& keys, const Buffer& values, std::uint32_t n, std::uint32_t key_words,
              std::uint32_t key_bits);

  static constexpr std::uint32_t kThreads = 32;

 private:
  const Context* ctx_;
  std::uint32_t items_;
  bool texel_reads_;
  KernelCache kernels_;  // histogram and scatter, with and without texel reads
  const Kernel& histogram(bool texels);
  const Kernel& scatter(bool texels);
  PrefixSum scan_;
  ScratchBuffer keys_tmp_, values_tmp_, hist_, thread_offsets_;
};

}  // namespace splatpose::gpu
