#version 450
// Adam over one parameter buffer, as torch.optim.Adam (no weight decay):
//   m = b1 m + (1 - b1) g,  v = b2 v + (1 - b2) g^2,
//   p -= (lr / bc1) m / (sqrt(v) / sqrt(bc2) + eps),  bc_k = 1 - b_k^step.
// A non-finite result sets `flag_bit` in flags[0]: the trainer's cheap NaN/Inf check of
// the parameters (the atomic runs only on the failure path).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) buffer Param { float param[]; };
layout(std430, binding = 1) readonly buffer Grad { float grad[]; };
layout(std430, binding = 2) buffer M { float m1[]; };
layout(std430, binding = 3) buffer V { float m2[]; };
layout(std430, binding = 4) buffer Flags { uint flags[]; };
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
  if (i >= n) return;
  const float g = grad[i];
  const float m = beta1 * m1[i] + (1.0 - beta1) * g;
  const float v = beta2 * m2[i] + (1.0 - beta2) * g * g;
  const float p = param[i] - step_size * m / (sqrt(v) / sqrt_bc2 + eps);
  m1[i] = m;
  m2[i] = v;
  param[i] = p;
  if (isnan(p) || isinf(p)) atomicOr(flags[0], flag_bit);
}
