// How the compositing kernels read a Gaussian's blend inputs from the Projected records
// at binding 0. With PROJECTED_TEXELS defined (the CPU-driver kernels; KernelDesc::
// texel_bindings bit 0) the records are a uniform texel buffer of vec4, 4 texels each:
// on llvmpipe a texel fetch is straight-line code, a storage-buffer load a branchy loop
// over the SIMD lanes. Otherwise a storage buffer.
#ifndef SPLATPOSE_BLEND_INPUTS_GLSL
#define SPLATPOSE_BLEND_INPUTS_GLSL
#include "splat_common.glsl"

struct BlendInputs {
  vec2 mean;
  float depth;
  vec4 conic_opacity;
  vec3 color;
};

#ifdef PROJECTED_TEXELS
layout(binding = 0) uniform samplerBuffer projected_texels;
BlendInputs read_blend_inputs(uint g) {
  const int at = 4 * int(g);  // Projected: mean.xy, depth, tiles | conic_opacity | color | rect
  const vec4 mean_depth = texelFetch(projected_texels, at);
  return BlendInputs(mean_depth.xy, mean_depth.z, texelFetch(projected_texels, at + 1),
                     texelFetch(projected_texels, at + 2).rgb);
}
#else
layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
BlendInputs read_blend_inputs(uint g) {
  const Projected p = projected[g];
  return BlendInputs(p.mean, p.depth, p.conic_opacity, p.color.rgb);
}
#endif

#endif
