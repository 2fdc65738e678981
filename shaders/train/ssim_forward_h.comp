#version 450
// SSIM, step 1: blur along rows of x, y, x^2, y^2 and x y (x = render, y = target) per
// colour channel. Zero padding outside the image, as the reference's conv2d.
// Output plane q*3 + c (q = x, y, xx, yy, xy) holds width*height floats.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "loss_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Render { float render[]; };  // H*W*3 interleaved
layout(std430, binding = 1) readonly buffer Target { float target[]; };
layout(std430, binding = 2) writeonly buffer Out { float blurred[]; };   // 15 planes

void main() {
  const uint hw = width * height;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;  // = c * hw + pixel
  if (i >= 3u * hw) return;
  const uint c = i / hw, pix = i % hw, row = pix / width, col = pix % width;
  float s[5] = float[](0, 0, 0, 0, 0);
  for (uint k = 0; k < TAPS; ++k) {
    const int cc = int(col) + int(k) - int(HALF);
    if (cc < 0 || cc >= int(width)) continue;
    const uint j = 3u * (row * width + uint(cc)) + c;
    const float x = render[j], y = target[j], w = weights[k];
    s[0] += w * x;
    s[1] += w * y;
    s[2] += w * x * x;
    s[3] += w * y * y;
    s[4] += w * x * y;
  }
  for (uint q = 0; q < 5u; ++q) blurred[q * 3u * hw + i] = s[q];
}
