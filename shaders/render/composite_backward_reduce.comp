#version 450
// composite backward, accumulating with float atomic add (VK_EXT_shader_atomic_float),
// ROWS pixels per invocation; each Gaussian's terms summed over the subgroup first
// (REDUCE) (composite_backward.glsl).
#extension GL_EXT_shader_atomic_float : require
#define FLOAT_ATOMICS 1
#define REDUCE 1
#include "composite_backward.glsl"
