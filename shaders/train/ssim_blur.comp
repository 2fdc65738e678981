#version 450
// Horizontal half of the separable 11-tap blur of `planes` planes of width*height floats,
// zero padding (loss_grad.comp does the vertical half as it reads). One invocation per
// RUN consecutive pixels of a row.
#extension GL_GOOGLE_include_directive : require
#include "loss_common.glsl"

FLOAT_INPUT(0, src_texels, In, src, src_at)
layout(std430, binding = 1) writeonly buffer Out { float dst[]; };

void main() {
  const uint runs = (width + RUN - 1u) / RUN;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;  // = (plane * height + row) * runs + run
  if (i >= planes * height * runs) return;
  const uint line = i / runs, col0 = (i % runs) * RUN;  // line = plane * height + row
  float v[SPAN];
  [[unroll]] for (uint k = 0; k < SPAN; ++k) {
    const int cc = int(col0 + k) - int(HALF);
    const bool inside = cc >= 0 && cc < int(width);
    v[k] = inside ? src_at(line * width + uint(cc)) : 0.0;
  }
  [[unroll]] for (uint o = 0; o < RUN; ++o) {
    if (col0 + o >= width) break;
    float s = 0.0;
    [[unroll]] for (uint k = 0; k < TAPS; ++k) s += weights[k] * v[o + k];
    dst[line * width + col0 + o] = s;
  }
}
