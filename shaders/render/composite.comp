#version 450
// Front-to-back alpha compositing for GPUs (composite_direct.comp is the CPU-driver
// version): one workgroup per 16x16 tile, one invocation per pixel. The tile's Gaussians
// are staged through shared memory in batches of 256, and the workgroup stops once every
// pixel's transmittance is below 1e-4.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"
#include "blend_common.glsl"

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
// Final transmittance, exactly (1 - alpha loses its low bits when T is small); the
// backward pass divides it back through the pixel's Gaussians.
layout(std430, binding = 7) writeonly buffer FinalT { float out_T[]; };

layout(push_constant) uniform Push {
  vec4 background;  // rgb
  uvec4 sizes;      // width, height, grid_x, unused
};

shared vec2 s_mean[BATCH];
shared vec4 s_conic_opacity[BATCH];
shared vec4 s_color_depth[BATCH];
shared uint s_done;

// The pixel's running state.
float T = 1.0;
vec3 C = vec3(0);
float D = 0.0;
bool done = false;
uint walked = 0u;  // entries considered before the pixel stopped

void blend(vec2 pf, vec2 mean, vec4 conic_opacity, vec3 color, float depth) {
  ++walked;
  float G;
  const float alpha = splat_alpha(mean - pf, conic_opacity, G);
  if (alpha == 0.0) return;
  const float test_T = T * (1.0 - alpha);
  if (test_T < 1e-4) {  // this Gaussian is not blended
    done = true;
    --walked;
    return;
  }
  C += color * alpha * T;
  D += depth * alpha * T;
  T = test_T;
}

void main() {
  const uint tile = linear_group();
  const uint width = sizes.x, height = sizes.y, grid_x = sizes.z;
  const uvec2 pixel = uvec2((tile % grid_x) * TILE, (tile / grid_x) * TILE) + gl_LocalInvocationID.xy;
  const bool inside = pixel.x < width && pixel.y < height;
  const vec2 pf = vec2(pixel);
  const uint local = gl_LocalInvocationIndex;
  const uvec2 range = ranges[tile];
  done = !inside;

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
    for (uint j = 0; j < count; ++j) {
      if (done) continue;
      blend(pf, s_mean[j], s_conic_opacity[j], s_color_depth[j].rgb, s_color_depth[j].w);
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
  out_T[pix] = T;
}
