#version 450
// SSIM, step 1: blur along rows of x, y, x^2, y^2 and x y (x = render, y = target) per
// colour channel. Zero padding outside the image, as the reference's conv2d.
// Output plane q*3 + c (q = x, y, xx, yy, xy) holds width*height floats. One invocation
// per RUN consecutive pixels of a row of one channel.
#extension GL_GOOGLE_include_directive : require
#include "loss_common.glsl"

FLOAT_INPUT(0, render_texels, Render, render, render_at)  // H*W*3 interleaved
FLOAT_INPUT(1, target_texels, Target, target, target_at)
layout(std430, binding = 2) writeonly buffer Out { float blurred[]; };   // 15 planes

void main() {
  const uint hw = width * height, runs = (width + RUN - 1u) / RUN;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;  // = (c * height + row) * runs + run
  if (i >= 3u * height * runs) return;
  const uint c = i / (height * runs), row = (i / runs) % height, col0 = (i % runs) * RUN;
  float x[SPAN], y[SPAN];
  [[unroll]] for (uint k = 0; k < SPAN; ++k) {
    const int cc = int(col0 + k) - int(HALF);
    const bool inside = cc >= 0 && cc < int(width);
    const uint j = inside ? 3u * (row * width + uint(cc)) + c : 0u;
    x[k] = inside ? render_at(j) : 0.0;
    y[k] = inside ? target_at(j) : 0.0;
  }
  [[unroll]] for (uint o = 0; o < RUN; ++o) {
    if (col0 + o >= width) break;
    float s[5] = float[](0, 0, 0, 0, 0);
    [[unroll]] for (uint k = 0; k < TAPS; ++k) {
      const float a = x[o + k], b = y[o + k], w = weights[k];
      s[0] += w * a;
      s[1] += w * b;
      s[2] += w * a * a;
      s[3] += w * b * b;
      s[4] += w * a * b;
    }
    const uint out_i = c * hw + row * width + col0 + o;
    [[unroll]] for (uint q = 0; q < 5u; ++q) blurred[q * 3u * hw + out_i] = s[q];
  }
}
