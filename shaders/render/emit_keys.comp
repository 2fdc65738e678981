#version 450
// One (key, value) per Gaussian-tile intersection, at the Gaussian's scanned offset;
// value = Gaussian index. Depths are > near > 0, so their float bits order like the
// floats. Two key layouts (Renderer's TileKeys):
//   packed (tile_shift > 0): one word, tile index above the depth's top (32 - tile_bits)
//     bits, sign bit dropped (always 0). 400 px: 14 of 23 mantissa bits kept, depth
//     resolution 6e-5 relative; equal truncated depths keep Gaussian-index order.
//   wide (tile_shift == 0): two words, (depth bits, tile index).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 2) writeonly buffer Keys { uint keys[]; };  // packed: [count], wide: [count][2]
layout(std430, binding = 3) writeonly buffer Values { uint values[]; };

layout(push_constant) uniform Push {
  uint n;
  uint grid_x;
  uint tile_shift;  // packed: 32 - tile_bits; 0 = wide
};

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n || projected[g].tiles == 0u) return;
  const uvec4 r = projected[g].rect;
  const uint depth_bits = floatBitsToUint(projected[g].depth);
  const uint packed_depth = tile_shift > 0u ? (depth_bits << 1) >> (32u - tile_shift) : 0u;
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
