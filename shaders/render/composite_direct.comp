#version 450
// Front-to-back alpha compositing for CPU drivers (needs subgroup vote); composite.comp
// is the GPU version. One workgroup per 16x16 tile; each invocation composites a column
// of ROWS pixels and reads each of the tile's Gaussians once for all of them: on a CPU
// the per-Gaussian loads and loop control, not the per-pixel arithmetic, are the cost.
// No shared memory and no barriers (the caches do the staging); a subgroup stops as soon
// as all its pixels are done. The blend decisions are composite.comp's (blend_common.glsl).
// Loop bounds are kept uniform, `done` only masks the work, and the Gaussian is loaded
// outside any branch: a divergent index or a masked load becomes a gather on CPU drivers.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_vote : enable
#include "common.glsl"
#include "splat_common.glsl"
#include "blend_common.glsl"

const uint ROWS = 8;
layout(local_size_x = 16, local_size_y = 16 / ROWS) in;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) readonly buffer Values { uint values[]; };  // sorted Gaussian ids
layout(std430, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };
layout(std430, binding = 3) writeonly buffer Color { float out_color[]; };  // 3 per pixel
layout(std430, binding = 4) writeonly buffer Alpha { float out_alpha[]; };
layout(std430, binding = 5) writeonly buffer Depth { float out_depth[]; };
layout(std430, binding = 6) writeonly buffer Last { uint out_last[]; };  // as composite.comp
layout(std430, binding = 7) writeonly buffer FinalT { float out_T[]; };

layout(push_constant) uniform Push {
  vec4 background;  // rgb
  uvec4 sizes;      // width, height, grid_x, unused
};

// Each pixel's running state (composite.comp's, one entry per row).
float T[ROWS];
vec3 C[ROWS];
float D[ROWS];
bool done[ROWS];
uint walked[ROWS];

void blend(uint r, vec2 pf, Projected p) {
  ++walked[r];
  float G;
  const float alpha = splat_alpha(p.mean - pf, p.conic_opacity, G);
  if (alpha == 0.0) return;
  const float test_T = T[r] * (1.0 - alpha);
  if (test_T < 1e-4) {  // this Gaussian is not blended
    done[r] = true;
    --walked[r];
    return;
  }
  C[r] += p.color.rgb * alpha * T[r];
  D[r] += p.depth * alpha * T[r];
  T[r] = test_T;
}

void main() {
  const uint tile = linear_group();
  const uint width = sizes.x, height = sizes.y, grid_x = sizes.z;
  const uvec2 first = uvec2((tile % grid_x) * TILE + gl_LocalInvocationID.x,
                            (tile / grid_x) * TILE + gl_LocalInvocationID.y * ROWS);
  const uvec2 range = ranges[tile];
  for (uint r = 0u; r < ROWS; ++r) {
    T[r] = 1.0;
    C[r] = vec3(0);
    D[r] = 0.0;
    done[r] = first.x >= width || first.y + r >= height;
    walked[r] = 0u;
  }

  for (uint i = range.x; i < range.y; ++i) {
    bool all_done = true;
    for (uint r = 0u; r < ROWS; ++r) all_done = all_done && done[r];
    if (subgroupAll(all_done)) break;
    const Projected p = projected[values[i]];
    for (uint r = 0u; r < ROWS; ++r)
      if (!done[r]) blend(r, vec2(first.x, first.y + r), p);
  }

  for (uint r = 0u; r < ROWS; ++r) {
    const uvec2 pixel = uvec2(first.x, first.y + r);
    if (pixel.x >= width || pixel.y >= height) continue;
    const uint pix = pixel.y * width + pixel.x;
    const vec3 rgb = C[r] + T[r] * background.rgb;
    out_color[3 * pix] = rgb.r;
    out_color[3 * pix + 1] = rgb.g;
    out_color[3 * pix + 2] = rgb.b;
    out_alpha[pix] = 1.0 - T[r];
    out_depth[pix] = D[r];
    out_last[pix] = walked[r];
    out_T[pix] = T[r];
  }
}
