#version 450
// 1x1 convolution as a tiled matrix product: out[M][N] = W[M][K] * in[K][N] + bias,
// N = batch * H * W pixels. A workgroup computes a TM x (64 * RN) tile: TM output
// channels for 64 * RN pixels. The weight tile W[m0..m0+TM][k0..k0+TK] is staged in
// shared memory and read by all threads at the same address (a broadcast on GPUs, one
// scalar load on CPU drivers, which pay per lane for every divergent load); each thread
// owns RN pixel columns, loads each input value once per k and keeps TM x RN
// accumulators, so every per-thread load feeds TM multiply-adds. Consecutive threads
// read consecutive pixels (coalesced). Optional residual (added before the activation)
// lets the projection of an inverted-residual block absorb its Add.
// STAGED = false (CPU drivers, chosen by device type like render/composite.comp): the
// same product reading the weights straight from the buffer, no shared memory and no
// barriers; on lavapipe a barrier turns every thread group into a coroutine, which costs
// 3-4x here (tests/bench/bench_scoring measured both). CPU drivers normally run
// pointwise_uniform.comp instead; this variant covers K or N not a multiple of 4.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "cnn_common.glsl"

// VARIANT 1: weight tile staged in shared memory (GPUs). 0: weights read directly (CPU
// drivers, for shapes pointwise_uniform.comp does not take).
layout(constant_id = 0) const uint VARIANT = 1;
const bool STAGED = VARIANT == 1u;
const uint TM = 16;  // output channels per workgroup
const uint RN = 4;   // pixels per thread
const uint WG = 64, TK = 16;
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };        // [K][N]
layout(std430, binding = 1) readonly buffer Weights { float w[]; };     // [M][K]
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };     // [M]
layout(std430, binding = 3) readonly buffer Residual { float res[]; };  // [M][N], if has_residual
layout(std430, binding = 4) writeonly buffer Out { float dst[]; };      // [M][N]
layout(push_constant) uniform Push {
  uint M, N, K, act;
  uint has_residual, tiles_n;
};

shared float w_tile[TK * TM];  // [kk][m]

void main() {
  const uint tile = linear_group();
  const uint m0 = (tile / tiles_n) * TM, n0 = (tile % tiles_n) * (WG * RN);
  if (m0 >= M) return;  // the whole workgroup leaves together: no barrier is skipped by some only
  const uint t = gl_LocalInvocationID.x;

  float acc[TM][RN];
  [[unroll]] for (uint i = 0; i < TM; ++i)
    [[unroll]] for (uint j = 0; j < RN; ++j) acc[i][j] = 0.0;
  bool inside[RN];
  [[unroll]] for (uint j = 0; j < RN; ++j) inside[j] = n0 + t + WG * j < N;

  for (uint k0 = 0; k0 < K; k0 += TK) {
    if (STAGED) {
      for (uint e = t; e < TK * TM; e += WG) {
        const uint m = e / TK, kk = e % TK;  // walk k fastest: contiguous in W
        const uint gm = m0 + m, gk = k0 + kk;
        w_tile[kk * TM + m] = (gm < M && gk < K) ? w[gm * K + gk] : 0.0;
      }
      barrier();
    }
    const uint kn = min(TK, K - k0);
    for (uint kk = 0; kk < kn; ++kk) {
      float x[RN];
      [[unroll]] for (uint j = 0; j < RN; ++j) x[j] = inside[j] ? src[(k0 + kk) * N + n0 + t + WG * j] : 0.0;
      [[unroll]] for (uint i = 0; i < TM; ++i) {
        const float a = STAGED ? w_tile[kk * TM + i] : w[min(m0 + i, M - 1u) * K + k0 + kk];
        [[unroll]] for (uint j = 0; j < RN; ++j) acc[i][j] = fma(a, x[j], acc[i][j]);
      }
    }
    if (STAGED) barrier();
  }

  [[unroll]] for (uint i = 0; i < TM; ++i) {
    const uint m = m0 + i;
    if (m < M) {
      const float bm = bias[m];
      [[unroll]] for (uint j = 0; j < RN; ++j) {
        const uint n = n0 + t + WG * j;
        if (inside[j]) {
          float v = acc[i][j] + bm;
          if (has_residual != 0u) v += res[m * N + n];
          dst[m * N + n] = activate(v, act);
        }
      }
    }
  }
}
