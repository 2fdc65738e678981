#include "engine/primitives/scan.hpp"

#include <shaders/spirv.hpp>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

namespace {
constexpr std::uint32_t kWG = 64, kItems = 16;  // few barriers: each is costly on CPU drivers
static_assert(kWG * kItems == PrefixSum::kBlock);

struct ScanBlocksPush {
  std::uint32_t n, src_offset, dst_offset, sums_offset, blocks;
};
struct ScanAddPush {
  std::uint32_t n, data_offset, offsets_offset, blocks;
};
struct CompactPush {
  std::uint32_t n, use_values;
};
}  // namespace

PrefixSum::PrefixSum(const Context& ctx)
    : ctx_(&ctx),
      blocks_(ctx, {.name = "scan_blocks", .spirv = spirv::primitives_scan_blocks, .bindings = storage_buffers(3), .push_bytes = sizeof(ScanBlocksPush), .spec = {kWG, kItems, 0}}),
      blocks_nonzero_(ctx, {.name = "scan_blocks_nonzero", .spirv = spirv::primitives_scan_blocks, .bindings = storage_buffers(3), .push_bytes = sizeof(ScanBlocksPush), .spec = {kWG, kItems, 1}}),
      add_(ctx, {.name = "scan_add", .spirv = spirv::primitives_scan_add, .bindings = storage_buffers(2), .push_bytes = sizeof(ScanAddPush), .spec = {kWG, kItems}}),
      sums_(ctx, "scan sums") {}

void PrefixSum::record(Commands& cmd, const Buffer& in, const Buffer& out, std::uint32_t n, const Buffer* total,
                       bool count_nonzero) {
  if (in.size() < std::size_t(n) * 4 || out.size() < std::size_t(n) * 4)
    throw Error("prefix sum of " + std::to_string(n) + " elements: buffer " + in.label() + " or " + out.label() +
                " is too small");
  if (n == 0) {
    if (total) cmd.fill(*total, 0);
    return;
  }
  // Level k scans `count[k]` elements and writes its block sums at scratch[sums_at[k]].
  struct Level {
    std::uint32_t count, data_at, sums_at, blocks;
  };
  std::vector<Level> levels;
  std::uint32_t count = n, next = 0;
  do {
    std::uint32_t blocks = std::uint32_t(ceil_div(count, kBlock));
    std::uint32_t data_at = levels.empty() ? 0 : levels.back().sums_at;
    levels.push_back({count, data_at, next, blocks});
    next += blocks;
    count = blocks;
  } while (count > 1);
  const Buffer& sums = sums_.at_least(std::size_t(next) * 4);
  const DeviceInfo& info = ctx_->info();

  for (std::size_t k = 0; k < levels.size(); ++k) {
    const Level& l = levels[k];
    const Buffer& src = k == 0 ? in : sums;
    const Buffer& dst = k == 0 ? out : sums;
    cmd.dispatch(k == 0 && count_nonzero ? blocks_nonzero_ : blocks_, {&src, &dst, &sums},
                 ScanBlocksPush{l.count, l.data_at, l.data_at, l.sums_at, l.blocks}, groups_1d(l.blocks, info));
  }
  if (total) cmd.copy(sums, *total, 4, std::size_t(levels.back().sums_at) * 4, 0);
  for (std::size_t k = levels.size(); k-- > 0;) {
    const Level& l = levels[k];
    if (l.blocks == 1) continue;  // a single block's offset is zero
    const Buffer& data = k == 0 ? out : sums;
    cmd.dispatch(add_, {&data, &sums}, ScanAddPush{l.count, l.data_at, l.sums_at, l.blocks}, groups_1d(l.blocks, info));
  }
}

StreamCompactor::StreamCompactor(const Context& ctx)
    : ctx_(&ctx),
      scan_(ctx),
      scatter_(ctx, {.name = "compact_scatter", .spirv = spirv::primitives_compact_scatter, .bindings = storage_buffers(4), .push_bytes = sizeof(CompactPush), .spec = {kWG}}),
      offsets_(ctx, "compaction offsets") {}

void StreamCompactor::record(Commands& cmd, const Buffer& flags, std::uint32_t n, const Buffer& out,
                             const Buffer& count, const Buffer* values) {
  if (out.size() < std::size_t(n) * 4) throw Error("stream compaction: output buffer " + out.label() + " is too small");
  if (n == 0) {
    cmd.fill(count, 0);
    return;
  }
  const Buffer& offsets = offsets_.at_least(std::size_t(n) * 4);
  scan_.record(cmd, flags, offsets, n, &count, /*count_nonzero=*/true);
  cmd.dispatch(scatter_, {&flags, &offsets, values ? values : &flags, &out}, CompactPush{n, values ? 1u : 0u},
               groups_1d(ceil_div(n, kWG), ctx_->info()));
}

}  // namespace splatpose::gpu
