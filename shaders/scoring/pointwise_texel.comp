#version 450
// 1x1 convolution for CPU drivers: out[M][N] = W[M][K] * in[K][N] + bias (+ residual),
// the same product as pointwise.comp, shaped for how llvmpipe executes memory reads. It
// runs 8 invocations as one SIMD group and turns every storage-buffer load into a
// branchy loop over the 8 lanes (mask test, bounds check, scalar load per component);
// a texel fetch is straight-line code (bounds by a vector compare, one load per lane).
// So everything read comes through uniform texel buffers of vec4 (DeviceOps::pointwise:
// 2x the storage/uniform-buffer kernel this replaced on MobileNetV2's 384 -> 96 layer),
// and each input fetch is 4 pixels, used by TM output channels.
// Needs K, N and M multiples of 4 (DeviceOps::takes_pointwise_texel).
// Workgroup: TM output channels x 64 threads x 4 pixels.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "cnn_common.glsl"

const uint TM = 16;  // output channels per workgroup (DeviceOps: kPointwiseTm)
const uint WG = 64;
layout(local_size_x = 64) in;

layout(binding = 0) uniform samplerBuffer src;       // [K][N/4]
layout(binding = 1) uniform samplerBuffer w;         // [M][K/4]
layout(binding = 2) uniform samplerBuffer bias;      // [M/4]
layout(binding = 3) uniform samplerBuffer res;       // [M][N/4], if has_residual
layout(std430, binding = 4) writeonly buffer Out { vec4 dst[]; };  // [M][N/4]
layout(push_constant) uniform Push {
  uint M, N, K, act;
  uint has_residual, tiles_n;
};

void main() {
  const uint tile = linear_group();
  const uint m0 = (tile / tiles_n) * TM;
  if (m0 >= M) return;
  const uint n4_count = N / 4u, k4_count = K / 4u;
  const uint n4 = (tile % tiles_n) * WG + gl_LocalInvocationID.x;
  const uint n4c = min(n4, n4_count - 1u);  // out-of-range threads read a valid column, store nothing

  vec4 acc[TM];
  [[unroll]] for (uint i = 0; i < TM; ++i) acc[i] = vec4(0.0);
  for (uint k4 = 0; k4 < k4_count; ++k4) {
    const uint xk = 4u * k4 * n4_count + n4c;
    const vec4 x0 = texelFetch(src, int(xk)), x1 = texelFetch(src, int(xk + n4_count)),
               x2 = texelFetch(src, int(xk + 2u * n4_count)), x3 = texelFetch(src, int(xk + 3u * n4_count));
    [[unroll]] for (uint i = 0; i < TM; ++i) {
      const vec4 wk = texelFetch(w, int(min(m0 + i, M - 1u) * k4_count + k4));  // W[m][4 k4 .. 4 k4 + 3]
      acc[i] = fma(vec4(wk.x), x0, fma(vec4(wk.y), x1, fma(vec4(wk.z), x2, fma(vec4(wk.w), x3, acc[i]))));
    }
  }

  if (n4 >= n4_count) return;
  [[unroll]] for (uint i4 = 0; i4 < TM / 4u; ++i4) {
    if (m0 + 4u * i4 >= M) break;  // M is a multiple of 4: a group of 4 rows is all in or all out
    const vec4 b = texelFetch(bias, int(m0 / 4u + i4));
    [[unroll]] for (uint j = 0; j < 4u; ++j) {
      const uint i = 4u * i4 + j, m = m0 + i;
      vec4 v = acc[i] + b[j];
      if (has_residual != 0u) v += texelFetch(res, int(m * n4_count + n4));
      dst[m * n4_count + n4] = vec4(activate(v.x, act), activate(v.y, act), activate(v.z, act), activate(v.w, act));
    }
  }
}
