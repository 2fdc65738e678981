#version 450
// Squeeze-excitation, step 3: every value times the gate of its plane.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) readonly buffer Gates { float gates[]; };
layout(std430, binding = 2) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint hw, count;
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i < count) dst[i] = src[i] * gates[div_small(i, hw)];
}
