#version 450
// Adaptive density control: positions. Originals and clones keep theirs; each split child
// is drawn from its parent, mean + R(q) (s * z) with z ~ N(0, I) (3DGS densify_and_split).
// z comes from a counter-based hash of (seed, iteration, Gaussian, child), so a run is
// repeatable and a resumed run draws the same samples (train/density.cpp mirrors it).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "density_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Src { float src[]; };
layout(std430, binding = 1) readonly buffer LogScales { float log_scales[]; };
layout(std430, binding = 2) readonly buffer Rotations { vec4 rotations[]; };
layout(std430, binding = 3) readonly buffer Codes { uint codes[]; };
layout(std430, binding = 4) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 5) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform Push {
  uint n;
  uint seed_lo;
  uint seed_hi;
  uint iteration;
};

uint hash(uint x) {  // "lowbias32" integer hash
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}

// Uniform in (0, 1]: 24 random bits.
float uniform01(uint key) { return float((hash(key) >> 8) + 1u) * (1.0 / 16777216.0); }

vec3 normal3(uint g, uint child) {
  const uint base = hash(seed_lo ^ hash(seed_hi ^ hash(iteration ^ hash(g * 2u + child))));
  float u[4];
  for (uint k = 0; k < 4u; ++k) u[k] = uniform01(base + k * 0x9e3779b9u);
  const float TWO_PI = 6.283185307179586;
  const float r0 = sqrt(-2.0 * log(u[0])), r1 = sqrt(-2.0 * log(u[2]));
  return vec3(r0 * cos(TWO_PI * u[1]), r0 * sin(TWO_PI * u[1]), r1 * cos(TWO_PI * u[3]));
}

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n) return;
  const uint code = codes[g];
  uint slot = offsets[g];
  const vec3 p = vec3(src[3 * g], src[3 * g + 1], src[3 * g + 2]);
  if ((code & KEEP) != 0u) {
    dst[3 * slot] = p.x; dst[3 * slot + 1] = p.y; dst[3 * slot + 2] = p.z;
    ++slot;
  }
  if ((code & CLONE) != 0u) {
    dst[3 * slot] = p.x; dst[3 * slot + 1] = p.y; dst[3 * slot + 2] = p.z;
    ++slot;
  }
  if ((code & CHILDREN) != 0u) {
    vec4 q = rotations[g];
    q /= length(q);
    const float w = q.x, x = q.y, y = q.z, z = q.w;
    const mat3 Rq = transpose(mat3(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                                   2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                                   2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)));
    const vec3 s = exp(vec3(log_scales[3 * g], log_scales[3 * g + 1], log_scales[3 * g + 2]));
    for (uint c = 0; c < 2u; ++c) {
      const vec3 np = p + Rq * (s * normal3(g, c));
      dst[3 * slot] = np.x; dst[3 * slot + 1] = np.y; dst[3 * slot + 2] = np.z;
      ++slot;
    }
  }
}
