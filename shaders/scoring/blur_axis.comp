#version 450
// One pass of the separable Gaussian blur (x = 0, y = 1) over `planes` planes of w x h
// each, with reflect
// padding (mirror without repeating the edge: index -1 reads 1, index n reads n - 2).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

const int MAX_TAPS = 15;
layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) writeonly buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint w, h, axis, radius, planes;
  float k[MAX_TAPS];
};

int reflect_index(int i, int n) {
  if (n == 1) return 0;
  if (i >= 0 && i < n) return i;            // most taps: no `%` (lane by lane on CPU drivers)
  if (i < 0 && -i < n) return -i;           // one reflection at either edge
  if (i >= n && i < 2 * n - 1) return 2 * (n - 1) - i;
  const int period = 2 * (n - 1);
  i = i % period;
  if (i < 0) i += period;
  return i < n ? i : period - i;
}

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  const uint n = w * h;
  if (i >= n * planes) return;
  const uint plane = div_small(i, n);
  const uint base = plane * n;
  const uint row = div_small(i - base, w);
  const int x = int(i - base - row * w), y = int(row);
  const int r = int(radius);
  float acc = 0.0;
  for (int o = -r; o <= r; ++o) {
    const int sx = axis == 0u ? reflect_index(x + o, int(w)) : x;
    const int sy = axis == 0u ? y : reflect_index(y + o, int(h));
    acc += k[o + r] * src[base + uint(sy) * w + uint(sx)];
  }
  dst[i] = acc;
}
