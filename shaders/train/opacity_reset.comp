#version 450
// 3DGS reset_opacity: opacity = min(opacity, 0.01), as a logit. (The trainer zeroes the
// opacity's Adam moments, as 3DGS does when it replaces the tensor.)
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) buffer Opacity { float opacity_logits[]; };
layout(push_constant) uniform Push {
  uint n;
  float max_logit;
};

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n) return;
  opacity_logits[g] = min(opacity_logits[g], max_logit);
}
