// How project.comp and project_backward.comp read the model's parameters (bindings 0-7,
// render::DeviceModel's attributes in order). With TEXEL_INPUTS defined (their _texel
// twins for CPU drivers) uniform texel buffers, float texels except the vec4 rotations:
// on llvmpipe a texel fetch is one gather, a storage-buffer load a loop over the SIMD
// lanes. Otherwise storage buffers.
#ifndef SPLATPOSE_MODEL_INPUTS_GLSL
#define SPLATPOSE_MODEL_INPUTS_GLSL
#include "common.glsl"

FLOAT_INPUT(0, position_texels, Positions, positions, position_at)
FLOAT_INPUT(1, log_scale_texels, LogScales, log_scales, log_scale_at)
#ifdef TEXEL_INPUTS
layout(binding = 2) uniform samplerBuffer rotation_texels;
vec4 rotation(uint g) { return texelFetch(rotation_texels, int(g)); }  // w x y z
#else
layout(std430, binding = 2) readonly buffer Rotations { vec4 rotations[]; };
vec4 rotation(uint g) { return rotations[g]; }  // w x y z
#endif
FLOAT_INPUT(3, opacity_texels, Opacity, opacity_logits, opacity_logit)
FLOAT_INPUT(4, sh_dc_texels, ShDc, sh_dc, sh_dc_at)
// Higher SH bands, one binding per colour channel (15 floats per Gaussian each), so that
// 2 M Gaussians stay under a 128 MiB binding.
FLOAT_INPUT(5, sh_rest_r_texels, ShRestR, sh_rest_r, sh_rest_r_at)
FLOAT_INPUT(6, sh_rest_g_texels, ShRestG, sh_rest_g, sh_rest_g_at)
FLOAT_INPUT(7, sh_rest_b_texels, ShRestB, sh_rest_b, sh_rest_b_at)

vec3 position(uint g) { return vec3(position_at(3u * g), position_at(3u * g + 1u), position_at(3u * g + 2u)); }
vec3 log_scale(uint g) { return vec3(log_scale_at(3u * g), log_scale_at(3u * g + 1u), log_scale_at(3u * g + 2u)); }
vec3 sh_dc_color(uint g) { return vec3(sh_dc_at(3u * g), sh_dc_at(3u * g + 1u), sh_dc_at(3u * g + 2u)); }
// Coefficient k (1..15) of channel c; c is a constant where callers unroll.
float rest(uint g, uint c, uint k) {
  const uint i = g * 15u + (k - 1u);
  return c == 0u ? sh_rest_r_at(i) : (c == 1u ? sh_rest_g_at(i) : sh_rest_b_at(i));
}

#endif
