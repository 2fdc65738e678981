#pragma once
// Stable least-significant-digit radix sort of (key, uint32 value) pairs on the device,
// 8 bits per pass, for 32- and 64-bit keys. 64-bit keys are stored as two little-endian
// uint32 words. Pass only the key bits that can be non-zero to skip passes.
#include "primitives/scan.hpp"

namespace splatpose::gpu {

class RadixSorter {
 public:
  explicit RadixSorter(const Context& ctx);

  // Sorts keys/values in place (the result ends in the caller's buffers). key_words is 1
  // or 2; key_bits (1..32*key_words) limits the passes to ceil(key_bits / 8).
  void record(Commands& cmd, const Buffer& keys, const Buffer& values, std::uint32_t n, std::uint32_t key_words,
              std::uint32_t key_bits);

  static constexpr std::uint32_t kThreads = 32, kItems = 64;  // 2048 keys per block

 private:
  const Context* ctx_;
  Kernel histogram_, scatter_;
  PrefixSum scan_;
  ScratchBuffer keys_tmp_, values_tmp_, hist_;
};

}  // namespace splatpose::gpu
