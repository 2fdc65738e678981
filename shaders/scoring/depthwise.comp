#version 450
// Depthwise KxK convolution, K a variant switch (KERNEL_SIZE, shaders/CMakeLists.txt), so
// the window loops unroll at compile time. Workgroup (x: pixel block, y: plane c*batch + b): the
// channel's weights are uniform across the workgroup; one output value per thread.
// No divergent control flow before the loads (out-of-range threads and padding read a
// clamped address and weigh it 0): CPU drivers then load uniform weights once per
// SIMD group instead of once per lane.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "cnn_common.glsl"
#include "common.glsl"

const uint K = KERNEL_SIZE;
layout(constant_id = 0) const uint WG = 64;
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
  const uint plane_out = out_h * out_w;
  const uint pix_raw = gl_WorkGroupID.x * WG + gl_LocalInvocationID.x;
  const uint pix = min(pix_raw, plane_out - 1u);
  const uint plane = gl_WorkGroupID.y;  // c * batch + b
  const uint c = div_small(plane, batch);
  const uint y = div_small(pix, out_w), x = pix - y * out_w;
  const int iy0 = int(y * stride) - pad_top, ix0 = int(x * stride) - pad_left;
  const uint base = plane * in_h * in_w;
  float acc = bias[c];
  [[unroll]] for (uint ky = 0; ky < K; ++ky) {
    const int iy = iy0 + int(ky);
    const bool row_in = iy >= 0 && iy < int(in_h);
    const uint row = uint(clamp(iy, 0, int(in_h) - 1)) * in_w;
    [[unroll]] for (uint kx = 0; kx < K; ++kx) {
      const int ix = ix0 + int(kx);
      const bool inside = row_in && ix >= 0 && ix < int(in_w);
      const float v = src[base + row + uint(clamp(ix, 0, int(in_w) - 1))];
      acc = fma(w[(c * K + ky) * K + kx], inside ? v : 0.0, acc);
    }
  }
  if (pix_raw < plane_out) dst[plane * plane_out + pix] = activate(acc, act);
}
