// Shared by radix_histogram.comp and radix_scatter.comp: the per-block digit counters.
//
// A block is WG threads x ITEMS consecutive keys per thread. Thread t counts the 8-bit
// digits of its own ITEMS keys into its own column of `counts`, so no atomics are needed
// and the order inside a thread's run is kept: that is what makes the sort stable without
// relying on subgroup size. Two 16-bit counters share a word: digits 2w and 2w+1 of one
// thread, so a word is only ever touched by one thread within a phase.
#ifndef SPLATPOSE_RADIX_COMMON_GLSL
#define SPLATPOSE_RADIX_COMMON_GLSL
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

UINT_INPUT(0, keys_texels, KeysIn, keys_in, key_in)  // common.glsl; texels where TEXEL_READS

layout(constant_id = 0) const uint WG = 32;
layout(constant_id = 1) const uint ITEMS = 64;
layout(local_size_x_id = 0) in;

const uint RADIX = 256;

layout(push_constant) uniform Push {
  uint n;
  uint blocks;
  uint shift;       // bit position of the digit inside its key word
  uint word;        // which 32-bit word of the key holds the digit
  uint key_words;   // 1 for 32-bit keys, 2 for 64-bit keys (little-endian)
  uint in_stride;   // uints per element in keys_in: key_words, or key_words + 1 when paired
  uint out_stride;  // likewise for keys_out
  uint paired;      // bit 0: input values follow their key; bit 1: output likewise
};

shared uint counts[(RADIX / 2) * WG];

uint count_index(uint digit, uint t) { return (digit >> 1) * WG + t; }
uint count_get(uint digit, uint t) { return (counts[count_index(digit, t)] >> ((digit & 1u) * 16u)) & 0xffffu; }
void count_add(uint digit, uint t, uint v) { counts[count_index(digit, t)] += v << ((digit & 1u) * 16u); }

uint digit_of(uint key_word_value) { return (key_word_value >> shift) & (RADIX - 1u); }

// Fills counts[] for this block's keys; ends with a barrier.
void count_block(uint block, uint t) {
  for (uint w = 0; w < RADIX / 2; ++w) counts[w * WG + t] = 0u;
  const uint first = block * WG * ITEMS + t * ITEMS;
  const uint last = min(first + ITEMS, n);
  for (uint i = first; i < last; ++i) count_add(digit_of(key_in(i * in_stride + word)), t, 1u);
  barrier();
}
#endif
