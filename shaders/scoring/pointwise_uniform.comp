#version 450
// 1x1 convolution for CPU drivers: out[M][N] = W[M][K] * in[K][N] + bias (+ residual),
// the same product as pointwise.comp, shaped for how llvmpipe executes loads. It runs 8
// invocations as one SIMD group and turns every storage-buffer load into a loop over
// the 8 lanes (mask test, bounds check, scalar load), even when the address is uniform;
// a uniform-buffer load at a uniform address is one scalar load and a broadcast. So the
// weights come through a uniform buffer (a window of at most 64 KiB of rows, one
// dispatch per window, DeviceOps::pointwise), and each input load is a vec4 (4 pixels),
// which pays the lane loop once for 4 values. Needs K and N multiples of 4.
// Workgroup: TM output channels x 64 threads x 4 pixels.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "cnn_common.glsl"

const uint TM = 16;  // output channels per workgroup (DeviceOps: kPointwiseTm)
const uint WG = 64;
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer In { vec4 src[]; };         // [K][N/4]
layout(std140, binding = 1) uniform Weights { vec4 w[4096]; };          // rows m_base.. of W[M][K/4]
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };     // [M]
layout(std430, binding = 3) readonly buffer Residual { vec4 res[]; };   // [M][N/4], if has_residual
layout(std430, binding = 4) writeonly buffer Out { vec4 dst[]; };       // [M][N/4]
layout(push_constant) uniform Push {
  uint M, N, K, act;
  uint has_residual, tiles_n, m_base;  // m_base: first row of W in the bound window
};

void main() {
  const uint tile = linear_group();
  const uint m0 = (tile / tiles_n) * TM;  // row within the window
  if (m_base + m0 >= M) return;
  const uint n4_count = N / 4u, k4_count = K / 4u;
  const uint n4 = (tile % tiles_n) * WG + gl_LocalInvocationID.x;
  const uint n4c = min(n4, n4_count - 1u);  // out-of-range threads load a valid column, store nothing
  const uint last_row = M - 1u - m_base;

  vec4 acc[TM];
  [[unroll]] for (uint i = 0; i < TM; ++i) acc[i] = vec4(0.0);
  for (uint k4 = 0; k4 < k4_count; ++k4) {
    const uint xk = 4u * k4 * n4_count + n4c;
    const vec4 x0 = src[xk], x1 = src[xk + n4_count], x2 = src[xk + 2u * n4_count], x3 = src[xk + 3u * n4_count];
    [[unroll]] for (uint i = 0; i < TM; ++i) {
      const vec4 wk = w[min(m0 + i, last_row) * k4_count + k4];  // W[m][4 k4 .. 4 k4 + 3]
      acc[i] = fma(vec4(wk.x), x0, fma(vec4(wk.y), x1, fma(vec4(wk.z), x2, fma(vec4(wk.w), x3, acc[i]))));
    }
  }

  if (n4 >= n4_count) return;
  [[unroll]] for (uint i = 0; i < TM; ++i) {
    const uint m = m_base + m0 + i;
    if (m < M) {
      vec4 v = acc[i] + bias[m];
      if (has_residual != 0u) v += res[m * n4_count + n4];
      dst[m * n4_count + n4] = vec4(activate(v.x, act), activate(v.y, act), activate(v.z, act), activate(v.w, act));
    }
  }
}
