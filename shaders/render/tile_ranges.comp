#version 450
// After sorting: ranges[tile] = [first, last) of that tile's intersections. Tiles with
// none keep the (0, 0) the buffer was filled with.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Keys { uvec2 keys[]; };
layout(std430, binding = 1) buffer Ranges { uvec2 ranges[]; };

layout(push_constant) uniform Push { uint count; };

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint tile = keys[i].y;
  if (i == 0u || keys[i - 1u].y != tile) ranges[tile].x = i;
  if (i + 1u == count || keys[i + 1u].y != tile) ranges[tile].y = i + 1u;
}
