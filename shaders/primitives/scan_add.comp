#version 450
// Adds each block's scanned offset to its elements (second half of a multi-level scan),
// saturating as scan_blocks.comp does.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(constant_id = 1) const uint ITEMS = 4;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) buffer Data { uint data[]; };
layout(std430, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(push_constant) uniform Push {
  uint n;
  uint data_offset;
  uint offsets_offset;
  uint blocks;
};

void main() {
  const uint block = linear_group();
  if (block >= blocks) return;
  const uint add = offsets[offsets_offset + block];
  const uint first = block * WG * ITEMS;
  for (uint k = 0; k < ITEMS; ++k) {
    uint i = first + k * WG + gl_LocalInvocationID.x;
    if (i < n) data[data_offset + i] = saturating_add(data[data_offset + i], add);
  }
}
