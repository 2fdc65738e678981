#version 450
// Horizontal half of the separable 11-tap blur of `planes` planes of width*height floats,
// zero padding (loss_grad.comp does the vertical half as it reads).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "loss_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) writeonly buffer Out { float dst[]; };

void main() {
  const uint hw = width * height;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= planes * hw) return;
  const uint plane = i / hw, pix = i % hw, row = pix / width, col = pix % width;
  float s = 0.0;
  for (uint k = 0; k < TAPS; ++k) {
    const int o = int(k) - int(HALF);
    const int cc = int(col) + o;
    if (cc >= 0 && cc < int(width)) s += weights[k] * src[plane * hw + row * width + uint(cc)];
  }
  dst[i] = s;
}
