// How the compositing kernels read a Gaussian's blend inputs from the Projected records
// at binding 0, and the tile-sorted Gaussian ids at binding 1 (sorted_id). With
// TEXEL_READS (the CPU-driver kernels) the records are a uniform texel buffer of vec4, 4
// texels each, and the ids one of uint: on llvmpipe a texel fetch is straight-line code, a
// storage-buffer load a branchy loop over the SIMD lanes. Otherwise storage buffers.
#ifndef SPLATPOSE_BLEND_INPUTS_GLSL
#define SPLATPOSE_BLEND_INPUTS_GLSL
#include "common.glsl"
#include "splat_common.glsl"

struct BlendInputs {
  vec2 mean;
  float depth;
  vec4 conic_opacity;
  vec3 color;
  float reach;  // px: no pixel farther than this from mean in x or y gets alpha >= 1/255
};

#if TEXEL_READS
layout(binding = 0) uniform samplerBuffer projected_texels;
BlendInputs read_blend_inputs(uint g) {
  const int at = 4 * int(g);  // Projected: mean.xy, depth, tiles | conic_opacity | color | rect
  const vec4 mean_depth = texelFetch(projected_texels, at);
  const vec4 color_reach = texelFetch(projected_texels, at + 2);
  return BlendInputs(mean_depth.xy, mean_depth.z, texelFetch(projected_texels, at + 1), color_reach.rgb,
                     color_reach.w);
}
layout(binding = 1) uniform usamplerBuffer values_texels;
uint sorted_id(uint i) { return texelFetch(values_texels, int(i)).x; }
#else
layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
BlendInputs read_blend_inputs(uint g) {
  const Projected p = projected[g];
  return BlendInputs(p.mean, p.depth, p.conic_opacity, p.color.rgb, p.color.w);
}
layout(std430, binding = 1) readonly buffer Values { uint values[]; };
uint sorted_id(uint i) { return values[i]; }
#endif

BlendInputs no_blend_inputs() { return BlendInputs(vec2(0), 0.0, vec4(0), vec3(0), 0.0); }

// Whether a Gaussian can reach any pixel of the box [lo, hi] (pixel coordinates,
// inclusive): false only where splat_alpha is 0 at all of them (the same box as
// project.comp's tile cut, so no blended pixel is lost).
bool reaches_box(BlendInputs p, vec2 lo, vec2 hi) {
  return p.mean.x + p.reach >= lo.x && p.mean.x - p.reach <= hi.x && p.mean.y + p.reach >= lo.y &&
         p.mean.y - p.reach <= hi.y;
}

#endif
