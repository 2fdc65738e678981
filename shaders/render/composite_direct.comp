#version 450
// Front-to-back alpha compositing for CPU drivers (needs subgroup arithmetic); composite.comp
// is the GPU version. One workgroup per 16x16 tile; each invocation composites a column
// of ROWS pixels and reads each of the tile's Gaussians once for all of them: on a CPU
// the per-Gaussian loads and loop control, not the per-pixel arithmetic, are the cost.
// No shared memory and no barriers (the caches do the staging); a subgroup stops as soon
// as all its pixels are done. The blend decisions are composite.comp's (blend_common.glsl).
// The entry index stays uniform across the subgroup, `done` only masks the work, and the
// Gaussian is loaded outside any branch (a masked load costs more on CPU drivers).
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : enable
#define TEXEL_READS 1  // blend_inputs.glsl
#include "common.glsl"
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

  // The box of the subgroup's pixels, uniform across it (a min and max, so right whatever
  // the driver's layout of invocations into subgroups): the skip below tests against it
  // without a vote, which llvmpipe runs as a loop over the lanes.
  const vec2 lo = vec2(subgroupMin(first.x), subgroupMin(first.y));
  const vec2 hi = vec2(subgroupMax(first.x), subgroupMax(first.y) + ROWS - 1u);

  for (uint i = range.x;; ++i) {
    // Per invocation: the loop ends when all of the subgroup's have left it.
    bool all_done = true;
    for (uint r = 0u; r < ROWS; ++r) all_done = all_done && done[r];
    if (all_done) break;
    // Step over the entries that reach none of the subgroup's pixels in a loop of their
    // own: llvmpipe masks an `if` rather than branching around it, so only a loop's exit
    // skips work, and the row loop below costs as much masked off as blending.
    BlendInputs p = no_blend_inputs();
    for (; i < range.y; ++i) {
      p = read_blend_inputs(sorted_id(i));
      if (reaches_box(p, lo, hi)) break;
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
