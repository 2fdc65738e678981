#version 450
// Depthwise KxK convolution (K = 3 or 5 as a specialisation constant). Workgroup (x:
// pixel block, y: plane c*batch + b), so the channel's weights are uniform across the
// workgroup; one output value per thread, reading only its own plane.
#extension GL_GOOGLE_include_directive : require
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
  uint out_c;
};

void main() {
  const uint pix = gl_WorkGroupID.x * WG + gl_LocalInvocationID.x;
  const uint plane = gl_WorkGroupID.y;  // c * batch + b
  const uint c = plane / batch;
  const uint plane_out = out_h * out_w;
  if (pix >= plane_out) return;
  const uint x = pix % out_w, y = pix / out_w;
  const int iy0 = int(y * stride) - pad_top, ix0 = int(x * stride) - pad_left;
  const uint base = plane * in_h * in_w;
  float acc = bias[c];
  for (uint ky = 0; ky < K; ++ky) {
    const int iy = iy0 + int(ky);
    for (uint kx = 0; kx < K; ++kx) {
      const int ix = ix0 + int(kx);
      const bool inside = iy >= 0 && iy < int(in_h) && ix >= 0 && ix < int(in_w);
      const float v = inside ? src[base + uint(iy) * in_w + uint(ix)] : 0.0;
      acc = fma(w[(c * K + ky) * K + kx], v, acc);
    }
  }
  dst[plane * plane_out + pix] = activate(acc, act);
}
