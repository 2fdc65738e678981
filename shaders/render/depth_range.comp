#version 450
// The depth range of the Gaussians that blend somewhere (tiles > 0), for emit_keys.comp's
// log-depth code: range[0] = min depth bits, range[1] = ~(max depth bits), both reduced
// with atomicMin over a buffer filled with 0xffffffff. Depths are > near > 0, so their
// float bits order like the floats. Each invocation reduces RUN Gaussians in registers
// first, so the atomics are n / RUN per bound (on CPU drivers every atomic is a loop over
// the SIMD lanes).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(constant_id = 0) const uint WG = 128;
layout(constant_id = 1) const uint RUN = 32;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) buffer Range { uint range[2]; };

layout(push_constant) uniform Push {
  uint n;
};

void main() {
  // Invocation i of a workgroup reads Gaussians first + i, first + i + WG, ...: neighbouring
  // invocations read neighbouring records.
  const uint first = linear_group() * WG * RUN + gl_LocalInvocationID.x;
  uint lo = 0xffffffffu, hi = 0u;
  for (uint k = 0u; k < RUN; ++k) {
    const uint g = first + k * WG;
    if (g >= n) break;
    const uint bits = floatBitsToUint(projected[g].depth);
    const bool blends = projected[g].tiles != 0u;
    lo = blends ? min(lo, bits) : lo;
    hi = blends ? max(hi, bits) : hi;
  }
  if (lo <= hi) {
    atomicMin(range[0], lo);
    atomicMin(range[1], ~hi);
  }
}
