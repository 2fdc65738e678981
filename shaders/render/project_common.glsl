// What project.comp and project_backward.comp share: how they read the model's
// parameters (bindings 0-7, render::DeviceModel's attributes in order), the view push
// block (render::ViewPush), the SH constants and the rotation matrix. With TEXEL_READS
// (the variants for CPU drivers) the parameters are uniform texel buffers,
// float texels except the vec4 rotations: on llvmpipe a texel fetch is one gather, a
// storage-buffer load a loop over the SIMD lanes. Otherwise storage buffers.
#ifndef SPLATPOSE_PROJECT_COMMON_GLSL
#define SPLATPOSE_PROJECT_COMMON_GLSL
#include "common.glsl"
#include "splat_common.glsl"

FLOAT_INPUT(0, position_texels, Positions, positions, position_at)
FLOAT_INPUT(1, log_scale_texels, LogScales, log_scales, log_scale_at)
#if TEXEL_READS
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

layout(push_constant) uniform Push {
  vec4 r0;              // rows of R (world -> camera) with t in w
  vec4 r1;
  vec4 r2;
  vec4 center_near;     // camera centre, near plane
  vec4 focal;           // fx, fy, cx, cy (principal point, pixel centres at +0.5)
  uvec4 sizes;          // n, sh_degree, width, height
};

// The real SH basis's constants, in 3DGS's computeColorFromSH order.
const float C0 = 0.28209479177387814;
const float C1 = 0.4886025119029199;
const float C2[5] = float[](1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
                            0.5462742152960396);
const float C3[7] = float[](-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
                            -0.4570457994644658, 1.445305721320277, -0.5900435899266435);

// The rotation of the unit quaternion q = (w, x, y, z).
mat3 rotation_matrix(vec4 q) {
  const float w = q.x, x = q.y, y = q.z, z = q.w;
  return transpose(mat3(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)));
}

#endif
