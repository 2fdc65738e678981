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
#define PROJECTED_TEXELS  // blend_inputs.glsl
layout(constant_id = 0) const uint ROWS = 16;        // render::kDirectRows
layout(local_size_x = 16, local_size_y_id = 1) in;  // 16 / ROWS
#include "composite_common.glsl"

void main() {
  const uint tile = linear_group();
  const uint width = sizes.x, height = sizes.y, grid_x = sizes.z;
  const uvec2 first = uvec2((tile % grid_x) * TILE + gl_LocalInvocationID.x,
                            (tile / grid_x) * TILE + gl_LocalInvocationID.y * ROWS);
  const uvec2 range = ranges[tile];
  for (uint r = 0u; r < ROWS; ++r) pixel_start(r, first.x < width && first.y + r < height);

  for (uint i = range.x;; ++i) {
    bool all_done = true;
    for (uint r = 0u; r < ROWS; ++r) all_done = all_done && done[r];
    if (subgroupAll(all_done)) break;
    // Step over the entries that reach none of the subgroup's pixels in a loop of their
    // own: llvmpipe masks an `if` rather than branching around it, so only a loop's exit
    // skips work, and the row loop below costs as much masked off as blending.
    BlendInputs p = no_blend_inputs();
    for (; i < range.y; ++i) {
      p = read_blend_inputs(sorted_id(i));
      if (subgroupAny(reaches_column(p, first, ROWS))) break;
    }
    if (i >= range.y) break;
    for (uint r = 0u; r < ROWS; ++r)
      if (!done[r]) blend_step(r, i - range.x, vec2(first.x, first.y + r), p.mean, p.conic_opacity, p.color, p.depth);
  }

  for (uint r = 0u; r < ROWS; ++r) {
    finish_walk(r, range.y - range.x);
    if (first.x < width && first.y + r < height) store_pixel(r, (first.y + r) * width + first.x);
  }
}
