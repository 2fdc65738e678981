#include "engine/primitives/radix_sort.hpp"

#include <shaders/spirv.hpp>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

namespace {
struct RadixPush {
  std::uint32_t n, blocks, shift, word, key_words, in_stride, out_stride, paired;
};
constexpr std::uint32_t kRadix = 256;
}  // namespace

static std::uint32_t pick_items(const Context& ctx, std::uint32_t wanted) {
  if (wanted > 1024) throw Error("radix sort: at most 1024 items per thread");
  if (wanted) return wanted;
  return ctx.info().type == DeviceType::cpu ? 1024 : 256;
}

RadixSorter::RadixSorter(const Context& ctx, std::uint32_t items_per_thread, std::optional<bool> texel_reads)
    : ctx_(&ctx),
      items_(pick_items(ctx, items_per_thread)),
      texel_reads_(texel_reads.value_or(ctx.info().prefers_texel_reads())),
      kernels_(ctx),
      scan_(ctx),
      keys_tmp_(ctx, "radix ping-pong A"),
      values_tmp_(ctx, "radix ping-pong B"),
      hist_(ctx, "radix histogram"),
      thread_offsets_(ctx, "radix per-thread offsets") {
  histogram(texel_reads_);  // built now, so a missing capability shows at construction
  scatter(texel_reads_);
}

// With texel reads, the keys (binding 0) and, in the scatter, the values (1) are uint texels.
const Kernel& RadixSorter::histogram(bool texels) {
  using enum BindingKind;
  return kernels_.get({.name = texels ? "radix_histogram_texel" : "radix_histogram",
                       .spirv = spirv::primitives_radix_histogram({.texel_reads = texels}),
                       .bindings = {texels ? texel_uint : storage, storage, storage},
                       .push_bytes = sizeof(RadixPush),
                       .spec = {kThreads, items_}});
}

const Kernel& RadixSorter::scatter(bool texels) {
  using enum BindingKind;
  const BindingKind in = texels ? texel_uint : storage;
  return kernels_.get({.name = texels ? "radix_scatter_texel" : "radix_scatter",
                       .spirv = spirv::primitives_radix_scatter({.texel_reads = texels}),
                       .bindings = {in, in, storage, storage, storage, storage},
                       .push_bytes = sizeof(RadixPush),
                       .spec = {kThreads, items_}});
}

bool RadixSorter::takes_texel_reads(std::uint32_t n, std::uint32_t stride) const {
  return texel_reads_ && ctx_->info().fits_texel_view(std::uint64_t(n) * stride);
}

void RadixSorter::record(Commands& cmd, const Buffer& keys, const Buffer& values, std::uint32_t n,
                         std::uint32_t key_words, std::uint32_t key_bits) {
  if (key_words != 1 && key_words != 2) throw Error("radix sort: key_words must be 1 or 2");
  if (key_bits == 0 || key_bits > 32 * key_words) throw Error("radix sort: key_bits out of range");
  const std::size_t key_bytes = std::size_t(n) * 4 * key_words;
  if (keys.size() < key_bytes || values.size() < std::size_t(n) * 4)
    throw Error("radix sort of " + std::to_string(n) + " pairs: buffer " + keys.label() + " or " + values.label() +
                " is too small");
  if (n <= 1) return;
  const std::uint32_t blocks = std::uint32_t(ceil_div(n, block_size()));
  if (std::uint64_t(blocks) * kRadix > 0xffffffffull) throw Error("radix sort: too many pairs");
  const Buffer& hist = hist_.at_least(std::size_t(blocks) * kRadix * 4);
  const Buffer& thread_offsets = thread_offsets_.at_least(std::size_t(blocks) * (kRadix / 2) * kThreads * 4);
  const Groups groups = groups_1d(blocks, ctx_->info());
  const std::uint32_t passes = (key_bits + 7) / 8;

  // Pass p reads `in` and writes `out`; with two or more passes the first pass writes
  // (key, value) pairs, the last one reads pairs and writes the caller's buffers.
  struct Side {
    const Buffer* keys;
    const Buffer* values;
    bool paired;
  };
  const std::uint32_t pair_words = key_words + 1;
  auto run_pass = [&](std::uint32_t p, Side in, Side out) {
    const RadixPush push{n,
                         blocks,
                         (p % 4) * 8,
                         p / 4,
                         key_words,
                         in.paired ? pair_words : key_words,
                         out.paired ? pair_words : key_words,
                         (in.paired ? 1u : 0u) | (out.paired ? 2u : 0u)};
    // Windows of exactly the elements sorted (the buffers may be larger): a texel view of
    // them is what takes_texel_reads() checked against the limit.
    const bool texels = takes_texel_reads(n, push.in_stride);
    const Binding keys_in(*in.keys, 0, std::size_t(n) * push.in_stride * 4), values_in(*in.values, 0, std::size_t(n) * 4);
    cmd.dispatch(histogram(texels), {keys_in, &hist, &thread_offsets}, push, groups);
    scan_.record(cmd, hist, hist, blocks * kRadix);
    cmd.dispatch(scatter(texels), {keys_in, values_in, &hist, &thread_offsets, out.keys, out.values},
                 push, groups);
  };
  const Side user{&keys, &values, false};
  if (passes == 1) {
    const Buffer& keys_tmp = keys_tmp_.at_least(key_bytes);
    const Buffer& values_tmp = values_tmp_.at_least(std::size_t(n) * 4);
    run_pass(0, user, {&keys_tmp, &values_tmp, false});
    cmd.copy(keys_tmp, keys, key_bytes);
    cmd.copy(values_tmp, values, std::size_t(n) * 4);
    return;
  }
  const Buffer& pairs_a = keys_tmp_.at_least(std::size_t(n) * 4 * pair_words);
  const Buffer& pairs_b = values_tmp_.at_least(std::size_t(n) * 4 * pair_words);
  Side a{&pairs_a, &pairs_a, true}, b{&pairs_b, &pairs_b, true};
  run_pass(0, user, a);
  for (std::uint32_t p = 1; p + 1 < passes; ++p) {
    run_pass(p, a, b);
    std::swap(a, b);
  }
  run_pass(passes - 1, a, user);
}

}  // namespace splatpose::gpu
