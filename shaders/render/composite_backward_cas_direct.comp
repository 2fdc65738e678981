#version 450
// composite backward, accumulating with a compare-and-swap loop, for CPU drivers
// (render::BackwardOptions::direct): the Projected records read as a texel buffer
// (blend_inputs.glsl) (composite_backward.glsl).
#define FLOAT_ATOMICS 0
#define PROJECTED_TEXELS
#include "composite_backward.glsl"
