#version 450
// composite backward, accumulating with float atomic add, for CPU drivers
// (render::BackwardOptions::direct): the Projected records read as a texel buffer
// (blend_inputs.glsl) (composite_backward.glsl).
#extension GL_EXT_shader_atomic_float : require
#define FLOAT_ATOMICS 1
#define PROJECTED_TEXELS
#include "composite_backward.glsl"
