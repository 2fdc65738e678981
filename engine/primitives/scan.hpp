#pragma once
// Device exclusive prefix sum and stream compaction over uint32 arrays.
#include <memory>
#include <optional>

#include "engine/vk/commands.hpp"

namespace splatpose::gpu {

class PrefixSum {
 public:
  explicit PrefixSum(const Context& ctx);

  // Records out[i] = sum_{j<i} f(in[j]) for i < n, f = identity or (x != 0) with
  // `count_nonzero`. `in` and `out` may be the same buffer. If `total` is given, the sum
  // of all n elements is written to its first uint. Sums saturate: a total of
  // kSaturated means the true one is at least that (and the offsets past it are not valid).
  void record(Commands& cmd, const Buffer& in, const Buffer& out, std::uint32_t n, const Buffer* total = nullptr,
              bool count_nonzero = false);

  static constexpr std::uint32_t kBlock = 1024;  // elements per workgroup
  static constexpr std::uint32_t kSaturated = 0xffffffffu;

 private:
  const Context* ctx_;
  Kernel blocks_, blocks_nonzero_, add_;
  ScratchBuffer sums_;
};

class StreamCompactor {
 public:
  explicit StreamCompactor(const Context& ctx);

  // out[k] = the k-th index i < n (in increasing order) with flags[i] != 0, or values[i]
  // when `values` is given; the number kept goes to count[0].
  void record(Commands& cmd, const Buffer& flags, std::uint32_t n, const Buffer& out, const Buffer& count,
              const Buffer* values = nullptr);

 private:
  const Context* ctx_;
  PrefixSum scan_;
  Kernel scatter_;
  ScratchBuffer offsets_;
};

}  // namespace splatpose::gpu
