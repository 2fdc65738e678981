#version 450
// Adam over one parameter buffer, as torch.optim.Adam (no weight decay):
//   m = b1 m + (1 - b1) g,  v = b2 v + (1 - b2) g^2,
//   p -= (lr / bc1) m / (sqrt(v) / sqrt(bc2) + eps),  bc_k = 1 - b_k^step.
// A non-finite result sets `flag_bit` in flags[0]: the trainer's cheap NaN/Inf check of
// the parameters (the atomic runs only on the failure path).
// Each invocation updates 4 consecutive floats through vec4 views of the buffers (CPU
// drivers turn every storage load into a loop over the SIMD lanes, so one vec4 load costs
// what one float did); the invocation past the last whole vec4 does the 1-3 left over
// through float views of the same buffers (bindings 5-8).
// TEXEL_READS = 0: vec4 storage-buffer reads (GPUs); 1 (CPU drivers, where a texel fetch
// is straight-line code and a storage-buffer load a loop over the SIMD lanes): the vec4
// reads from texel views at bindings 0-3, the vec4 writes through storage views at
// bindings 9-11.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

#if TEXEL_READS
layout(binding = 0) uniform samplerBuffer param_t;
layout(binding = 1) uniform samplerBuffer grad_t;
layout(binding = 2) uniform samplerBuffer m_t;
layout(binding = 3) uniform samplerBuffer v_t;
layout(std430, binding = 9) writeonly buffer Param4 { vec4 param4[]; };
layout(std430, binding = 10) writeonly buffer M4 { vec4 m4[]; };
layout(std430, binding = 11) writeonly buffer V4 { vec4 v4[]; };
#define READ4(name, i) texelFetch(name##_t, int(i))
#else
layout(std430, binding = 0) buffer Param4 { vec4 param4[]; };
layout(std430, binding = 1) readonly buffer Grad4 { vec4 grad4[]; };
layout(std430, binding = 2) buffer M4 { vec4 m4[]; };
layout(std430, binding = 3) buffer V4 { vec4 v4[]; };
#define READ4(name, i) name##4[i]
#endif
layout(std430, binding = 4) buffer Flags { uint flags[]; };
layout(std430, binding = 5) buffer Param { float param[]; };
layout(std430, binding = 6) readonly buffer Grad { float grad[]; };
layout(std430, binding = 7) buffer M { float m1[]; };
layout(std430, binding = 8) buffer V { float m2[]; };
layout(push_constant) uniform Push {
  uint n;
  uint flag_bit;
  float step_size;  // lr / bc1
  float beta1;
  float beta2;
  float eps;
  float sqrt_bc2;
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  const uint whole = n / 4u;
  if (i < whole) {
    const vec4 g = READ4(grad, i);
    const vec4 m = beta1 * READ4(m, i) + (1.0 - beta1) * g;
    const vec4 v = beta2 * READ4(v, i) + (1.0 - beta2) * g * g;
    const vec4 p = READ4(param, i) - step_size * m / (sqrt(v) / sqrt_bc2 + eps);
    m4[i] = m;
    v4[i] = v;
    param4[i] = p;
    if (any(isnan(p)) || any(isinf(p))) atomicOr(flags[0], flag_bit);
  } else if (i == whole) {
    for (uint j = 4u * whole; j < n; ++j) {
      const float g = grad[j];
      const float m = beta1 * m1[j] + (1.0 - beta1) * g;
      const float v = beta2 * m2[j] + (1.0 - beta2) * g * g;
      const float p = param[j] - step_size * m / (sqrt(v) / sqrt_bc2 + eps);
      m1[j] = m;
      m2[j] = v;
      param[j] = p;
      if (isnan(p) || isinf(p)) atomicOr(flags[0], flag_bit);
    }
  }
}
