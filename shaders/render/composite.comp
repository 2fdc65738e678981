#version 450
// Front-to-back alpha compositing, one workgroup per 16x16 tile, one invocation per pixel.
// The tile's Gaussians are staged through shared memory in batches of 256; the
// workgroup stops once every pixel's transmittance has fallen below 1e-4.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(local_size_x = 16, local_size_y = 16) in;
const uint BATCH = 256;

layout(std430, binding = 0) readonly buffer In { Projected projected[]; };
layout(std430, binding = 1) readonly buffer Values { uint values[]; };  // sorted Gaussian ids
layout(std430, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };
layout(std430, binding = 3) writeonly buffer Color { float out_color[]; };  // 3 per pixel
layout(std430, binding = 4) writeonly buffer Alpha { float out_alpha[]; };
layout(std430, binding = 5) writeonly buffer Depth { float out_depth[]; };
// Per pixel: how many of the tile's entries were walked (the backward pass replays them).
layout(std430, binding = 6) writeonly buffer Last { uint out_last[]; };

layout(push_constant) uniform Push {
  vec4 background;  // rgb
  uvec4 sizes;      // width, height, grid_x, unused
};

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
  float T = 1.0;
  vec3 C = vec3(0);
  float D = 0.0;
  bool done = !inside;
  uint walked = 0u;  // entries this pixel considered before it stopped

  for (uint start = range.x; start < range.y; start += BATCH) {
    if (local == 0u) s_done = 0u;
    barrier();
    if (done) atomicAdd(s_done, 1u);
    const uint i = start + local;
    if (i < range.y) {
      const Projected p = projected[values[i]];
      s_mean[local] = p.mean;
      s_conic_opacity[local] = p.conic_opacity;
      s_color_depth[local] = vec4(p.color.rgb, p.depth);
    }
    barrier();
    if (s_done == BATCH) break;
    const uint count = min(BATCH, range.y - start);
    // The loop bound is uniform and `done` only masks the body: a divergent exit would
    // make j divergent, and CPU drivers then turn every shared load into a gather.
    for (uint j = 0; j < count; ++j) {
      if (done) continue;
      const vec2 d = s_mean[j] - pf;
      const vec4 co = s_conic_opacity[j];
      const float power = -0.5 * (co.x * d.x * d.x + co.z * d.y * d.y) - co.y * d.x * d.y;
      ++walked;
      // power < ln(1/255) means alpha < 1/255 whatever the opacity (<= 1): skip before
      // exp(). This is the common case for small Gaussians and changes no result.
      if (power > 0.0 || power < -5.5452) continue;
      const float alpha = min(0.99, co.w * exp(power));
      if (alpha < 1.0 / 255.0) continue;
      const float test_T = T * (1.0 - alpha);
      if (test_T < 1e-4) {
        done = true;
        --walked;  // this entry was not blended
        continue;
      }
      const vec4 cd = s_color_depth[j];
      C += cd.rgb * alpha * T;
      D += cd.w * alpha * T;
      T = test_T;
    }
    barrier();  // the next batch overwrites shared memory
  }

  if (!inside) return;
  const uint pix = pixel.y * width + pixel.x;
  const vec3 rgb = C + T * background.rgb;
  out_color[3 * pix] = rgb.r;
  out_color[3 * pix + 1] = rgb.g;
  out_color[3 * pix + 2] = rgb.b;
  out_alpha[pix] = 1.0 - T;
  out_depth[pix] = D;
  out_last[pix] = walked;
}
