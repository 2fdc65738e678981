#version 450
// Densification statistics, once per iteration: for every Gaussian seen by the view,
// add the norm of its screen-space mean gradient and count the view (3DGS
// add_densification_stats).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Mean2d { vec2 mean2d_grad[]; };
layout(std430, binding = 1) readonly buffer Visible { uint visible[]; };
layout(std430, binding = 2) buffer Accum { float accum[]; };
layout(std430, binding = 3) buffer Denom { float denom[]; };
layout(push_constant) uniform Push { uint n; };

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n || visible[g] == 0u) return;
  accum[g] += length(mean2d_grad[g]);
  denom[g] += 1.0;
}
