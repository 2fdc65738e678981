#version 450
// Dense KxK convolution (the stems: 3 -> 32/48 channels), one output value per thread.
// Zero padding is explicit (pad_top/left; the bottom/right pads only show in out_h/out_w).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "cnn_common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const uint K = 3;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) readonly buffer Weights { float w[]; };  // [out][in][K][K]
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint in_c, in_h, in_w, batch;
  uint out_h, out_w, stride, act;
  int pad_top, pad_left;
  uint count;  // out_c * batch * out_h * out_w
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint x = i % out_w;
  uint t = i / out_w;
  const uint y = t % out_h;
  t /= out_h;
  const uint b = t % batch, o = t / batch;
  const int iy0 = int(y * stride) - pad_top, ix0 = int(x * stride) - pad_left;
  float acc = bias[o];
  for (uint c = 0; c < in_c; ++c) {
    const uint plane = (c * batch + b) * in_h * in_w;
    const uint wb = (o * in_c + c) * K * K;
    for (uint ky = 0; ky < K; ++ky) {
      const int iy = iy0 + int(ky);
      if (iy < 0 || iy >= int(in_h)) continue;
      for (uint kx = 0; kx < K; ++kx) {
        const int ix = ix0 + int(kx);
        if (ix < 0 || ix >= int(in_w)) continue;
        acc += w[wb + ky * K + kx] * src[plane + uint(iy) * in_w + uint(ix)];
      }
    }
  }
  dst[i] = activate(acc, act);
}
