#version 450
// One plane of sum_c weight_c * (f[c][0] - f[c][1])^2 over a [C][2][H*W] pair (query,
// render), written or added to `out`. weight_c is 1 for taps; for the RGB term it is
// 1 / std_c^2 so unnormalised RGB gives the ImageNet-normalised difference.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float f[]; };
layout(std430, binding = 1) buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  float weight[3];  // channels < 3; others weigh 1
  uint channels, plane_size, accumulate;
};

void main() {
  const uint p = linear_group() * WG + gl_LocalInvocationID.x;
  if (p >= plane_size) return;
  float s = 0.0;
  for (uint c = 0; c < channels; ++c) {
    const float d = f[(2u * c) * plane_size + p] - f[(2u * c + 1u) * plane_size + p];
    s += (c < 3u ? weight[c] : 1.0) * d * d;
  }
  dst[p] = accumulate != 0u ? dst[p] + s : s;
}
