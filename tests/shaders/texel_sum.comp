#version 450
// Engine self-test: y[base + i] = a[i] + b[i] + c[i] + d[i], four uniform texel buffers of
// vec4 (more texel descriptors per set than a descriptor pool holds on average).
layout(local_size_x = 64) in;

layout(binding = 0) uniform samplerBuffer a;
layout(binding = 1) uniform samplerBuffer b;
layout(binding = 2) uniform samplerBuffer c;
layout(binding = 3) uniform samplerBuffer d;
layout(std430, binding = 4) writeonly buffer Y { vec4 y[]; };
layout(push_constant) uniform Push { uint n, base; };

void main() {
  const uint i = gl_GlobalInvocationID.x;
  const int t = int(i);
  if (i < n) y[base + i] = texelFetch(a, t) + texelFetch(b, t) + texelFetch(c, t) + texelFetch(d, t);
}
