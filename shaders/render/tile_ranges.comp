#version 450
// After sorting: ranges[tile] = [first, last) of that tile's intersections. Tiles with
// none keep the (0, 0) the buffer was filled with.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Keys { uint keys[]; };  // emit_keys.comp's layout
layout(std430, binding = 1) buffer Ranges { uvec2 ranges[]; };

layout(push_constant) uniform Push {
  uint count;
  uint tile_shift;  // packed: bits of the depth code below the tile; 0 = wide
};

uint tile_of(uint i) { return tile_shift > 0u ? keys[i] >> tile_shift : keys[2u * i + 1u]; }

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint tile = tile_of(i);
  if (i == 0u || tile_of(i - 1u) != tile) ranges[tile].x = i;
  if (i + 1u == count || tile_of(i + 1u) != tile) ranges[tile].y = i + 1u;
}
