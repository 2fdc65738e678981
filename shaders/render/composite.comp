#version 450
// Front-to-back alpha compositing for GPUs (composite_direct.comp is the CPU-driver
// version): one workgroup per 16x16 tile, one invocation per pixel. The tile's Gaussians
// are staged through shared memory in batches of 256, and the workgroup stops once every
// pixel's transmittance is below 1e-4.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
const uint ROWS = 1;  // one pixel per invocation
#include "composite_common.glsl"

layout(local_size_x = 16, local_size_y = 16) in;
const uint BATCH = 256;

shared vec2 s_mean[BATCH];
shared vec4 s_conic_opacity[BATCH];
shared vec4 s_color_depth[BATCH];
shared uint s_done;

void main() {
  const uint tile = linear_group();
  const uint width = sizes.x, height = sizes.y, grid_x = sizes.z;
  const uvec2 pixel = uvec2((tile % grid_x) * TILE, (tile / grid_x) * TILE) + gl_LocalInvocationID.xy;
  const bool inside = pixel.x < width && pixel.y < height;
  const vec2 pf = vec2(pixel);
  const uint local = gl_LocalInvocationIndex;
  const uvec2 range = ranges[tile];
  pixel_start(0, inside);

  for (uint start = range.x; start < range.y; start += BATCH) {
    if (local == 0u) s_done = 0u;
    barrier();
    if (done[0]) atomicAdd(s_done, 1u);
    const uint i = start + local;
    if (i < range.y) {
      const BlendInputs p = read_blend_inputs(sorted_id(i));
      s_mean[local] = p.mean;
      s_conic_opacity[local] = p.conic_opacity;
      s_color_depth[local] = vec4(p.color.rgb, p.depth);
    }
    barrier();
    if (s_done == BATCH) break;
    const uint count = min(BATCH, range.y - start);
    for (uint j = 0; j < count; ++j) {
      if (done[0]) continue;
      blend_step(0, start - range.x + j, pf, s_mean[j], s_conic_opacity[j], s_color_depth[j].rgb, s_color_depth[j].w);
    }
    barrier();  // the next batch overwrites shared memory
  }
  finish_walk(0, range.y - range.x);

  if (inside) store_pixel(0, pixel.y * width + pixel.x);
}
