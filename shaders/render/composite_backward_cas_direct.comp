#version 450
// composite backward for CPU drivers (render::BackwardOptions::direct): compare-and-swap
// accumulation, the Projected records read as a texel buffer (blend_inputs.glsl).
#define FLOAT_ATOMICS 0
#define PROJECTED_TEXELS
#include "composite_backward.glsl"
