#version 450
// Radix sort, step 1 of a pass: per-block digit counts, written digit-major
// (hist[digit * blocks + block]) so one exclusive scan of hist gives every block's
// starting position for every digit; and, for each thread of the block, the exclusive
// prefix of each digit over the threads before it (thread order = key order, which keeps
// the sort stable), so the scatter step needs neither to recount nor to rescan.
#extension GL_GOOGLE_include_directive : require

layout(std430, binding = 1) writeonly buffer Hist { uint hist[]; };
layout(std430, binding = 2) writeonly buffer ThreadOffsets { uint thread_offsets[]; };

#include "radix_common.glsl"

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint t = gl_LocalInvocationID.x;
  count_block(block, t);
  // A thread takes whole words, i.e. both digits 2w and 2w+1, so no two threads write
  // the same word.
  for (uint w = t; w < RADIX / 2; w += WG) {
    uint run_lo = 0, run_hi = 0;
    for (uint c = 0; c < WG; ++c) {
      const uint v = counts[w * WG + c];
      thread_offsets[(block * (RADIX / 2) + w) * WG + c] = run_lo | (run_hi << 16);
      run_lo += v & 0xffffu;
      run_hi += v >> 16;
    }
    hist[(2 * w) * blocks + block] = run_lo;
    hist[(2 * w + 1) * blocks + block] = run_hi;
  }
}
