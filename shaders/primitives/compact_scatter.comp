#version 450
// Stream compaction, last step: element i with a non-zero flag goes to out[offsets[i]].
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Flags { uint flags[]; };
layout(std430, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 2) readonly buffer Values { uint values[]; };
layout(std430, binding = 3) writeonly buffer Out { uint result[]; };
layout(push_constant) uniform Push {
  uint n;
  uint use_values;  // 0: write the index i itself
};

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= n || flags[i] == 0u) return;
  result[offsets[i]] = use_values != 0u ? values[i] : i;
}
