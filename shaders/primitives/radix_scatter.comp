#version 450
// Radix sort, step 3 of a pass: stable scatter of keys and values to their place for this
// digit, using the scanned histogram (global base per digit and block) and, inside the
// block, the per-thread prefix of each digit's counts.
#extension GL_GOOGLE_include_directive : require

layout(std430, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };  // scanned hist
layout(std430, binding = 3) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 4) writeonly buffer ValuesOut { uint values_out[]; };

#include "radix_common.glsl"

shared uint base[RADIX];

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint t = gl_LocalInvocationID.x;
  count_block(block, t);

  // Exclusive prefix of each digit's counts over the threads of the block (thread order
  // = key order, so equal digits keep their input order). A thread takes whole words,
  // i.e. both digits 2w and 2w+1, so no two threads write the same word.
  for (uint w = t; w < RADIX / 2; w += WG) {
    uint run_lo = 0, run_hi = 0;
    for (uint c = 0; c < WG; ++c) {
      const uint v = counts[w * WG + c];
      counts[w * WG + c] = run_lo | (run_hi << 16);
      run_lo += v & 0xffffu;
      run_hi += v >> 16;
    }
    base[2 * w] = offsets[(2 * w) * blocks + block];
    base[2 * w + 1] = offsets[(2 * w + 1) * blocks + block];
  }
  barrier();

  const uint first = block * WG * ITEMS + t * ITEMS;
  const uint last = min(first + ITEMS, n);
  for (uint i = first; i < last; ++i) {
    const uint d = digit_of(keys_in[i * key_words + word]);
    const uint pos = base[d] + count_get(d, t);
    count_add(d, t, 1u);
    for (uint w = 0; w < key_words; ++w) keys_out[pos * key_words + w] = keys_in[i * key_words + w];
    values_out[pos] = values_in[i];
  }
}
