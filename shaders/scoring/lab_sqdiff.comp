#version 450
// The map's colour term: d^T M d, d = Lab(query) - Lab(render), per pixel of a
// [3][2][H*W] pair of sRGB planes in [0, 1] (query, render), written or added to `out`.
// M (the colour metric times the weight) arrives as its three rows.
// CIELAB under D65, as engine/dataset/colour.cpp (the reference) computes it.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float f[]; };
layout(std430, binding = 1) buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  vec4 m0, m1, m2;  // rows of M in xyz
  uint plane_size, accumulate;
};

float to_linear(float c) { return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4); }

float lab_f(float t) {
  const float d = 6.0 / 29.0;
  return t > d * d * d ? pow(t, 1.0 / 3.0) : t / (3.0 * d * d) + 4.0 / 29.0;
}

vec3 lab(vec3 srgb) {
  const vec3 c = clamp(srgb, 0.0, 1.0);
  const vec3 l = vec3(to_linear(c.r), to_linear(c.g), to_linear(c.b));
  const float x = dot(vec3(0.4124564, 0.3575761, 0.1804375), l) / 0.95047;
  const float y = dot(vec3(0.2126729, 0.7151522, 0.0721750), l);
  const float z = dot(vec3(0.0193339, 0.1191920, 0.9503041), l) / 1.08883;
  const float fx = lab_f(x), fy = lab_f(y), fz = lab_f(z);
  return vec3(116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz));
}

void main() {
  const uint p = linear_group() * WG + gl_LocalInvocationID.x;
  if (p >= plane_size) return;
  vec3 q, r;
  for (uint c = 0; c < 3u; ++c) {
    q[c] = f[(2u * c) * plane_size + p];
    r[c] = f[(2u * c + 1u) * plane_size + p];
  }
  const vec3 d = lab(q) - lab(r);
  const float s = dot(d, vec3(dot(m0.xyz, d), dot(m1.xyz, d), dot(m2.xyz, d)));
  dst[p] = accumulate != 0u ? dst[p] + s : s;
}
