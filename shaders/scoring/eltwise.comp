#version 450
// Residual add (two inputs) or a standalone activation (one input), activation fused.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "cnn_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer A { float a[]; };
layout(std430, binding = 1) readonly buffer B { float b[]; };
layout(std430, binding = 2) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint count, add, act;
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  float v = a[i];
  if (add != 0u) v += b[i];
  dst[i] = activate(v, act);
}
