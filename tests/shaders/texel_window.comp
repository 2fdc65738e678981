#version 450
// Engine self-test: y[i] = 2 * t[i] for i < n, t a uniform texel buffer of vec4 viewing a
// window of a buffer; y[n] = its size in texels.
layout(local_size_x = 64) in;

layout(binding = 0) uniform samplerBuffer t;
layout(std430, binding = 1) writeonly buffer Y { vec4 y[]; };
layout(push_constant) uniform Push { uint n; };

void main() {
  const uint i = gl_GlobalInvocationID.x;
  if (i < n) y[i] = 2.0 * texelFetch(t, int(i));
  if (i == 0u) y[n] = vec4(float(textureSize(t)));
}
