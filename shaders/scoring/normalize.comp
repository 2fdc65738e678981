#version 450
// (x - mean[c]) / std[c] on [3][batch][H*W] RGB planes: the backbone's input.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  float mean[3];
  float inv_std[3];
  uint plane_size, batch, count;
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint c = div_small(i, plane_size * batch);
  dst[i] = (src[i] - mean[c]) * inv_std[c];
}
