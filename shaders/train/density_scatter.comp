#version 450
// Adaptive density control, step 2: writes one attribute of every surviving Gaussian to
// its slots in the new buffers (offsets = exclusive scan of the slot counts).
//  mode 0 (parameters): every slot gets the source value
//  mode 1 (Adam moments): the original keeps its moments, new Gaussians start at zero
//  mode 2 (log-scales): split children get log(scale / split_factor)
// Positions of split children are sampled by density_split_positions instead.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "density_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Src { float src[]; };
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
layout(std430, binding = 2) readonly buffer Codes { uint codes[]; };
layout(std430, binding = 3) readonly buffer Offsets { uint offsets[]; };
layout(push_constant) uniform Push {
  uint n;
  uint width;  // floats per Gaussian
  uint mode;
  float log_split_factor;
};

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n) return;
  const uint code = codes[g];
  uint slot = offsets[g];
  for (uint k = 0; k < width; ++k) {
    const float v = src[g * width + k];
    const float fresh = mode == 1u ? 0.0 : v;
    uint s = slot;
    if ((code & KEEP) != 0u) dst[(s++) * width + k] = v;
    if ((code & CLONE) != 0u) dst[(s++) * width + k] = fresh;
    if ((code & CHILDREN) != 0u) {
      const float child = mode == 2u ? v - log_split_factor : fresh;
      dst[(s++) * width + k] = child;
      dst[s * width + k] = child;
    }
  }
}
