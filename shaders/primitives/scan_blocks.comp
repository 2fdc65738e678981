#version 450
// Exclusive prefix sum of one block of WG*ITEMS uints, in place, and the block's total
// into sums[]. Blocks are combined by scan_add.comp (see primitives/scan.cpp). No
// subgroup operations: the in-block scan runs in shared memory, so any subgroup size works.
// Every addition saturates at 0xffffffff, so a total that overflows 32 bits reads as
// 0xffffffff (the offsets past that point are then meaningless).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(constant_id = 1) const uint ITEMS = 4;
layout(constant_id = 2) const uint PREDICATE = 0;  // 1: scan (x != 0 ? 1 : 0) instead of x
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Input { uint src[]; };
layout(std430, binding = 1) writeonly buffer Output { uint dst[]; };
layout(std430, binding = 2) writeonly buffer Sums { uint sums[]; };
layout(push_constant) uniform Push {
  uint n;
  uint src_offset;
  uint dst_offset;
  uint sums_offset;
  uint blocks;
};

shared uint partial[2][WG];

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint t = gl_LocalInvocationID.x;
  const uint first = block * WG * ITEMS + t * ITEMS;

  uint local_sum = 0;
  uint values[ITEMS];
  for (uint k = 0; k < ITEMS; ++k) {
    uint i = first + k;
    uint v = i < n ? src[src_offset + i] : 0u;
    if (PREDICATE != 0) v = v != 0u ? 1u : 0u;
    values[k] = local_sum;
    local_sum = saturating_add(local_sum, v);
  }

  // Hillis-Steele inclusive scan of the per-thread sums, double-buffered.
  uint ping = 0;
  partial[0][t] = local_sum;
  barrier();
  for (uint step = 1; step < WG; step <<= 1) {
    uint v = partial[ping][t];
    if (t >= step) v = saturating_add(v, partial[ping][t - step]);
    partial[1 - ping][t] = v;
    ping = 1 - ping;
    barrier();
  }
  const uint before = t > 0 ? partial[ping][t - 1] : 0u;

  for (uint k = 0; k < ITEMS; ++k) {
    uint i = first + k;
    if (i < n) dst[dst_offset + i] = saturating_add(before, values[k]);
  }
  if (t == WG - 1) sums[sums_offset + block] = partial[ping][t];
}
