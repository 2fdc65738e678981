#version 450
// Engine self-test: y[i] = 2 * u[i], u a uniform buffer bound to a window of a buffer.
layout(local_size_x = 64) in;

layout(std140, binding = 0) uniform U { vec4 u[64]; };  // 256 floats
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(push_constant) uniform Push { uint n; };

void main() {
  const uint i = gl_GlobalInvocationID.x;
  if (i < n) y[i] = 2.0 * u[i / 4u][i % 4u];
}
