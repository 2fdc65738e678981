// The forward compositing interface and per-pixel step shared by composite.comp (GPUs)
// and composite_direct.comp (CPU drivers): the bindings, the push block, the pixels'
// running state, one front-to-back blend step and a pixel's outputs.
#ifndef SPLATPOSE_COMPOSITE_COMMON_GLSL
#define SPLATPOSE_COMPOSITE_COMMON_GLSL
#include "splat_common.glsl"
#include "blend_common.glsl"
#include "blend_inputs.glsl"  // bindings 0-1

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

// Each pixel's running state, one entry per row of the invocation's column (ROWS: 1 in
// composite.comp, a specialisation constant in composite_direct.comp, defined before this
// file is included). The step updates the arrays in place: passing the state as inout
// parameters measured 40 % slower on llvmpipe (copy-in/copy-out per row and Gaussian).
vec3 C[ROWS];     // colour so far
float T[ROWS];    // transmittance
float D[ROWS];    // depth so far
uint walked[ROWS];  // entries considered before the pixel stopped (set when it stops)
bool done[ROWS];

void pixel_start(uint r, bool inside) {
  C[r] = vec3(0);
  T[r] = 1.0;
  D[r] = 0.0;
  walked[r] = 0u;
  done[r] = !inside;
}

// Blends the tile's entry `entry` (0-based) into row r's pixel at pf; a Gaussian that
// would take T below 1e-4 is not blended and ends the pixel. The walk is counted only
// there and in finish_walk, so a kernel may skip entries that reach none of its pixels.
void blend_step(uint r, uint entry, vec2 pf, vec2 mean, vec4 conic_opacity, vec3 color, float depth) {
  float G;
  const float alpha = splat_alpha(mean - pf, conic_opacity, G);
  if (alpha == 0.0) return;
  const float test_T = T[r] * (1.0 - alpha);
  if (test_T < 1e-4) {
    done[r] = true;
    walked[r] = entry;
    return;
  }
  C[r] += color * alpha * T[r];
  D[r] += depth * alpha * T[r];
  T[r] = test_T;
}

// A pixel still open after all `entries` of its tile walked all of them.
void finish_walk(uint r, uint entries) {
  if (!done[r]) walked[r] = entries;
}

void store_pixel(uint r, uint pix) {
  const vec3 rgb = C[r] + T[r] * background.rgb;
  out_color[3 * pix] = rgb.r;
  out_color[3 * pix + 1] = rgb.g;
  out_color[3 * pix + 2] = rgb.b;
  out_alpha[pix] = 1.0 - T[r];
  out_depth[pix] = D[r];
  out_last[pix] = walked[r];
  out_T[pix] = T[r];
}

#endif
