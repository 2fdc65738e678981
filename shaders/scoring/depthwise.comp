#version 450
// Depthwise KxK convolution (K = 3 or 5 as a specialisation constant, so the window
// loops unroll), one output value per thread; plane c*batch+b reads only its own plane.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "cnn_common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const uint K = 3;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) readonly buffer Weights { float w[]; };  // [c][K][K]
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint in_c, in_h, in_w, batch;
  uint out_h, out_w, stride, act;
  int pad_top, pad_left;
  uint count;  // c * batch * out_h * out_w
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint x = i % out_w;
  uint t = i / out_w;
  const uint y = t % out_h;
  const uint plane = t / out_h;  // c * batch + b
  const uint c = plane / batch;
  const int iy0 = int(y * stride) - pad_top, ix0 = int(x * stride) - pad_left;
  const uint base = plane * in_h * in_w;
  float acc = bias[c];
  for (uint ky = 0; ky < K; ++ky) {
    const int iy = iy0 + int(ky);
    if (iy < 0 || iy >= int(in_h)) continue;
    for (uint kx = 0; kx < K; ++kx) {
      const int ix = ix0 + int(kx);
      if (ix < 0 || ix >= int(in_w)) continue;
      acc += w[c * K * K + ky * K + kx] * src[base + uint(iy) * in_w + uint(ix)];
    }
  }
  dst[i] = activate(acc, act);
}
