#version 450
// Backward of composite.comp and composite_direct.comp. Variant switches
// (shaders/CMakeLists.txt): FLOAT_ATOMICS = 1 accumulates with float atomic add, 0 with a
// compare-and-swap loop; TEXEL_READS = 1 (the CPU-driver variants) reads the Projected
// records as a texel buffer (blend_inputs.glsl); REDUCE below. One workgroup per 16x16
// tile, one invocation per pixel. Each pixel replays its walk back to front from its last entry
// (out_last of the forward), dividing the final transmittance back through each blended
// Gaussian as the 3DGS reference does, and adds its share of dL/d(mean2d in pixels,
// conic, opacity, colour) to the Gaussian's 9 accumulators, and |dL/d mean2d| of the
// pixel, componentwise, to two more (AbsGS's densification statistic: per-pixel gradients
// of a large Gaussian over fine texture cancel in the sum, not in the sum of magnitudes).
// REDUCE = 1 (needs subgroup vote and arithmetic): the subgroup walks
// in lockstep from its longest walk down, sums each Gaussian's terms over the subgroup,
// and one invocation does the 11 atomics; REDUCE = 0: every pixel walks alone and does its
// own atomics. A preprocessor switch, not a specialisation constant, so that the REDUCE =
// 0 kernels declare no subgroup capability and load on devices without it.
// ROWS (specialisation constant, with the workgroup height 16 / ROWS): pixels per
// invocation, a column of the tile. CPU drivers get render::kDirectRows, so each Gaussian
// is loaded, reduced and accumulated once for all of them (see composite_direct.comp);
// GPUs get 1.
#extension GL_GOOGLE_include_directive : require
#if FLOAT_ATOMICS
#extension GL_EXT_shader_atomic_float : require
#endif
#if REDUCE
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#endif
#include "common.glsl"
#include "splat_common.glsl"
#include "blend_common.glsl"
#include "blend_inputs.glsl"  // bindings 0-1

layout(constant_id = 0) const uint ROWS = 1;
layout(local_size_x = 16, local_size_y_id = 1) in;  // 16 / ROWS

layout(std430, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };
layout(std430, binding = 3) readonly buffer Last { uint walked_in[]; };
layout(std430, binding = 4) readonly buffer FinalT { float final_T[]; };
layout(std430, binding = 5) readonly buffer GradColor { float grad_color[]; };  // 3 per pixel
// Per Gaussian 11 floats: dL/d mean2d (pixels) x y, conic a b c, opacity, colour r g b,
// sum over pixels of |dL/d mean2d| x y.
#if FLOAT_ATOMICS
layout(std430, binding = 6) buffer Accum { float accum[]; };
void accumulate(uint i, float v) { atomicAdd(accum[i], v); }
#else
layout(std430, binding = 6) buffer Accum { uint accum[]; };
void accumulate(uint i, float v) {
  // A stale first read only costs another round: the swap returns the current bits.
  uint old = accum[i];
  for (;;) {
    const uint seen = atomicCompSwap(accum[i], old, floatBitsToUint(uintBitsToFloat(old) + v));
    if (seen == old) break;
    old = seen;
  }
}
#endif

layout(push_constant) uniform Push {
  vec4 background;  // rgb
  uvec4 sizes;      // width, height, grid_x, unused
};

void add_all(uint g, vec4 s0, vec4 s1, vec3 s2) {
  const uint base = 11u * g;
  accumulate(base + 0u, s0.x);
  accumulate(base + 1u, s0.y);
  accumulate(base + 2u, s0.z);
  accumulate(base + 3u, s0.w);
  accumulate(base + 4u, s1.x);
  accumulate(base + 5u, s1.y);
  accumulate(base + 6u, s1.z);
  accumulate(base + 7u, s1.w);
  accumulate(base + 8u, s2.x);
  accumulate(base + 9u, s2.y);
  accumulate(base + 10u, s2.z);
}

