#version 450
// Dense KxK convolution for CPU drivers (conv2d.comp is the generic version): the same
// workgroup layout, with every weight read from a uniform buffer, which llvmpipe loads
// once per SIMD group at a uniform address instead of once per lane (see
// pointwise_uniform.comp), and OCB = 16 output channels per thread so each input value
// loaded feeds 16 multiply-adds. The whole weight tensor must fit the 64 KiB block
// (DeviceOps::conv checks; the stems are 3.5-5 KiB).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "cnn_common.glsl"
#include "common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const uint K = 3;
layout(local_size_x_id = 0) in;
const uint OCB = 16;  // DeviceOps: kConvUniformChannels

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std140, binding = 1) uniform Weights { vec4 w[4096]; };  // [out][in][K][K], 4 floats per vec4
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint in_c, in_h, in_w, batch;
  uint out_h, out_w, stride, act;
  int pad_top, pad_left;
  uint out_c;
};

float weight(uint i) { return w[i / 4u][i % 4u]; }

void main() {
  const uint pix = gl_WorkGroupID.x * WG + gl_LocalInvocationID.x;
  const uint b = gl_WorkGroupID.y % batch, o0 = (gl_WorkGroupID.y / batch) * OCB;
  const uint plane_out = out_h * out_w;
  if (pix >= plane_out) return;
  const uint y = div_small(pix, out_w), x = pix - y * out_w;
  const int iy0 = int(y * stride) - pad_top, ix0 = int(x * stride) - pad_left;
  float acc[OCB];
  [[unroll]] for (uint j = 0; j < OCB; ++j) acc[j] = 0.0;
  for (uint c = 0; c < in_c; ++c) {
    const uint plane = (c * batch + b) * in_h * in_w;
    [[unroll]] for (uint ky = 0; ky < K; ++ky) {
      const int iy = iy0 + int(ky);
      [[unroll]] for (uint kx = 0; kx < K; ++kx) {
        const int ix = ix0 + int(kx);
        const bool inside = iy >= 0 && iy < int(in_h) && ix >= 0 && ix < int(in_w);
        const float v = inside ? src[plane + uint(iy) * in_w + uint(ix)] : 0.0;
        [[unroll]] for (uint j = 0; j < OCB; ++j) {
          const uint o = min(o0 + j, out_c - 1u);  // a partial block repeats the last channel, never stored
          acc[j] = fma(weight(((o * in_c + c) * K + ky) * K + kx), v, acc[j]);
        }
      }
    }
  }
  [[unroll]] for (uint j = 0; j < OCB; ++j) {
    const uint o = o0 + j;
    if (o < out_c) dst[(o * batch + b) * plane_out + pix] = activate(acc[j] + bias[o], act);
  }
}
