#version 450
// Depthwise KxK convolution, 4 consecutive outputs of a row per invocation, for CPU
// drivers. llvmpipe turns each storage-buffer load into a loop over its 8 SIMD lanes, so
// the one-output kernel (depthwise.comp) pays that loop K*K times per output; here each
// input row of the 4 outputs' window is read as a few aligned vec4 blocks, and the K*K
// weights are read once per 4 outputs. Needs in_w and out_w multiples of 4
// (DeviceOps::conv falls back to depthwise.comp otherwise). K, stride and the left padding
// are specialisation constants, so every window index below is a compile-time constant.
// All operands are read as texel buffers (vec4 input, float weights and bias): on
// llvmpipe a texel fetch is straight-line code, a storage-buffer load a lane loop.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "cnn_common.glsl"
#include "common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const uint K = 3;
layout(constant_id = 2) const uint STRIDE = 1;
layout(constant_id = 3) const uint PAD_LEFT = 0;
layout(local_size_x_id = 0) in;

const uint OUT = 4;                              // outputs per invocation
const uint SPAN = (OUT - 1u) * STRIDE + K;       // input columns they read
const uint LEAD = (4u - PAD_LEFT % 4u) % 4u;     // where the span starts in its first block
const uint BLOCKS = (LEAD + SPAN + 3u) / 4u;     // vec4 blocks covering the span

layout(binding = 0) uniform samplerBuffer src;      // vec4 texels: 4 columns of a row
layout(binding = 1) uniform samplerBuffer weights;  // float texels, [c][K][K]
layout(binding = 2) uniform samplerBuffer bias;     // float texels
layout(std430, binding = 3) writeonly buffer Out { vec4 dst[]; };
layout(push_constant) uniform Push {
  uint in_c, in_h, in_w, batch;
  uint out_h, out_w, stride, act;  // stride: the same as STRIDE
  int pad_top, pad_left;           // pad_left: the same as PAD_LEFT
  uint out_c;
};

void main() {
  const uint quads_per_row = out_w / OUT, quads = out_h * quads_per_row;
  const uint q_raw = gl_WorkGroupID.x * WG + gl_LocalInvocationID.x;
  const uint q = min(q_raw, quads - 1u);  // out-of-range threads compute a valid quad, store nothing
  const uint plane = gl_WorkGroupID.y;    // c * batch + b
  const uint c = div_small(plane, batch);
  const uint y = div_small(q, quads_per_row), x0 = (q - y * quads_per_row) * OUT;
  // x0 * STRIDE is a multiple of 4, so the span starts LEAD columns into block `first`.
  const int first = (int(x0 * STRIDE) - int(PAD_LEFT) - int(LEAD)) / 4;
  const int row_blocks = int(in_w / 4u);
  const uint base = plane * in_h * uint(row_blocks);

  float wk[K * K];
  [[unroll]] for (uint i = 0; i < K * K; ++i) wk[i] = texelFetch(weights, int(c * K * K + i)).x;
  float acc[OUT];
  [[unroll]] for (uint o = 0; o < OUT; ++o) acc[o] = texelFetch(bias, int(c)).x;

  [[unroll]] for (uint ky = 0; ky < K; ++ky) {
    const int iy = int(y * STRIDE) - pad_top + int(ky);
    const bool row_in = iy >= 0 && iy < int(in_h);
    const uint row = base + uint(clamp(iy, 0, int(in_h) - 1)) * uint(row_blocks);
    float v[BLOCKS * 4u];
    [[unroll]] for (uint b = 0; b < BLOCKS; ++b) {
      const int bi = first + int(b);
      const vec4 t = texelFetch(src, int(row + uint(clamp(bi, 0, row_blocks - 1))));  // padding reads a valid block, weighs 0
      const vec4 vb = (row_in && bi >= 0 && bi < row_blocks) ? t : vec4(0.0);
      v[4u * b] = vb.x;
      v[4u * b + 1u] = vb.y;
      v[4u * b + 2u] = vb.z;
      v[4u * b + 3u] = vb.w;
    }
    [[unroll]] for (uint o = 0; o < OUT; ++o)
      [[unroll]] for (uint kx = 0; kx < K; ++kx) acc[o] = fma(wk[ky * K + kx], v[LEAD + o * STRIDE + kx], acc[o]);
  }
  if (q_raw < quads)
    dst[(plane * out_h * out_w + y * out_w + x0) / OUT] =
        vec4(activate(acc[0], act), activate(acc[1], act), activate(acc[2], act), activate(acc[3], act));
}
