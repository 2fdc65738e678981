#version 450
// Adaptive density control, step 1 (3DGS densify_and_prune): per Gaussian, from its mean
// screen-space gradient and its size, whether it is cloned, split or pruned, and how many
// output slots it fills (the scan of those counts places the survivors).
//  * selected: mean gradient >= threshold (no views: 0, as 3DGS zeroes the NaN)
//  * clone if selected and max scale <= clone_max_scale, split if larger
//  * pruned: opacity < prune_opacity, or (big_scale > 0) max scale > big_scale; split
//    children are tested with their own (smaller) scale. 3DGS's screen-size test never
//    fires (its max_radii2D is zeroed before the prune), so there is none here.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "density_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer LogScales { float log_scales[]; };
layout(std430, binding = 1) readonly buffer Opacity { float opacity_logits[]; };
layout(std430, binding = 2) readonly buffer Accum { float accum[]; };
layout(std430, binding = 3) readonly buffer Denom { float denom[]; };
layout(std430, binding = 4) writeonly buffer Codes { uint codes[]; };
layout(std430, binding = 5) writeonly buffer Counts { uint counts[]; };
layout(push_constant) uniform Push {
  uint n;
  uint densify;  // 0: prune only
  float grad_threshold;
  float clone_max_scale;  // percent_dense * extent
  float prune_opacity;
  float big_scale;        // 0.1 * extent once past the first opacity reset, else 0 (off)
  float split_factor;     // 1.6: children's scale divisor
};

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= n) return;
  const float grad = denom[g] > 0.0 ? accum[g] / denom[g] : 0.0;
  const float max_scale = exp(max(log_scales[3 * g], max(log_scales[3 * g + 1], log_scales[3 * g + 2])));
  const float opacity = 1.0 / (1.0 + exp(-opacity_logits[g]));
  const bool selected = densify != 0u && grad >= grad_threshold;
  const bool clone = selected && max_scale <= clone_max_scale;
  const bool split = selected && !clone;
  const bool faint = opacity < prune_opacity;
  const bool pruned = faint || (big_scale > 0.0 && max_scale > big_scale);
  const bool children_pruned = faint || (big_scale > 0.0 && max_scale / split_factor > big_scale);
  uint code = 0u, count = 0u;
  if (!split && !pruned) { code |= KEEP; count += 1u; }
  if (clone && !pruned) { code |= CLONE; count += 1u; }
  if (split && !children_pruned) { code |= CHILDREN; count += 2u; }
  codes[g] = code;
  counts[g] = count;
}
