#version 450
// One (key, value) per Gaussian-tile intersection, at the Gaussian's scanned offset;
// value = Gaussian index. Two key layouts (Renderer's TileKeys):
//   packed (tile_shift > 0): one word, tile index above a tile_shift-bit depth code, the
//     log of the depth quantised over the range of the frame's blending depths
//     (depth_range.comp): relative resolution ln(max / min) / (2^tile_shift - 1), at
//     400 px 14 bits, 4.2e-5 for depths 2.5-5. Fewer key bits than the depth's float
//     bits need, so fewer radix passes (400 px: 3 instead of 4). Equal codes keep
//     Gaussian-index order (the sort is stable).
//   wide (tile_shift == 0): two words, (depth float bits, tile index); depths are
//     > near > 0, so their float bits order like the floats.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 2) writeonly buffer Keys { uint keys[]; };  // packed: [count], wide: [count][2]
layout(std430, binding = 3) writeonly buffer Values { uint values[]; };
layout(std430, binding = 4) readonly buffer Range { uint range[2]; };  // depth_range.comp; packed layout only

layout(push_constant) uniform Push {
  uint n;
  uint grid_x;
  uint tile_shift;  // packed: bits of the depth code; 0 = wide
};

// render::packed_depth_code() is the host's copy, for tests.
uint depth_code(float depth) {
  const float lmin = log2(uintBitsToFloat(range[0])), span = log2(uintBitsToFloat(~range[1])) - lmin;
  const float top = float((1u << tile_shift) - 1u);
  const float scale = span > 0.0 ? top / span : 0.0;
  return uint(clamp((log2(depth) - lmin) * scale, 0.0, top));
}

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n || projected[g].tiles == 0u) return;
  const uvec4 r = projected[g].rect;
  const uint depth_bits = floatBitsToUint(projected[g].depth);
  const uint packed_depth = tile_shift > 0u ? depth_code(projected[g].depth) : 0u;
  uint at = offsets[g];
  for (uint y = r.z; y < r.w; ++y)
    for (uint x = r.x; x < r.y; ++x) {
      const uint tile = y * grid_x + x;
      if (tile_shift > 0u) {
        keys[at] = (tile << tile_shift) | packed_depth;
      } else {
        keys[2u * at] = depth_bits;
        keys[2u * at + 1u] = tile;
      }
      values[at] = g;
      ++at;
    }
}
