#version 450
// One (key, value) per Gaussian-tile intersection, at the Gaussian's scanned offset:
// key = tile index (high word) : depth bits (low word), value = Gaussian index. Depths
// are > near > 0, so their float bits order like the floats.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 2) writeonly buffer Keys { uvec2 keys[]; };  // (low, high)
layout(std430, binding = 3) writeonly buffer Values { uint values[]; };

layout(push_constant) uniform Push {
  uint n;
  uint grid_x;
};

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n || projected[g].tiles == 0u) return;
  const uvec4 r = projected[g].rect;
  const uint depth_bits = floatBitsToUint(projected[g].depth);
  uint at = offsets[g];
  for (uint y = r.z; y < r.w; ++y)
    for (uint x = r.x; x < r.y; ++x) {
      keys[at] = uvec2(depth_bits, y * grid_x + x);
      values[at] = g;
      ++at;
    }
}
