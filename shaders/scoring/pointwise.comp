#version 450
// 1x1 convolution as a tiled matrix product: out[M][N] = W[M][K] * in[K][N] + bias,
// N = batch * H * W pixels. A workgroup of 8x8 threads computes a TM x TN = 32 x 64 tile;
// each thread keeps 4 x 8 accumulators in registers and the K dimension streams through
// shared memory TK = 16 at a time. Optional residual (out += residual before the
// activation) lets the projection of an inverted-residual block absorb its Add.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "cnn_common.glsl"

const uint TM = 32, TN = 64, TK = 16;
const uint RM = 4, RN = 8;  // per-thread register block; 8 x 8 threads
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };      // [K][N]
layout(std430, binding = 1) readonly buffer Weights { float w[]; };   // [M][K]
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };   // [M]
layout(std430, binding = 3) readonly buffer Residual { float res[]; };  // [M][N], if has_residual
layout(std430, binding = 4) writeonly buffer Out { float dst[]; };    // [M][N]
layout(push_constant) uniform Push {
  uint M, N, K, act;
  uint has_residual, tiles_n;
};

shared float a_tile[TK][TM];
shared float b_tile[TK][TN];

void main() {
  const uint tile = linear_group();
  const uint m0 = (tile / tiles_n) * TM, n0 = (tile % tiles_n) * TN;
  if (m0 >= M) return;  // whole workgroup leaves together: no barrier is skipped by some only
  const uint t = gl_LocalInvocationID.x;
  const uint tx = t % 8u, ty = t / 8u;

  float acc[RM][RN];
  for (uint i = 0; i < RM; ++i)
    for (uint j = 0; j < RN; ++j) acc[i][j] = 0.0;

  for (uint k0 = 0; k0 < K; k0 += TK) {
    // A: 32 rows x 16 k, threads walk k fastest (contiguous in W).
    for (uint e = t; e < TM * TK; e += 64u) {
      const uint m = e / TK, kk = e % TK;
      const uint gm = m0 + m, gk = k0 + kk;
      a_tile[kk][m] = (gm < M && gk < K) ? w[gm * K + gk] : 0.0;
    }
    // B: 16 k x 64 pixels, threads walk pixels fastest (contiguous in the input).
    for (uint e = t; e < TK * TN; e += 64u) {
      const uint kk = e / TN, n = e % TN;
      const uint gk = k0 + kk, gn = n0 + n;
      b_tile[kk][n] = (gk < K && gn < N) ? src[gk * N + gn] : 0.0;
    }
    barrier();
    for (uint kk = 0; kk < TK; ++kk) {
      float a[RM], b[RN];
      for (uint i = 0; i < RM; ++i) a[i] = a_tile[kk][ty + 8u * i];
      for (uint j = 0; j < RN; ++j) b[j] = b_tile[kk][tx + 8u * j];
      for (uint i = 0; i < RM; ++i)
        for (uint j = 0; j < RN; ++j) acc[i][j] = fma(a[i], b[j], acc[i][j]);
    }
    barrier();
  }

  for (uint i = 0; i < RM; ++i) {
    const uint m = m0 + ty + 8u * i;
    if (m >= M) continue;
    const float bm = bias[m];
    for (uint j = 0; j < RN; ++j) {
      const uint n = n0 + tx + 8u * j;
      if (n >= N) continue;
      float v = acc[i][j] + bm;
      if (has_residual != 0u) v += res[m * N + n];
      dst[m * N + n] = activate(v, act);
    }
  }
}
