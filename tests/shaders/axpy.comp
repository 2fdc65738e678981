#version 450
// Engine self-test: y = a * x + y + BIAS, with BIAS a specialisation constant and a, n
// push constants; exercises bindings, push and specialisation constants and 2D dispatch.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const float BIAS = 0.0;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) buffer Y { float y[]; };
layout(push_constant) uniform Push {
  float a;
  uint n;
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i < n) y[i] = a * x[i] + y[i] + BIAS;
}
