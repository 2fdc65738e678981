#version 450
// Radix sort, step 3 of a pass: stable scatter of keys and values to their place for this
// digit. Between the first and the last pass a value travels right after its key
// ("paired"), so each element is one contiguous write instead of two scattered ones; using the scanned histogram (global base per digit and block) and, inside the
// block, the per-thread prefix of each digit that radix_histogram.comp stored.
#extension GL_GOOGLE_include_directive : require

#include "common.glsl"
UINT_INPUT(1, values_texels, ValuesIn, values_in, value_in)  // binding 0, the keys: radix_common.glsl
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };  // scanned hist
layout(std430, binding = 3) readonly buffer ThreadOffsets { uint thread_offsets[]; };
layout(std430, binding = 4) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 5) writeonly buffer ValuesOut { uint values_out[]; };

#include "radix_common.glsl"

shared uint base[RADIX];

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint t = gl_LocalInvocationID.x;
  for (uint w = 0; w < RADIX / 2; ++w) counts[w * WG + t] = thread_offsets[(block * (RADIX / 2) + w) * WG + t];
  for (uint d = t; d < RADIX; d += WG) base[d] = offsets[d * blocks + block];
  barrier();

  const uint first = block * WG * ITEMS + t * ITEMS;
  const uint last = min(first + ITEMS, n);
  const bool in_paired = (paired & 1u) != 0u, out_paired = (paired & 2u) != 0u;
  for (uint i = first; i < last; ++i) {
    const uint src = i * in_stride;
    const uint d = digit_of(key_in(src + word));
    const uint pos = base[d] + count_get(d, t);
    count_add(d, t, 1u);
    const uint value = in_paired ? key_in(src + key_words) : value_in(i);
    const uint dst = pos * out_stride;
    for (uint w = 0; w < key_words; ++w) keys_out[dst + w] = key_in(src + w);
    if (out_paired) keys_out[dst + key_words] = value;
    else values_out[pos] = value;
  }
}
