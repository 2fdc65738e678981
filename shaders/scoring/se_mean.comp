#version 450
// Squeeze-excitation, step 1: the mean of every plane (channel c of image b), one
// workgroup per plane, tree reduction in shared memory.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) writeonly buffer Means { float means[]; };
layout(push_constant) uniform Push {
  uint planes, hw;
};

shared float partial[WG];

void main() {
  const uint plane = linear_group();
  if (plane >= planes) return;  // uniform per workgroup
  const uint t = gl_LocalInvocationID.x;
  float s = 0.0;
  for (uint p = t; p < hw; p += WG) s += src[plane * hw + p];
  partial[t] = s;
  barrier();
  for (uint step = WG / 2u; step > 0u; step /= 2u) {
    if (t < step) partial[t] += partial[t + step];
    barrier();
  }
  if (t == 0u) means[plane] = partial[0] / float(hw);
}
