#version 450
// Radix sort, step 1 of a pass: per-block digit counts, written digit-major
// (hist[digit * blocks + block]) so one exclusive scan of hist gives every block's
// starting position for every digit.
#extension GL_GOOGLE_include_directive : require

layout(std430, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, binding = 1) writeonly buffer Hist { uint hist[]; };

#include "radix_common.glsl"

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint t = gl_LocalInvocationID.x;
  count_block(block, t);
  for (uint d = t; d < RADIX; d += WG) {
    uint total = 0;
    for (uint c = 0; c < WG; ++c) total += count_get(d, c);
    hist[d * blocks + block] = total;
  }
}