void main() {
  const uint tile = linear_group();
  const uint width = sizes.x, height = sizes.y, grid_x = sizes.z;
  const uvec2 first = uvec2((tile % grid_x) * TILE + gl_LocalInvocationID.x,
                            (tile / grid_x) * TILE + gl_LocalInvocationID.y * ROWS);
  const uvec2 range = ranges[tile];

  // Per row: the pixel's walk, its colour gradient, and the running back-to-front state.
  uint walked[ROWS];
  vec3 dpix[ROWS];
  float background_term[ROWS];
  float T[ROWS];
  vec3 behind[ROWS];  // colour of what lies behind the current Gaussian, per unit transmittance
  vec3 last_color[ROWS];
  float last_alpha[ROWS];
  uint longest = 0u;
  for (uint r = 0u; r < ROWS; ++r) {
    const bool inside = first.x < width && first.y + r < height;
    const uint pix = inside ? (first.y + r) * width + first.x : 0u;
    walked[r] = inside ? walked_in[pix] : 0u;
    T[r] = inside ? final_T[pix] : 1.0;
    dpix[r] = inside ? vec3(grad_color[3 * pix], grad_color[3 * pix + 1], grad_color[3 * pix + 2]) : vec3(0);
    // d(T_final background)/d alpha_i = -T_final / (1 - alpha_i) background.
    background_term[r] = -T[r] * dot(background.rgb, dpix[r]);
    behind[r] = vec3(0);
    last_color[r] = vec3(0);
    last_alpha[r] = 0.0;
    longest = max(longest, walked[r]);
  }

#if REDUCE
  const uint top = subgroupMax(longest);
#else
  const uint top = longest;
#endif
  // The pixels an entry is tested against before the row loop: the subgroup's box where it
  // walks together (a min and max, uniform whatever the layout of invocations into
  // subgroups, so the test needs no vote), else the invocation's column.
  vec2 lo = vec2(first), hi = vec2(first.x, first.y + ROWS - 1u);
#if REDUCE
  lo = vec2(subgroupMin(first.x), subgroupMin(first.y));
  hi = vec2(subgroupMax(first.x), subgroupMax(first.y) + ROWS - 1u);
#endif
  for (uint k = top;; --k) {
    // Step over the entries that reach none of the pixels (of the subgroup, where it walks
    // together) in a loop of their own: llvmpipe masks an `if` rather than branching
    // around it, so only a loop's exit skips work, and the row loop below costs as much
    // masked off as blending. Loaded outside any branch: a load under a divergent mask
    // costs more on CPU drivers.
    uint g = 0u;
    BlendInputs p = no_blend_inputs();
    for (; k > 0u; --k) {
      g = sorted_id(range.x + k - 1u);
      p = read_blend_inputs(g);
      if (reaches_box(p, lo, hi)) break;
    }
    if (k == 0u) break;
    vec4 s0 = vec4(0), s1 = vec4(0);
    vec3 s2 = vec3(0);
    bool contributes = false;
    for (uint r = 0u; r < ROWS; ++r) {
      if (k > walked[r]) continue;
      const vec2 d = p.mean - vec2(first.x, first.y + r);
      float G;
      const float alpha = splat_alpha(d, p.conic_opacity, G);
      if (alpha == 0.0) continue;
      contributes = true;
      const float inv_transmit = 1.0 / (1.0 - alpha);
      T[r] *= inv_transmit;  // transmittance in front of this Gaussian
      const vec3 dcolor = (alpha * T[r]) * dpix[r];
      behind[r] = last_alpha[r] * last_color[r] + (1.0 - last_alpha[r]) * behind[r];
      last_color[r] = p.color;
      last_alpha[r] = alpha;
      const float dalpha = dot(p.color - behind[r], dpix[r]) * T[r] + background_term[r] * inv_transmit;
      // alpha = min(0.99, opacity G): no gradient through the clamp. A factor rather than
      // a branch: on CPU drivers a branch is masked and costs both sides anyway.
      const float dalpha_live = p.conic_opacity.w * G <= 0.99 ? dalpha : 0.0;
      const vec3 co = p.conic_opacity.xyz;
      const float dG = p.conic_opacity.w * dalpha_live;
      // power = -0.5 (a dx^2 + c dy^2) - b dx dy with d = mean - pixel.
      const float gdx = G * d.x, gdy = G * d.y;
      const vec2 dmean = dG * vec2(-gdx * co.x - gdy * co.y, -gdy * co.z - gdx * co.y);
      const vec3 dconic = dG * vec3(-0.5 * gdx * d.x, -gdx * d.y, -0.5 * gdy * d.y);
      s0 += vec4(dmean, dconic.xy);
      s1 += vec4(dconic.z, G * dalpha_live, dcolor.xy);
      s2 += vec3(dcolor.z, abs(dmean));
    }
#if REDUCE
    if (subgroupAny(contributes)) {
      s0 = subgroupAdd(s0);
      s1 = subgroupAdd(s1);
      s2 = subgroupAdd(s2);
      if (subgroupElect()) add_all(g, s0, s1, s2);
    }
#else
    if (contributes) add_all(g, s0, s1, s2);
#endif
  }
}
