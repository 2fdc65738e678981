#version 450
// Final reduction of the per-workgroup sums of ssim_forward_v: one workgroup, each
// invocation sums a strided subset (compensated), then a tree. Writes
//   values[0..4] = loss, mean |x - y|, mean SSIM, MSE, PSNR (dB, peak 1).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Partials { vec4 partials[]; };
layout(std430, binding = 1) writeonly buffer Values { float values[]; };
layout(push_constant) uniform Push {
  uint count;    // partials
  float inv_n;   // 1 / (3 W H)
  float lambda;  // weight of (1 - SSIM)
};

shared vec3 s_sum[WG];

void main() {
  const uint t = gl_LocalInvocationID.x;
  vec3 sum = vec3(0), comp = vec3(0);
  for (uint j = t; j < count; j += WG) {  // Kahan summation
    const vec3 y = partials[j].xyz - comp;
    const vec3 s = sum + y;
    comp = (s - sum) - y;
    sum = s;
  }
  s_sum[t] = sum;
  barrier();
  for (uint step = WG / 2u; step > 0u; step >>= 1) {
    if (t < step) s_sum[t] += s_sum[t + step];
    barrier();
  }
  if (t == 0u) {
    const float l1 = s_sum[0].x * inv_n, mse = s_sum[0].y * inv_n, ssim = s_sum[0].z * inv_n;
    values[0] = (1.0 - lambda) * l1 + lambda * (1.0 - ssim);
    values[1] = l1;
    values[2] = ssim;
    values[3] = mse;
    values[4] = -10.0 * log(mse) / log(10.0);
  }
}
